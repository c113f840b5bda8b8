"""Offboard output: the vehicle link (MAVSDK to PX4) and the frame conversions at its boundary."""
