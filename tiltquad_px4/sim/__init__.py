"""The closed-loop simulator: scenarios, the simulation loop, the metric functions shared with
the log tools, metrics.json of a run, plots and the demo."""
