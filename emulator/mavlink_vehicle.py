"""The MAVLink emulated PX4 moved to the package ``emulator.px4``; this name still imports it."""

from emulator.px4.command_handlers import FORCE_MAGIC
from emulator.px4.land_detector import LandedState
from emulator.px4.mavlink_link import PX4_AUTOPILOT_COMPONENT, EmulatedPx4, LinkStats
from emulator.px4.params import OffboardLossAction, Px4Params
from emulator.px4.streams import DEFAULT_STREAM_RATES_HZ, PX4_FLIGHT_SW_VERSION
from emulator.px4.world import ContactRecord, SurfaceFn, SurfaceSample, WindFn, flat_ground

__all__ = [
    "DEFAULT_STREAM_RATES_HZ",
    "FORCE_MAGIC",
    "PX4_AUTOPILOT_COMPONENT",
    "PX4_FLIGHT_SW_VERSION",
    "ContactRecord",
    "EmulatedPx4",
    "LandedState",
    "LinkStats",
    "OffboardLossAction",
    "Px4Params",
    "SurfaceFn",
    "SurfaceSample",
    "WindFn",
    "flat_ground",
]
