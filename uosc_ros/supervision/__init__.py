"""Supervision of the controller core: input checks, staleness, latching safe mode, torque
ramps, loop statistics and diagnostics (ROS-free; the controller node is a thin adapter)."""
