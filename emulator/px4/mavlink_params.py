"""PX4's parameter protocol: PARAM_REQUEST_LIST / _READ / PARAM_SET answered with PARAM_VALUE.

The parameters are ``Px4Params``' fields under their PX4 names (sorted, as
PX4 indexes them). Integers travel "byte-wise" (the int32's bytes in the
float field, MAV_PARAM_TYPE_INT32), as PX4 sends them and as MAVSDK and
ground stations expect from a PX4 (AUTOPILOT_VERSION says so with
PARAM_ENCODE_BYTEWISE). A PARAM_SET takes effect from the next physics
step (the autopilot gets a new ``Px4Params``) and is echoed with the value
now in force; an unknown name is ignored, as PX4 does.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mavlink

from emulator.px4.autopilot import Px4Autopilot

INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32


def encode_value(value: float, is_integer: bool) -> float:
    """PARAM_VALUE.param_value: the float, or an int32's bytes seen as a float."""
    if is_integer:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(wire: float, param_type: int) -> float:
    """The value a PARAM_SET carries, by its declared type."""
    if param_type in (INT32, mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT16):
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


def _name(param_id: str | bytes) -> str:
    if isinstance(param_id, bytes):
        param_id = param_id.decode("ascii", "replace")
    return param_id.split("\0", 1)[0]


class ParamProtocol:
    """One vehicle's parameter server; ``handle`` takes the three request messages."""

    def __init__(
        self, autopilot: Px4Autopilot, encoder: mavlink.MAVLink, sent: Callable[[], None]
    ) -> None:
        self.autopilot = autopilot
        self.encoder = encoder
        self._sent = sent
        self.sets = 0

    def _table(self) -> list[tuple[str, float, bool]]:
        return list(self.autopilot.params.px4_values())

    def _send(self, index: int, table: list[tuple[str, float, bool]]) -> None:
        name, value, is_integer = table[index]
        self.encoder.param_value_send(
            name.encode(),
            encode_value(value, is_integer),
            INT32 if is_integer else REAL32,
            len(table),
            index,
        )
        self._sent()

    def request_list(self) -> None:
        table = self._table()
        for index in range(len(table)):
            self._send(index, table)

    def request_read(self, param_id: str | bytes, param_index: int) -> None:
        table = self._table()
        if param_index >= 0:
            if param_index < len(table):
                self._send(param_index, table)
            return
        name = _name(param_id)
        for index, row in enumerate(table):
            if row[0] == name:
                self._send(index, table)
                return

    def set(self, param_id: str | bytes, wire_value: float, param_type: int) -> None:
        name = _name(param_id)
        value = decode_value(wire_value, param_type)
        if not any(row[0] == name for row in self._table()) or not math.isfinite(value):
            return
        try:
            self.autopilot.params = self.autopilot.params.with_px4(**{name: value})
            self.sets += 1
        except ValueError:
            pass  # out of an enum's range: keep the old value, echo it
        self.request_read(name, -1)
