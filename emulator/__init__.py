"""The built-in emulator: rover motion, point-mass quadrotors, camera, scoring.

It stands where PX4, the camera and the rover would be, and runs the real
``companion`` and ``rover_link`` objects (fast mode, in process) or talks to
them over MAVLink and the radio link (hil mode).
"""
