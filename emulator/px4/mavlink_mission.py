"""PX4's mission protocol (mission type 0), enough for MAVSDK's upload, download, start, progress.

Upload: MISSION_COUNT → the vehicle asks each item with MISSION_REQUEST_INT
→ MISSION_ITEM_INT (or the float MISSION_ITEM) → MISSION_ACK(ACCEPTED)
once the last arrives, and the autopilot gets the new mission. Download:
MISSION_REQUEST_LIST → MISSION_COUNT, then an item per MISSION_REQUEST(_INT).
MISSION_CLEAR_ALL, MISSION_SET_CURRENT as PX4. Progress goes out as
MISSION_CURRENT (streamed, and on every change) and MISSION_ITEM_REACHED.
Geofence and rally types are answered MAV_MISSION_UNSUPPORTED. Positions
are converted to the world frame here (global frames: lat/lon 1e7, altitude
AMSL or above home; local frames: NED from the local origin).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from emulator.mavlink_frames import GeodeticOrigin, world_from_ned
from emulator.px4.autopilot import Px4Autopilot
from emulator.px4.mission import MissionItem
from emulator.px4.world import Vec3

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
_RELATIVE = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_TERRAIN = (mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
_GLOBAL = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, *_RELATIVE, *_TERRAIN)
_LOCAL = (mavlink.MAV_FRAME_LOCAL_NED,)


@dataclass(frozen=True)
class WireItem:
    """A mission item as it travelled (kept to send it back on download)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float


class MissionProtocol:
    """One vehicle's mission server; the link calls ``on_*`` with each message and its sender."""

    def __init__(
        self,
        autopilot: Px4Autopilot,
        encoder: mavlink.MAVLink,
        origin: GeodeticOrigin,
        local_origin_m: Vec3,
        sent: Callable[[], None],
    ) -> None:
        self.autopilot = autopilot
        self.encoder = encoder
        self.origin = origin
        self.local_origin_m = local_origin_m
        self._sent = sent
        self.items: list[WireItem] = []
        self._incoming: list[WireItem] = []
        self._expected = 0
        self._count = 0
        self._last_current = -1
        self.uploads = 0

    # ---------------------------------------------------------------- conversion

    def _world(self, item: WireItem) -> Vec3:
        if item.frame in _GLOBAL:
            lat, lon = item.x * 1e-7, item.y * 1e-7
            if lat == 0.0 and lon == 0.0:
                lat = lon = math.nan
            if item.frame in _RELATIVE or item.frame in _TERRAIN:
                amsl = self.origin.altitude_amsl_m + self.autopilot.home_m[2] + item.z
            else:
                amsl = item.z
            x, y, z = self.origin.world_from_geodetic(
                self.origin.latitude_deg if lat != lat else lat,
                self.origin.longitude_deg if lon != lon else lon,
                amsl,
            )
            if lat != lat:
                x = y = math.nan
            return (x, y, z)
        if item.frame in _LOCAL:
            ex, ey, ez = world_from_ned((item.x * 1e-4, item.y * 1e-4, item.z))
            o = self.local_origin_m
            return (ex + o[0], ey + o[1], ez + o[2])
        return (math.nan, math.nan, math.nan)  # MISSION frame: DO items carry no position

    def _mission_item(self, item: WireItem) -> MissionItem:
        p1, p2, _p3, p4 = item.params
        return MissionItem(item.command, self._world(item), p1, p2, p4)

    # ---------------------------------------------------------------- upload

    def on_count(self, count: int, mission_type: int, to: tuple[int, int]) -> None:
        if mission_type != MISSION:
            self._ack(to, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        self._incoming, self._expected, self._count = [], 0, count
        if count == 0:
            self._accept(to)
            return
        self._request(0, to)

    def on_item(self, m: mavlink.MAVLink_message, is_int: bool, to: tuple[int, int]) -> None:
        if getattr(m, "mission_type", MISSION) != MISSION or self._count == 0:
            return
        if m.seq != self._expected:
            if m.seq < self._expected:
                return  # a retry of one already stored
            self._request(self._expected, to)
            return
        x, y = (m.x, m.y) if is_int else self._int_xy(m)
        self._incoming.append(
            WireItem(
                m.seq,
                m.frame,
                m.command,
                m.current,
                m.autocontinue,
                (m.param1, m.param2, m.param3, m.param4),
                x,
                y,
                m.z,
            )
        )
        self._expected += 1
        if self._expected < self._count:
            self._request(self._expected, to)
        else:
            self._accept(to)

    def _int_xy(self, m: mavlink.MAVLink_message) -> tuple[int, int]:
        if m.frame in _GLOBAL:
            return round(m.x * 1e7), round(m.y * 1e7)
        return round(m.x * 1e4), round(m.y * 1e4)

    def _accept(self, to: tuple[int, int]) -> None:
        self.items = self._incoming
        self._count = 0
        self.uploads += 1
        self.autopilot.upload_mission([self._mission_item(i) for i in self.items])
        self._ack(to, mavlink.MAV_MISSION_ACCEPTED, MISSION)
        self.send_current()

    def _request(self, seq: int, to: tuple[int, int]) -> None:
        self.encoder.mission_request_int_send(to[0], to[1], seq, MISSION)
        self._sent()

    def _ack(self, to: tuple[int, int], result: int, mission_type: int) -> None:
        self.encoder.mission_ack_send(to[0], to[1], result, mission_type)
        self._sent()

    # ---------------------------------------------------------------- download, clear, current

    def on_request_list(self, mission_type: int, to: tuple[int, int]) -> None:
        if mission_type != MISSION:
            self.encoder.mission_count_send(to[0], to[1], 0, mission_type)
        else:
            self.encoder.mission_count_send(to[0], to[1], len(self.items), MISSION)
        self._sent()

    def on_request(self, seq: int, mission_type: int, to: tuple[int, int]) -> None:
        if mission_type != MISSION or not 0 <= seq < len(self.items):
            self._ack(to, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        i = self.items[seq]
        current = 1 if seq == self.autopilot.navigator.mission.current else 0
        self.encoder.mission_item_int_send(
            to[0], to[1], i.seq, i.frame, i.command, current, i.autocontinue, *i.params,
            i.x, i.y, i.z, MISSION,
        )  # fmt: skip
        self._sent()

    def on_clear_all(self, mission_type: int, to: tuple[int, int]) -> None:
        if mission_type == MISSION:
            self.items = []
            self.autopilot.upload_mission([])
        self._ack(to, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    def on_set_current(self, seq: int) -> None:
        self.autopilot.navigator.mission.set_current(seq)
        self.send_current()

    def send_current(self) -> None:
        """MISSION_CURRENT, and MISSION_ITEM_REACHED for every item reached since the last call."""
        mission = self.autopilot.navigator.mission
        for seq in mission.reached:
            self.encoder.mission_item_reached_send(seq)
            self._sent()
        mission.reached.clear()
        self.encoder.mission_current_send(mission.current, total=len(self.items))
        self._sent()
        self._last_current = mission.current

    def poll(self) -> None:
        """After each physics advance: report progress the moment it happens."""
        mission = self.autopilot.navigator.mission
        if mission.reached or mission.current != self._last_current:
            self.send_current()
