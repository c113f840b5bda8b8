"""PX4's flight modes on MAVLink: moved to ``emulator.px4.modes``; this name still imports them."""

from emulator.px4.modes import *  # noqa: F403
