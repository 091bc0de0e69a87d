"""The vehicle and its physics: description, actuators, 6-DOF dynamics, sensors, trim and the
linear model, control allocation and the rebalancing of the tilts (thesis chapter 2)."""
