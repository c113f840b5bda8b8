"""PX4's MAVLink telemetry streams for one vehicle: what is sent, how often, in which frame.

Rates follow PX4's "onboard" link profile roughly (fast state for a
companion, the rest slow) and can be changed per message by
SET_MESSAGE_INTERVAL as on PX4. Position, velocity and attitude come from
``Px4Autopilot.reported()`` — the estimate, as a real PX4 streams EKF2's
— and are converted to NED/FRD here, at the edge, with
``emulator.mavlink_frames``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping

from pymavlink.dialects.v20 import common as mavlink

from emulator.mavlink_frames import (
    GeodeticOrigin,
    GlobalPositionFields,
    euler_ned_from_world,
    frd_from_flu,
    global_position_fields,
    ned_from_world,
    quaternion_ned_from_world,
)
from emulator.px4.autopilot import Px4Autopilot
from emulator.px4.battery import CELLS
from emulator.px4.world import Vec3

PX4_FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
"""AUTOPILOT_VERSION.flight_sw_version for "PX4 v1.15.0 release" (major, minor, patch, type)."""

DEFAULT_STREAM_RATES_HZ: Mapping[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 50.0,
    "GLOBAL_POSITION_INT": 50.0,
    "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 5.0,
    "SYS_STATUS": 5.0,
    "BATTERY_STATUS": 2.0,
    "GPS_RAW_INT": 5.0,
    "SYSTEM_TIME": 1.0,  # PX4 streams it at 1 Hz on its onboard and normal links
}
"""PX4's "onboard" link profile, roughly: fast state for a companion, the rest slow."""

GCS_STREAM_RATES_HZ: Mapping[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 15.0,
    "ATTITUDE_QUATERNION": 0.0,
    "LOCAL_POSITION_NED": 1.0,
    "GLOBAL_POSITION_INT": 5.0,
    "HOME_POSITION": 0.5,
    "EXTENDED_SYS_STATE": 1.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 0.5,
    "GPS_RAW_INT": 1.0,
    "SYSTEM_TIME": 1.0,
}
"""PX4's "normal" link profile (what SITL streams to a ground station on 14550), roughly."""

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


