"""The companion's safety decisions, in one place (PX4's commander/failsafe is the model).

Who may fly the vehicle and what happens when something fails is decided
here and nowhere else: ``fault_table`` lists every failure with its one
safe action (the README's fault table mirrors it, the tests walk it);
``supervisor`` is the state machine that applies it — engage only on an
explicit engage, let go for good when PX4 leaves Offboard unasked, hand the
vehicle to PX4 when the companion can no longer fly it. ``geofence`` bounds
where the companion may take the vehicle.

This package is pure: no I/O, no clock of its own, no MAVSDK, no sockets.
The service (real time, MAVSDK) and the emulator's fast mode (simulated
clock, in-process autopilot) drive the very same objects.
"""
