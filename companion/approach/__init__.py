"""The approach to a fast rover: how a UAV far behind (or far slower than) the pad gets to it.

Pure decision code like ``companion.control``: no I/O, nothing from the emulator.
"""