class TelemetryStreams:
    """The message senders and their schedule; ``send_due(t)`` after each physics advance."""

    def __init__(
        self,
        autopilot: Px4Autopilot,
        encoder: mavlink.MAVLink,
        origin: GeodeticOrigin,
        local_origin_m: Vec3,
        rates_hz: Mapping[str, float] | None,
        time_boot_ms: Callable[[], int],
        sent: Callable[[], None],
    ) -> None:
        self.autopilot = autopilot
        self.encoder = encoder
        self.origin = origin
        self.local_origin_m = local_origin_m
        self._time_boot_ms = time_boot_ms
        self._sent = sent
        self.senders: dict[int, Callable[[], None]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,  # on request
        }
        rates = dict(DEFAULT_STREAM_RATES_HZ)
        rates.update(rates_hz or {})
        self.default_interval_s: dict[int, float] = {}
        for name, rate_hz in rates.items():
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if msg_id not in self.senders:
                raise ValueError(f"stream_rates_hz: {name!r} is not a message this vehicle sends")
            self.default_interval_s[msg_id] = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self.interval_s = dict(self.default_interval_s)
        self.next_due_s: dict[int, float] = {}

    def begin(self, t_s: float) -> None:
        for msg_id in self.interval_s:
            self.next_due_s[msg_id] = t_s

    def send_due(self, t_s: float) -> None:
        for msg_id, interval in self.interval_s.items():
            if interval <= 0.0 or t_s < self.next_due_s[msg_id]:
                continue
            self.senders[msg_id]()
            due = self.next_due_s[msg_id] + interval
            self.next_due_s[msg_id] = due if due > t_s else t_s + interval

    def set_interval(self, msg_id: int, interval_us: float, now_s: float) -> bool:
        """SET_MESSAGE_INTERVAL: 0 = default, < 0 = off; False for a message not streamed."""
        if msg_id not in self.default_interval_s:
            return False
        if interval_us == 0:
            interval = self.default_interval_s[msg_id]
        elif interval_us < 0:
            interval = 0.0
        else:
            interval = interval_us * 1e-6
        self.interval_s[msg_id] = interval
        self.next_due_s[msg_id] = now_s
        return True

    # ---------------------------------------------------------------- the messages

    def system_time(self) -> None:
        """PX4's UTC (the wall clock here, as a GNSS-synced PX4's) and its time since boot:
        what a companion lines its log up with the ULog by (ULog stamps are boot time)."""
        self.encoder.system_time_send(round(time.time() * 1e6), self._time_boot_ms())
        self._sent()

    def gps_global_origin(self) -> None:
        """Where the local frame's origin (EKF2's) is on the earth, as PX4 answers a request."""
        lat, lon, alt = self.origin.geodetic_from_world(self.local_origin_m)
        self.encoder.gps_global_origin_send(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0), self._time_boot_ms() * 1000
        )
        self._sent()

    def heartbeat(self) -> None:
        ap = self.autopilot
        self.encoder.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            ap.mode.base_mode(ap.armed),
            ap.mode.custom_mode,
            mavlink.MAV_STATE_ACTIVE if ap.armed else mavlink.MAV_STATE_STANDBY,
        )
        self._sent()

    def attitude(self) -> None:
        e = self.autopilot.reported()
        roll, pitch, yaw = euler_ned_from_world(e.roll_rad, e.pitch_rad, e.yaw_rad)
        p, q, r = frd_from_flu(self.autopilot.body_rates_flu)
        self.encoder.attitude_send(self._time_boot_ms(), roll, pitch, yaw, p, q, r)
        self._sent()

    def attitude_quaternion(self) -> None:
        e = self.autopilot.reported()
        w, x, y, z = quaternion_ned_from_world(e.roll_rad, e.pitch_rad, e.yaw_rad)
        p, q, r = frd_from_flu(self.autopilot.body_rates_flu)
        self.encoder.attitude_quaternion_send(self._time_boot_ms(), w, x, y, z, p, q, r)
        self._sent()

    def local_ned(self) -> tuple[Vec3, Vec3]:
        e = self.autopilot.reported()
        o = self.local_origin_m
        px, py, pz = e.position_m
        return ned_from_world((px - o[0], py - o[1], pz - o[2])), ned_from_world(e.velocity_mps)

    def local_position(self) -> None:
        (x, y, z), (vx, vy, vz) = self.local_ned()
        self.encoder.local_position_ned_send(self._time_boot_ms(), x, y, z, vx, vy, vz)
        self._sent()

    def global_fields(self) -> GlobalPositionFields:
        e = self.autopilot.reported()
        home_z = self.autopilot.home_m[2]
        return global_position_fields(self.origin, e.position_m, e.velocity_mps, e.yaw_rad, home_z)

    def global_position(self) -> None:
        f = self.global_fields()
        self.encoder.global_position_int_send(
            self._time_boot_ms(),
            f.lat_e7,
            f.lon_e7,
            f.alt_mm,
            f.relative_alt_mm,
            f.vx_cmps,
            f.vy_cmps,
            f.vz_cmps,
            f.hdg_cdeg,
        )
        self._sent()

    def home_position(self) -> None:
        home = self.autopilot.home_m
        lat, lon, alt = self.origin.geodetic_from_world(home)
        o = self.local_origin_m
        x, y, z = ned_from_world((home[0] - o[0], home[1] - o[1], home[2] - o[2]))
        self.encoder.home_position_send(
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000.0),
            x,
            y,
            z,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            time_usec=self._time_boot_ms() * 1000,
        )
        self._sent()

    def extended_sys_state(self) -> None:
        self.encoder.extended_sys_state_send(
            mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.autopilot.landed_state)
        )
        self._sent()

    def battery_fields(self) -> tuple[int, int, int]:
        """(remaining %, pack voltage mV, current cA)."""
        b = self.autopilot.battery
        return round(b.remaining * 100.0), round(b.voltage_v * 1000.0), round(b.current_a * 100.0)

    def sys_status(self) -> None:
        remaining, voltage_mv, current_ca = self.battery_fields()
        ap = self.autopilot
        healthy = SENSORS
        if not ap.armed and ap.commander.arming_refusal(ap.landed, ap.offboard_ok()) is not None:
            healthy &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        self.encoder.sys_status_send(
            SENSORS, SENSORS, healthy, 200, voltage_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
        )
        self._sent()

    def battery_status(self) -> None:
        remaining, voltage_mv, current_ca = self.battery_fields()
        cells = [voltage_mv // CELLS] * CELLS + [0xFFFF] * (10 - CELLS)
        self.encoder.battery_status_send(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            0x7FFF,
            cells,
            current_ca,
            round(self.autopilot.battery.consumed_mah),
            -1,
            remaining,
            charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_OK,
        )
        self._sent()

    def gps_raw(self) -> None:
        vx, vy, _ = self.autopilot.reported().velocity_mps
        f = self.global_fields()
        ground_speed = math.hypot(vx, vy)
        course = math.atan2(vx, vy)  # from north
        cog = round(math.degrees(course) * 100.0) % 36000 if ground_speed > 0.1 else 0xFFFF
        self.encoder.gps_raw_int_send(
            self._time_boot_ms() * 1000,
            mavlink.GPS_FIX_TYPE_3D_FIX,
            f.lat_e7,
            f.lon_e7,
            f.alt_mm,
            70,
            100,
            min(0xFFFE, round(ground_speed * 100.0)),
            cog,
            12,
            alt_ellipsoid=f.alt_mm,
            h_acc=500,
            v_acc=800,
            vel_acc=200,
        )
        self._sent()

    def autopilot_version(self) -> None:
        self.encoder.autopilot_version_send(
            CAPABILITIES,
            PX4_FLIGHT_SW_VERSION,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x4550_0000 + self.autopilot.system_id,
        )
        self._sent()
