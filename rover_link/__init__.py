"""Rover side of coopland: landing-safety policy, landing queue and the rover link protocol.

Nothing here imports ``companion`` or ``emulator``: this package ships to the rover.
"""
