"""Faults and attacks the emulator injects (a scenario's ``[faults]`` table, SPEC §5.5).

``schedule`` says what is wrong at a given scenario time; the runners inject
it at the boundary where it happens on a vehicle — fast mode at the
in-process edges (camera feed, telemetry, the rover link's bus, the
autopilot's RC and command handling, the rover daemon's coordinator), hil at
the real ones (the MAVLink socket, the camera stream, the radio, the
processes). The companion never sees a fault flag: only its consequences.
"""
