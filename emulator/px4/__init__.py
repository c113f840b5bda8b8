"""The emulated PX4, split the way PX4 splits its firmware, one job per module.

Pure (no sockets, any clock; what fast mode flies in process):

* ``params``: ``Px4Params``, PX4's parameters by their PX4 names.
* ``commander``: arming, mode switching and its refusals, failsafes.
* ``land_detector``: landed / in air.
* ``navigator``: Takeoff, Hold, Land, Return (and Position with centred sticks).
* ``position_control``: mc_pos_control reduced to the point mass.
* ``offboard``: the companion's setpoint stream.
* ``battery``, ``world`` (surface, wind, contact records), ``modes``.
* ``autopilot``: ``Px4Autopilot``, the vehicle: airframe + all the above.

On MAVLink (``mavlink_link.EmulatedPx4``: the socket, the dispatcher),
with ``streams`` (telemetry) and ``command_handlers`` (COMMAND_LONG/INT).

The package imports nothing of ``companion`` but its message types, and
nothing of ``emulator`` but the airframe, the scenario's vehicle spec and
the MAVLink frame conversions.
"""

from emulator.px4.autopilot import Px4Autopilot
from emulator.px4.commander import MavResult
from emulator.px4.params import OffboardLossAction, Px4Params
from emulator.px4.world import ContactRecord, SurfaceSample, flat_ground

__all__ = [
    "ContactRecord",
    "MavResult",
    "OffboardLossAction",
    "Px4Autopilot",
    "Px4Params",
    "SurfaceSample",
    "flat_ground",
]
