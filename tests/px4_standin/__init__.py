"""TEST STAND-IN for PX4 SITL -- not a PX4 replacement, not an autopilot for real vehicles.

A small MAVLink client shipped with the tests that speaks PX4's side of the simulator link as
PX4's SimulatorMavlink.cpp implements it and reproduces the behaviours real PX4 SITL builds
(v1.13.3, v1.16.1) showed, so that the bridge cannot pass against it and fail against PX4:

- connects to the simulator as the TCP client (retrying), sends one HEARTBEAT (type 0,
  autopilot 12) and COMMAND_LONG 511 asking for HIL_STATE_QUATERNION every 5000 us;
- takes HIL_SENSOR id 0 time_usec as its clock;
- answers with HIL_ACTUATOR_CONTROLS (time_usec echoed, mode 0x81/0x01, flags 1) only after
  about 1 s of simulated time and at most at 250 Hz (every n-th message when the sensor step is
  below 4 ms);
- flags perfectly constant sensors as stale and then never becomes ready to arm.

It flies the plant with an estimator, a PX4-style cascaded position/attitude/rate controller
and the vehicle's allocation, and opens PX4's MAVLink UDP links (API 14580+i -> 14540+i,
GCS 18570+i -> 14550) so a MAVSDK or pymavlink script can arm it, take off, fly offboard
attitude setpoints and land.  ``bin/px4`` wraps it with PX4's command-line shape so that
``tiltquad-px4 sitl run`` is tested end to end.
"""
