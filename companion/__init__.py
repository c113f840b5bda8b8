"""The on-vehicle companion app: sensing → estimation → control → offboard output.

The middle (``estimation``, ``control``, ``landing``) imports no I/O edge; the
edges (camera, MAVSDK, rover link) are swapped by the emulator and the log
player, never the middle.
"""
