"""One emulated PX4 autopilot per UAV, speaking MAVLink where a real PX4 would.

hil mode must exercise the unmodified MAVSDK path, so each vehicle is a
MAVLink system on its own loopback UDP socket behaving like PX4 SITL: it
sends from an ephemeral port to the companion's ``udpin://`` port, streams
PX4's telemetry at PX4-like rates, acknowledges every command to its sender,
and reproduces the PX4 behaviours the companion depends on (offboard needs
a setpoint stream, offboard loss fails over to Hold/Land, arming can be
refused, Takeoff/Hold/Land fly by themselves, landing disarms). Everything
inside is in the project's frames (world ENU, body FLU); NED/FRD appear
only in ``emulator.mavlink_frames`` calls at the edge.

Time: one clock (``loop.time`` by default, or injected) drives physics,
autopilot logic and telemetry schedules. Either the vehicle advances itself
in real time (``self_stepping=True``, a 200 Hz task) or the orchestrator
calls ``advance_to(clock())`` from its own loop.
"""

from __future__ import annotations

import asyncio
import collections
import enum
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.messages import AttitudeSetpoint, VehicleTelemetry
from emulator import px4_modes
from emulator.mavlink_frames import (
    GeodeticOrigin,
    GlobalPositionFields,
    euler_ned_from_world,
    flu_from_frd,
    frd_from_flu,
    global_position_fields,
    ned_from_world,
    normalised_quaternion,
    quaternion_ned_from_world,
    world_euler_from_quaternion_ned,
)
from emulator.px4_modes import Px4Mode
from emulator.quadrotor import GRAVITY_MPS2, PointMassQuadrotor, QuadrotorState, wrap_angle
from emulator.scenario import VehicleSpec

logger = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]

PX4_AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1
FORCE_MAGIC = 21196.0
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that overrides PX4's checks (arm) or in-air refusal."""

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
}
"""PX4's "onboard" link profile, roughly: fast state for a companion, the rest slow."""

_SENSORS = (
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
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)
_IGNORE_ROLL_RATE = 1
_IGNORE_PITCH_RATE = 2
_IGNORE_YAW_RATE = 4
_IGNORE_THRUST = 64
_IGNORE_ATTITUDE = 128
_MAX_CATCHUP_S = 0.25
_BATTERY_CELLS = 4
_BATTERY_CAPACITY_MAH = 5000.0


class OffboardLossAction(enum.Enum):
    """What PX4 switches to when offboard setpoints stop (COM_OBL_RC_ACT, no RC present)."""

    HOLD = "hold"
    LAND = "land"


class LandedState(enum.IntEnum):
    """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE), which MAVSDK turns into landed_state."""

    UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING


@dataclass(frozen=True)
class Px4Params:
    """The PX4 parameters this emulation honours, named after the PX4 ones they stand for.

    The position-control gains are PX4's multicopter defaults (MPC_*), which
    is what Hold/Takeoff/Land fly with on a stock airframe; tilt is further
    limited by the airframe (VehicleSpec.max_tilt_deg).
    """

    com_of_loss_t_s: float = 1.0
    offboard_loss_action: OffboardLossAction = OffboardLossAction.HOLD
    offboard_min_rate_hz: float = 2.0
    mis_takeoff_alt_m: float = 2.5
    mpc_tko_speed_mps: float = 1.5
    mpc_land_speed_mps: float = 0.7
    mpc_land_alt2_m: float = 5.0
    mpc_z_vel_max_dn_mps: float = 1.0
    mpc_z_vel_max_up_mps: float = 3.0
    mpc_xy_vel_max_mps: float = 5.0
    mpc_tiltmax_air_deg: float = 35.0
    mpc_xy_p: float = 0.95
    mpc_xy_vel_p_acc: float = 1.8
    mpc_xy_vel_i_acc: float = 0.4
    mpc_z_p: float = 1.0
    mpc_z_vel_p_acc: float = 4.0
    mpc_z_vel_i_acc: float = 2.0
    hold_brake_accel_mps2: float = 3.0
    land_detect_s: float = 0.5
    com_disarm_land_s: float = 2.0
    com_disarm_prflt_s: float = 10.0


@dataclass(frozen=True)
class SurfaceSample:
    """What lies under the vehicle: the surface's height and the velocity of that point.

    For a moving pad, ``velocity_mps`` is the velocity of the pad's point
    under the vehicle (rover velocity plus yaw rate × lever arm), so a
    vehicle resting on it is carried along correctly.
    """

    height_m: float
    velocity_mps: Vec3 = (0.0, 0.0, 0.0)


SurfaceFn = Callable[[float, float, float], SurfaceSample]
"""surface(x_m, y_m, t_s) on the vehicle's clock, world frame."""

WindFn = Callable[[float], np.ndarray]
"""wind(dt_s) → air velocity (3-vector) for the next physics step, like WindField.step."""


def flat_ground(x_m: float, y_m: float, t_s: float) -> SurfaceSample:
    """The default surface: level ground at z = 0, standing still."""
    return SurfaceSample(0.0)


@dataclass
class LinkStats:
    """What arrived and what was done with it; bad input is counted here, never raised."""

    datagrams_received: int = 0
    messages_received: int = 0
    messages_sent: int = 0
    malformed: int = 0
    unknown_ids: int = 0
    not_for_us: int = 0
    peer_heartbeats: int = 0
    unhandled: collections.Counter[str] = field(default_factory=collections.Counter)
    handler_errors: int = 0
    send_errors: int = 0
    commands: collections.Counter[str] = field(default_factory=collections.Counter)
    commands_denied: int = 0
    commands_unsupported: int = 0
    setpoints: int = 0
    setpoints_rejected: int = 0
    offboard_losses: int = 0
    physics_steps: int = 0
    physics_time_skipped_s: float = 0.0


@dataclass(frozen=True)
class ContactRecord:
    """The vehicle came down onto the surface: the truth the orchestrator scores from."""

    t_s: float
    position_m: Vec3
    velocity_mps: Vec3
    surface_velocity_mps: Vec3
    armed: bool
    mode: str


@dataclass(frozen=True)
class _OffboardSetpoint:
    """One SET_ATTITUDE_TARGET in project frames: an attitude, or body rates (FLU), plus thrust."""

    t_s: float
    thrust: float
    attitude_rad: Vec3 | None = None
    body_rates_radps: Vec3 | None = None


class _DatagramWriter:
    """The "file" pymavlink's encoder writes to: each packed message becomes one datagram."""

    def __init__(self, vehicle: EmulatedPx4) -> None:
        self._vehicle = vehicle

    def write(self, buf: bytes | bytearray) -> None:
        self._vehicle._send_datagram(bytes(buf))


class _Px4Protocol(asyncio.DatagramProtocol):
    def __init__(self, vehicle: EmulatedPx4, closed: asyncio.Future[None]) -> None:
        self._vehicle = vehicle
        self._closed = closed

    def datagram_received(self, data: bytes, addr: tuple[str | Any, int]) -> None:
        self._vehicle._on_datagram(data)

    def error_received(self, exc: Exception) -> None:
        # Loopback ICMP "port unreachable" while the companion is not up yet.
        self._vehicle.stats.send_errors += 1

    def connection_lost(self, exc: Exception | None) -> None:
        if not self._closed.done():
            self._closed.set_result(None)


def _clamp(value: float, low: float, high: float) -> float:
    return max(low, min(high, value))


def _body_rates_from_euler_rates(
    roll: float, pitch: float, d_roll: float, d_pitch: float, d_yaw: float
) -> Vec3:
    """Body rates (p, q, r) of ZYX Euler angle rates; valid for FLU/ENU and FRD/NED alike."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    return (d_roll - sp * d_yaw, cr * d_pitch + sr * cp * d_yaw, -sr * d_pitch + cr * cp * d_yaw)


def _euler_rates_from_body_rates(roll: float, pitch: float, rates: Vec3) -> Vec3:
    """Inverse of ``_body_rates_from_euler_rates`` (singular at ±90° pitch, clamped away)."""
    p, q, r = rates
    sr, cr = math.sin(roll), math.cos(roll)
    cp = max(math.cos(pitch), 1e-3)
    tp = math.sin(pitch) / cp
    return (p + (q * sr + r * cr) * tp, q * cr - r * sr, (q * sr + r * cr) / cp)


class EmulatedPx4:
    """An emulated PX4 quadrotor: a point mass, PX4's mode logic, and its MAVLink link.

    ``system_id`` is the UAV id (component 1). The vehicle binds
    ``host:local_port`` (0 = ephemeral) and sends to ``host:companion_port``,
    where MAVSDK listens with ``udpin://127.0.0.1:PORT``. The true state is
    ``airframe.state``; ``contacts`` lists every touchdown.

    A vehicle created above the surface starts armed and in Hold, as if it
    had taken off already (the paper's scenarios start in flight); pass
    ``start_airborne`` to force either way.
    """

    def __init__(
        self,
        system_id: int,
        companion_port: int,
        airframe: PointMassQuadrotor | None = None,
        *,
        spec: VehicleSpec | None = None,
        params: Px4Params | None = None,
        origin: GeodeticOrigin | None = None,
        local_origin_m: Vec3 = (0.0, 0.0, 0.0),
        surface: SurfaceFn = flat_ground,
        wind: WindFn | None = None,
        clock: Callable[[], float] | None = None,
        self_stepping: bool = True,
        physics_rate_hz: float = 200.0,
        stream_rates_hz: Mapping[str, float] | None = None,
        host: str = "127.0.0.1",
        local_port: int = 0,
        start_airborne: bool | None = None,
        refuse_arming: bool = False,
        refuse_offboard: bool = False,
        on_contact: Callable[[ContactRecord], None] | None = None,
    ) -> None:
        if not 1 <= system_id <= 255:
            raise ValueError(f"system_id must be 1..255, got {system_id}")
        self.system_id = system_id
        self.companion_addr = (host, companion_port)
        self.airframe = airframe or PointMassQuadrotor(
            spec or VehicleSpec(), QuadrotorState(np.zeros(3), np.zeros(3))
        )
        self.params = params or Px4Params()
        self.origin = origin or GeodeticOrigin()
        self.local_origin_m = local_origin_m
        self.surface = surface
        self.wind = wind
        self.refuse_arming = refuse_arming
        self.refuse_offboard = refuse_offboard
        self.on_contact = on_contact
        self.stats = LinkStats()
        self.contacts: list[ContactRecord] = []

        self._clock = clock
        self._self_stepping = self_stepping
        self._dt_s = 1.0 / physics_rate_hz
        self._host = host
        self._local_port = local_port
        rates = dict(DEFAULT_STREAM_RATES_HZ)
        rates.update(stream_rates_hz or {})
        self._stream_senders: dict[int, Callable[[], None]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeat,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._send_attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._send_attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._send_local_position,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._send_global_position,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._send_home_position,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._send_extended_sys_state,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._send_sys_status,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self._send_battery_status,
            mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: self._send_gps_raw,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._send_autopilot_version,
        }
        self._default_interval_s: dict[int, float] = {}
        for name, rate_hz in rates.items():
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
            if msg_id not in self._stream_senders:
                raise ValueError(f"stream_rates_hz: {name!r} is not a message this vehicle sends")
            self._default_interval_s[msg_id] = 1.0 / rate_hz if rate_hz > 0 else 0.0
        self._interval_s = dict(self._default_interval_s)
        self._next_due_s: dict[int, float] = {}

        self._encoder = mavlink.MAVLink(_DatagramWriter(self), system_id, PX4_AUTOPILOT_COMPONENT)
        self._parser = self._new_parser()
        self._transport: asyncio.DatagramTransport | None = None
        self._closed: asyncio.Future[None] | None = None
        self._task: asyncio.Task[None] | None = None

        self._t_s: float | None = None
        self._boot_t_s = 0.0
        self._setpoint_times: collections.deque[float] = collections.deque(maxlen=4)
        self._setpoint: _OffboardSetpoint | None = None
        self._rate_attitude: Vec3 | None = None
        self._integral = np.zeros(3)
        self._target_m = np.array(self.airframe.state.position_m, dtype=float)
        self._target_yaw_rad = self.airframe.state.yaw_rad
        self._last_euler: Vec3 = self._euler()
        self._body_rates_flu: Vec3 = (0.0, 0.0, 0.0)
        self._thrust_sp = 0.0
        self._consumed_mah = 0.0
        self._current_a = 0.0

        state = self.airframe.state
        ground = self.surface(float(state.position_m[0]), float(state.position_m[1]), 0.0)
        airborne = (
            start_airborne
            if start_airborne is not None
            else float(state.position_m[2]) > ground.height_m + 0.05
        )
        self._home_m: Vec3 = (
            float(state.position_m[0]),
            float(state.position_m[1]),
            ground.height_m,
        )
        self.mode: Px4Mode = px4_modes.HOLD
        self.armed = airborne
        self.in_contact = not airborne
        self.landed = not airborne
        self._contact_s = 0.0
        self._landed_s = 0.0
        self._armed_s = 0.0
        self._flew_since_arming = airborne
        if airborne:
            self._target_m = np.array(state.position_m, dtype=float)
            self._thrust_sp = state.thrust = self.airframe.spec.hover_thrust

    # ------------------------------------------------------------------ lifecycle

    @property
    def local_port(self) -> int:
        """The UDP port the vehicle sends from (known once started)."""
        if self._transport is None:
            return self._local_port
        return int(self._transport.get_extra_info("sockname")[1])

    @property
    def state(self) -> QuadrotorState:
        """The true state (world ENU, body FLU): what the orchestrator scores."""
        return self.airframe.state

    @property
    def time_s(self) -> float | None:
        """The clock time physics has been advanced to (None before the first step)."""
        return self._t_s

    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.mode == px4_modes.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode == px4_modes.AUTO_LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def truth(self) -> VehicleTelemetry:
        t_s = self._t_s if self._t_s is not None else 0.0
        return self.airframe.telemetry(t_s, armed=self.armed, landed=self.landed)

    async def start(self) -> None:
        """Bind the socket, start the clock and (if self-stepping) the real-time physics task."""
        if self._transport is not None:
            raise RuntimeError(f"vehicle {self.system_id} is already started")
        loop = asyncio.get_running_loop()
        if self._clock is None:
            self._clock = loop.time
        self._closed = loop.create_future()
        closed = self._closed
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Px4Protocol(self, closed), local_addr=(self._host, self._local_port)
        )
        self._transport = transport
        if self._t_s is None:
            self._begin(self._clock())
        if self._self_stepping:
            self._task = asyncio.create_task(
                self._run_real_time(), name=f"emulated-px4-{self.system_id}"
            )
            self._task.add_done_callback(self._report_task_failure)

    async def stop(self) -> None:
        """Stop stepping and close the socket; safe to call twice or without start()."""
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                current = asyncio.current_task()
                if current is not None and current.cancelling():
                    raise
        transport, self._transport = self._transport, None
        if transport is not None:
            transport.close()
            if self._closed is not None:
                await self._closed

    async def __aenter__(self) -> EmulatedPx4:
        await self.start()
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.stop()

    def _report_task_failure(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None:
            logger.error("vehicle %d physics stopped", self.system_id, exc_info=task.exception())

    def _begin(self, t_s: float) -> None:
        self._t_s = t_s
        self._boot_t_s = t_s
        for msg_id in self._interval_s:
            self._next_due_s[msg_id] = t_s

    async def _run_real_time(self) -> None:
        """Advance to the clock at the physics rate; sleeping on the loop, never blocking it."""
        loop = asyncio.get_running_loop()
        clock = self._clock or loop.time
        wake = loop.time()
        while True:
            self.advance_to(clock())
            wake += self._dt_s
            delay = wake - loop.time()
            if delay < -_MAX_CATCHUP_S:
                wake = loop.time()
            await asyncio.sleep(max(0.0, delay))

    # ------------------------------------------------------------------ time and physics

    def advance_to(self, t_s: float) -> None:
        """Run physics, autopilot and telemetry up to clock time ``t_s`` in fixed steps.

        Call this yourself (with ``self_stepping=False``) to drive the vehicle
        from the orchestrator's loop; ``t_s`` must be on the vehicle's clock.
        After a stall longer than 0.25 s the backlog is dropped (counted in
        ``stats.physics_time_skipped_s``) instead of replayed in one burst.
        """
        if self._t_s is None:
            self._begin(t_s)
        assert self._t_s is not None
        behind = t_s - self._t_s
        if behind > _MAX_CATCHUP_S:
            skipped = behind - _MAX_CATCHUP_S
            self._t_s += skipped
            self.stats.physics_time_skipped_s += skipped
        while self._t_s + self._dt_s <= t_s + 1e-9:
            self._t_s += self._dt_s
            self._physics_step(self._dt_s)
        self._send_due_streams()

    def _physics_step(self, dt: float) -> None:
        assert self._t_s is not None
        t = self._t_s
        self.stats.physics_steps += 1
        self._autopilot_logic(t, dt)
        setpoint = self._control_output(t, dt)
        self._thrust_sp = setpoint.thrust if self.armed else 0.0
        state = self.airframe.state
        velocity_before = tuple(float(v) for v in state.velocity_mps)
        if self.armed or not self.in_contact:
            wind = self.wind(dt) if self.wind is not None else np.zeros(3)
            self.airframe.step(setpoint if self.armed else self._idle(), wind, dt)
        ground = self.surface(float(state.position_m[0]), float(state.position_m[1]), t)
        if float(state.position_m[2]) <= ground.height_m:
            if not self.in_contact:
                self._record_contact(t, velocity_before, ground)
            self.in_contact = True
            if self.armed:
                state.position_m = np.array(
                    [state.position_m[0], state.position_m[1], ground.height_m]
                )
                state.velocity_mps = np.array(ground.velocity_mps, dtype=float)
            else:
                self.airframe.rest_on(ground.height_m, np.array(ground.velocity_mps))
        else:
            self.in_contact = False
        if self.in_contact and not self.armed:
            # Carried by the surface: integrate the position it moves us to.
            state.position_m = state.position_m + state.velocity_mps * dt
            state.position_m[2] = ground.height_m
        self._update_rates(dt)
        self._update_battery(dt)

    def _record_contact(self, t: float, velocity: tuple[float, ...], ground: SurfaceSample) -> None:
        p = self.airframe.state.position_m
        record = ContactRecord(
            t_s=t,
            position_m=(float(p[0]), float(p[1]), ground.height_m),
            velocity_mps=(velocity[0], velocity[1], velocity[2]),
            surface_velocity_mps=ground.velocity_mps,
            armed=self.armed,
            mode=self.mode.name,
        )
        self.contacts.append(record)
        if self.on_contact is not None:
            self.on_contact(record)

    def _euler(self) -> Vec3:
        s = self.airframe.state
        return (s.roll_rad, s.pitch_rad, s.yaw_rad)

    def _update_rates(self, dt: float) -> None:
        roll, pitch, yaw = self._euler()
        last = self._last_euler
        d = ((roll - last[0]) / dt, (pitch - last[1]) / dt, wrap_angle(yaw - last[2]) / dt)
        self._body_rates_flu = _body_rates_from_euler_rates(roll, pitch, *d)
        self._last_euler = (roll, pitch, yaw)

    def _update_battery(self, dt: float) -> None:
        """Coulomb counting with a current that follows thrust: enough for SYS_STATUS to move."""
        self._current_a = 0.5 + (30.0 * self._thrust_sp if self.armed else 0.0)
        self._consumed_mah += self._current_a * dt / 3.6

    # ------------------------------------------------------------------ PX4 behaviour

    def _idle(self) -> AttitudeSetpoint:
        return AttitudeSetpoint(0.0, 0.0, 0.0, self.airframe.state.yaw_rad, 0.0, 0.0)

    def _set_mode(self, mode: Px4Mode) -> None:
        """Enter ``mode`` the way PX4's navigator does: Hold brakes to a stop and stays there."""
        state = self.airframe.state
        self._integral = np.zeros(3)
        self._target_yaw_rad = state.yaw_rad
        if mode in (px4_modes.HOLD, px4_modes.AUTO_LAND):
            v_xy = state.velocity_mps[:2]
            braking = v_xy * float(np.linalg.norm(v_xy)) / (2.0 * self.params.hold_brake_accel_mps2)
            self._target_m = np.array(
                [
                    state.position_m[0] + braking[0],
                    state.position_m[1] + braking[1],
                    state.position_m[2],
                ]
            )
        if mode == px4_modes.OFFBOARD:
            self._rate_attitude = None
        self.mode = mode

    def _start_takeoff(self, altitude_amsl_m: float) -> None:
        state = self.airframe.state
        ground = self.surface(float(state.position_m[0]), float(state.position_m[1]), self._now())
        if math.isfinite(altitude_amsl_m):
            target_z = altitude_amsl_m - self.origin.altitude_amsl_m
        else:
            target_z = ground.height_m + self.params.mis_takeoff_alt_m
        self._set_mode(px4_modes.AUTO_TAKEOFF)
        self._target_m = np.array([state.position_m[0], state.position_m[1], target_z])

    def _arm(self) -> None:
        state = self.airframe.state
        ground = self.surface(float(state.position_m[0]), float(state.position_m[1]), self._now())
        self.armed = True
        self._armed_s = 0.0
        self._flew_since_arming = False
        # PX4 sets home where it arms.
        self._home_m = (float(state.position_m[0]), float(state.position_m[1]), ground.height_m)

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self._status_text(mavlink.MAV_SEVERITY_INFO, f"Disarmed by {reason}")
        if self.mode in (px4_modes.AUTO_LAND, px4_modes.AUTO_TAKEOFF):
            self._set_mode(px4_modes.HOLD)

    def _offboard_stream_ok(self, now: float) -> bool:
        """PX4's offboard availability: the last two setpoints < 1/min_rate apart, both recent."""
        if len(self._setpoint_times) < 2:
            return False
        max_gap = 1.0 / self.params.offboard_min_rate_hz
        last, previous = self._setpoint_times[-1], self._setpoint_times[-2]
        fresh = now - last <= min(max_gap, self.params.com_of_loss_t_s)
        return fresh and last - previous <= max_gap

    def _autopilot_logic(self, t: float, dt: float) -> None:
        """Commander and land detector, once per physics step."""
        p = self.params
        if self.mode == px4_modes.OFFBOARD:
            last = self._setpoint_times[-1] if self._setpoint_times else -math.inf
            if t - last > p.com_of_loss_t_s:
                self.stats.offboard_losses += 1
                self._status_text(mavlink.MAV_SEVERITY_WARNING, "Failsafe: offboard lost")
                action = p.offboard_loss_action
                self._set_mode(
                    px4_modes.AUTO_LAND if action is OffboardLossAction.LAND else px4_modes.HOLD
                )
        if self.mode == px4_modes.AUTO_TAKEOFF and self.airframe.state.position_m[2] >= (
            self._target_m[2] - 0.1
        ):
            target = self._target_m.copy()
            self._set_mode(px4_modes.HOLD)
            self._target_m = target

        self._contact_s = self._contact_s + dt if self.in_contact else 0.0
        low_thrust = self._thrust_sp < self.airframe.spec.hover_thrust
        was_landed = self.landed
        # PX4's land detector keeps "landed" until the thrust says take-off: arming on
        # the ground must not flip it, only a fresh touchdown has to wait it out.
        self.landed = self.in_contact and (
            not self.armed or (low_thrust and (was_landed or self._contact_s >= p.land_detect_s))
        )
        if self.landed and not was_landed and self.mode == px4_modes.HOLD:
            self._integral = np.zeros(3)
        self._landed_s = self._landed_s + dt if self.landed else 0.0
        if not self.armed:
            return
        self._armed_s += dt
        if not self.landed:
            self._flew_since_arming = True
        elif self._flew_since_arming and 0.0 < p.com_disarm_land_s <= self._landed_s:
            self._disarm("landing")
        elif not self._flew_since_arming and 0.0 < p.com_disarm_prflt_s <= self._armed_s:
            self._disarm("preflight timeout")

    def _control_output(self, t: float, dt: float) -> AttitudeSetpoint:
        """What PX4 hands its attitude loop: the companion's setpoint or its own position loop."""
        if not self.armed:
            return self._idle()
        if self.mode == px4_modes.OFFBOARD and self._setpoint is not None:
            return self._offboard_output(self._setpoint, t, dt)
        p = self.params
        if self.mode == px4_modes.HOLD and self.landed:
            return self._idle()
        if self.mode == px4_modes.AUTO_LAND:
            state = self.airframe.state
            ground = self.surface(float(state.position_m[0]), float(state.position_m[1]), t)
            high = state.position_m[2] - ground.height_m > p.mpc_land_alt2_m
            speed = p.mpc_z_vel_max_dn_mps if high else p.mpc_land_speed_mps
            return self._position_control(dt, climb_rate_mps=-speed)
        if self.mode == px4_modes.AUTO_TAKEOFF:
            return self._position_control(dt, max_climb_mps=p.mpc_tko_speed_mps)
        return self._position_control(dt)

    def _offboard_output(self, sp: _OffboardSetpoint, t: float, dt: float) -> AttitudeSetpoint:
        if sp.attitude_rad is not None:
            self._rate_attitude = None
            roll, pitch, yaw = sp.attitude_rad
            return AttitudeSetpoint(t, roll, pitch, yaw, 0.0, sp.thrust)
        assert sp.body_rates_radps is not None
        if self._rate_attitude is None:
            self._rate_attitude = self._euler()
        roll, pitch, yaw = self._rate_attitude
        d_roll, d_pitch, d_yaw = _euler_rates_from_body_rates(roll, pitch, sp.body_rates_radps)
        tilt = math.radians(self.airframe.spec.max_tilt_deg)
        roll = _clamp(roll + d_roll * dt, -tilt, tilt)
        pitch = _clamp(pitch + d_pitch * dt, -tilt, tilt)
        yaw = wrap_angle(yaw + d_yaw * dt)
        self._rate_attitude = (roll, pitch, yaw)
        return AttitudeSetpoint(t, roll, pitch, yaw, d_yaw, sp.thrust)

    def _position_control(
        self,
        dt: float,
        climb_rate_mps: float | None = None,
        max_climb_mps: float | None = None,
    ) -> AttitudeSetpoint:
        """PX4's cascaded multicopter position control, reduced to the point mass.

        Position error → velocity setpoint (P, limited) → acceleration (PI) →
        thrust vector → tilt + collective thrust through the hover thrust.
        ``climb_rate_mps`` replaces the vertical position loop (Land).
        """
        p, spec, state = self.params, self.airframe.spec, self.airframe.state
        error = self._target_m - state.position_m
        v_sp = np.zeros(3)
        v_sp[:2] = p.mpc_xy_p * error[:2]
        speed = float(np.linalg.norm(v_sp[:2]))
        if speed > p.mpc_xy_vel_max_mps:
            v_sp[:2] *= p.mpc_xy_vel_max_mps / speed
        if climb_rate_mps is None:
            up = min(p.mpc_z_vel_max_up_mps, max_climb_mps or math.inf)
            v_sp[2] = _clamp(p.mpc_z_p * error[2], -p.mpc_z_vel_max_dn_mps, up)
        else:
            v_sp[2] = climb_rate_mps
        v_error = v_sp - state.velocity_mps
        self._integral = np.clip(self._integral + v_error * dt, -2.0, 2.0)
        accel = np.array(
            [
                p.mpc_xy_vel_p_acc * v_error[0] + p.mpc_xy_vel_i_acc * self._integral[0],
                p.mpc_xy_vel_p_acc * v_error[1] + p.mpc_xy_vel_i_acc * self._integral[1],
                p.mpc_z_vel_p_acc * v_error[2] + p.mpc_z_vel_i_acc * self._integral[2],
            ]
        )
        force = accel + np.array([0.0, 0.0, GRAVITY_MPS2])
        force[2] = max(force[2], 0.1 * GRAVITY_MPS2)
        tilt_max = math.radians(min(p.mpc_tiltmax_air_deg, spec.max_tilt_deg))
        horizontal = math.hypot(force[0], force[1])
        limit = force[2] * math.tan(tilt_max)
        if horizontal > limit:
            force[:2] *= limit / horizontal
        yaw = self._target_yaw_rad
        c, s = math.cos(yaw), math.sin(yaw)
        forward = c * force[0] + s * force[1]
        left = -s * force[0] + c * force[1]
        pitch = math.atan2(forward, force[2])
        roll = math.atan2(-left, math.hypot(forward, force[2]))
        thrust = _clamp(float(np.linalg.norm(force)) / GRAVITY_MPS2 * spec.hover_thrust, 0.0, 1.0)
        return AttitudeSetpoint(self._t_s or 0.0, roll, pitch, yaw, 0.0, thrust)

    # ------------------------------------------------------------------ receiving

    def _now(self) -> float:
        if self._clock is not None:
            return self._clock()
        return self._t_s if self._t_s is not None else 0.0

    def _new_parser(self) -> mavlink.MAVLink:
        parser = mavlink.MAVLink(None, self.system_id, PX4_AUTOPILOT_COMPONENT)
        parser.robust_parsing = True
        return parser

    def _on_datagram(self, data: bytes) -> None:
        """Parse one datagram on its own: a truncated tail must not corrupt the next one."""
        self.stats.datagrams_received += 1
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:
            # pymavlink raises on a few inputs even with robust parsing (e.g. bad lengths).
            self.stats.malformed += 1
            self._parser = self._new_parser()
            return
        if self._parser.buf_len() > 0:
            self.stats.malformed += 1
            self._parser = self._new_parser()
        for message in messages:
            try:
                self._dispatch(message)
            except Exception:
                self.stats.handler_errors += 1
                logger.exception("vehicle %d: handling %s failed", self.system_id, message)

    def _dispatch(self, message: mavlink.MAVLink_message) -> None:
        if isinstance(message, mavlink.MAVLink_bad_data):
            self.stats.malformed += 1
            return
        if isinstance(message, mavlink.MAVLink_unknown):
            self.stats.unknown_ids += 1
            return
        self.stats.messages_received += 1
        kind = message.get_type()
        if kind == "COMMAND_LONG":
            self._on_command(message, tuple(getattr(message, f"param{i}") for i in range(1, 8)))
        elif kind == "COMMAND_INT":
            m = message
            params = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
            self._on_command(message, params)
        elif kind == "SET_ATTITUDE_TARGET":
            self._on_attitude_target(message)
        elif kind == "HEARTBEAT":
            self.stats.peer_heartbeats += 1
        elif kind == "PING":
            self._on_ping(message)
        elif kind == "TIMESYNC":
            self._on_timesync(message)
        else:
            self.stats.unhandled[kind] += 1

    def _addressed_to_us(self, target_system: int, target_component: int) -> bool:
        ours = target_system in (0, self.system_id) and target_component in (
            0,
            PX4_AUTOPILOT_COMPONENT,
        )
        if not ours:
            self.stats.not_for_us += 1
        return ours

    def _on_attitude_target(self, m: mavlink.MAVLink_set_attitude_target_message) -> None:
        if not self._addressed_to_us(m.target_system, m.target_component):
            return
        mask = m.type_mask
        previous = self._setpoint
        thrust = (
            (previous.thrust if previous else self.airframe.spec.hover_thrust)
            if mask & _IGNORE_THRUST
            else m.thrust
        )
        attitude: Vec3 | None = None
        rates: Vec3 | None = None
        if not mask & _IGNORE_ATTITUDE:
            q = normalised_quaternion(tuple(m.q))
            if q is not None:
                attitude = world_euler_from_quaternion_ned(q)
        else:
            frd = (
                0.0 if mask & _IGNORE_ROLL_RATE else m.body_roll_rate,
                0.0 if mask & _IGNORE_PITCH_RATE else m.body_pitch_rate,
                0.0 if mask & _IGNORE_YAW_RATE else m.body_yaw_rate,
            )
            if all(math.isfinite(r) for r in frd):
                rates = flu_from_frd(frd)
        if (attitude is None and rates is None) or not math.isfinite(thrust):
            self.stats.setpoints_rejected += 1
            return
        now = self._now()
        self.stats.setpoints += 1
        self._setpoint_times.append(now)
        self._setpoint = _OffboardSetpoint(now, _clamp(thrust, 0.0, 1.0), attitude, rates)

    def _on_ping(self, m: mavlink.MAVLink_ping_message) -> None:
        if m.target_system == 0 and m.target_component == 0:
            self._encoder.ping_send(m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent())
            self.stats.messages_sent += 1

    def _on_timesync(self, m: mavlink.MAVLink_timesync_message) -> None:
        if m.tc1 == 0:
            self._encoder.timesync_send(round(self._now() * 1e9), m.ts1)
            self.stats.messages_sent += 1

    # ------------------------------------------------------------------ commands

    def _on_command(self, m: mavlink.MAVLink_message, params: tuple[float, ...]) -> None:
        if not self._addressed_to_us(m.target_system, m.target_component):
            return
        name = mavlink.enums["MAV_CMD"].get(m.command)
        self.stats.commands[name.name if name else str(m.command)] += 1
        handlers: dict[int, Callable[[tuple[float, ...]], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._cmd_get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_version,
        }
        handler = handlers.get(m.command)
        result = handler(params) if handler else mavlink.MAV_RESULT_UNSUPPORTED
        if result == mavlink.MAV_RESULT_DENIED:
            self.stats.commands_denied += 1
        elif result == mavlink.MAV_RESULT_UNSUPPORTED:
            self.stats.commands_unsupported += 1
        self._encoder.command_ack_send(
            m.command,
            result,
            target_system=m.get_srcSystem(),
            target_component=m.get_srcComponent(),
        )
        self.stats.messages_sent += 1

    def _cmd_arm_disarm(self, params: tuple[float, ...]) -> int:
        arm, force = params[0], params[1] == FORCE_MAGIC
        if arm == 1.0:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            reason = self._arming_refusal()
            if reason and not force:
                self._status_text(mavlink.MAV_SEVERITY_CRITICAL, f"Arming denied: {reason}")
                return mavlink.MAV_RESULT_DENIED
            self._arm()
            return mavlink.MAV_RESULT_ACCEPTED
        if arm == 0.0:
            if not self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if not self.landed and not force:
                self._status_text(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
                return mavlink.MAV_RESULT_DENIED
            self._disarm("command")
            return mavlink.MAV_RESULT_ACCEPTED
        return mavlink.MAV_RESULT_DENIED

    def _arming_refusal(self) -> str | None:
        """PX4's pre-arm checks as far as they apply here, or None when arming is allowed."""
        if self.refuse_arming:
            return "preflight checks failed"
        if not self.landed:
            return "not landed"
        if self.mode == px4_modes.OFFBOARD and not self._offboard_stream_ok(self._now()):
            return "offboard signal lost"
        return None

    def _cmd_takeoff(self, params: tuple[float, ...]) -> int:
        if not self.armed:
            return mavlink.MAV_RESULT_DENIED
        self._start_takeoff(params[6])
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_land(self, params: tuple[float, ...]) -> int:
        self._set_mode(px4_modes.AUTO_LAND)
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_set_mode(self, params: tuple[float, ...]) -> int:
        mode = px4_modes.mode_from_set_mode(params[0], params[1], params[2])
        if mode == px4_modes.OFFBOARD:
            if self.refuse_offboard or not self._offboard_stream_ok(self._now()):
                return mavlink.MAV_RESULT_DENIED
            if self.mode != px4_modes.OFFBOARD:
                self._set_mode(mode)
            return mavlink.MAV_RESULT_ACCEPTED
        if mode == px4_modes.HOLD or mode == px4_modes.AUTO_LAND:
            if self.mode != mode:
                self._set_mode(mode)
            return mavlink.MAV_RESULT_ACCEPTED
        if mode == px4_modes.AUTO_TAKEOFF:
            return self._cmd_takeoff((math.nan,) * 7)
        # No RC on an emulated vehicle (manual modes), no mission, no return: as PX4 would.
        return mavlink.MAV_RESULT_DENIED

    def _cmd_set_message_interval(self, params: tuple[float, ...]) -> int:
        msg_id, interval_us = int(params[0]), params[1]
        if msg_id not in self._default_interval_s:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if interval_us == 0:
            interval = self._default_interval_s[msg_id]
        elif interval_us < 0:
            interval = 0.0
        else:
            interval = interval_us * 1e-6
        self._interval_s[msg_id] = interval
        self._next_due_s[msg_id] = self._t_s if self._t_s is not None else 0.0
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_get_message_interval(self, params: tuple[float, ...]) -> int:
        msg_id = int(params[0])
        if msg_id not in self._default_interval_s:
            return mavlink.MAV_RESULT_UNSUPPORTED
        interval = self._interval_s[msg_id]
        self._encoder.message_interval_send(msg_id, round(interval * 1e6) if interval > 0 else -1)
        self.stats.messages_sent += 1
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, params: tuple[float, ...]) -> int:
        sender = self._stream_senders.get(int(params[0]))
        if sender is None:
            return mavlink.MAV_RESULT_UNSUPPORTED
        sender()
        return mavlink.MAV_RESULT_ACCEPTED

    def _cmd_request_version(self, params: tuple[float, ...]) -> int:
        self._send_autopilot_version()
        return mavlink.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ sending

    def _send_datagram(self, data: bytes) -> None:
        transport = self._transport
        if transport is None or transport.is_closing():
            return
        transport.sendto(data, self.companion_addr)

    def _send_due_streams(self) -> None:
        if self._transport is None or self._t_s is None:
            return
        t = self._t_s
        for msg_id, interval in self._interval_s.items():
            if interval <= 0.0 or t < self._next_due_s[msg_id]:
                continue
            self._stream_senders[msg_id]()
            due = self._next_due_s[msg_id] + interval
            self._next_due_s[msg_id] = due if due > t else t + interval

    def _time_boot_ms(self) -> int:
        t = self._t_s if self._t_s is not None else self._boot_t_s
        return max(0, round((t - self._boot_t_s) * 1000.0)) & 0xFFFFFFFF

    def _status_text(self, severity: int, text: str) -> None:
        if self._transport is None:
            return
        self._encoder.statustext_send(severity, text.encode()[:50])
        self.stats.messages_sent += 1

    def _sent(self) -> None:
        self.stats.messages_sent += 1

    def _send_heartbeat(self) -> None:
        self._encoder.heartbeat_send(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            self.mode.base_mode(self.armed),
            self.mode.custom_mode,
            mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY,
        )
        self._sent()

    def _send_attitude(self) -> None:
        roll, pitch, yaw = euler_ned_from_world(*self._euler())
        p, q, r = frd_from_flu(self._body_rates_flu)
        self._encoder.attitude_send(self._time_boot_ms(), roll, pitch, yaw, p, q, r)
        self._sent()

    def _send_attitude_quaternion(self) -> None:
        w, x, y, z = quaternion_ned_from_world(*self._euler())
        p, q, r = frd_from_flu(self._body_rates_flu)
        self._encoder.attitude_quaternion_send(self._time_boot_ms(), w, x, y, z, p, q, r)
        self._sent()

    def _local_ned(self) -> tuple[Vec3, Vec3]:
        s = self.airframe.state
        o = self.local_origin_m
        rel = (
            float(s.position_m[0]) - o[0],
            float(s.position_m[1]) - o[1],
            float(s.position_m[2]) - o[2],
        )
        vel = (float(s.velocity_mps[0]), float(s.velocity_mps[1]), float(s.velocity_mps[2]))
        return ned_from_world(rel), ned_from_world(vel)

    def _send_local_position(self) -> None:
        (x, y, z), (vx, vy, vz) = self._local_ned()
        self._encoder.local_position_ned_send(self._time_boot_ms(), x, y, z, vx, vy, vz)
        self._sent()

    def _global_fields(self) -> GlobalPositionFields:
        s = self.airframe.state
        position = (float(s.position_m[0]), float(s.position_m[1]), float(s.position_m[2]))
        velocity = (float(s.velocity_mps[0]), float(s.velocity_mps[1]), float(s.velocity_mps[2]))
        return global_position_fields(self.origin, position, velocity, s.yaw_rad, self._home_m[2])

    def _send_global_position(self) -> None:
        f = self._global_fields()
        self._encoder.global_position_int_send(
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

    def _send_home_position(self) -> None:
        home = self._home_m
        lat, lon, alt = self.origin.geodetic_from_world(home)
        o = self.local_origin_m
        x, y, z = ned_from_world((home[0] - o[0], home[1] - o[1], home[2] - o[2]))
        self._encoder.home_position_send(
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

    def _send_extended_sys_state(self) -> None:
        self._encoder.extended_sys_state_send(
            mavlink.MAV_VTOL_STATE_UNDEFINED, int(self.landed_state)
        )
        self._sent()

    def _battery(self) -> tuple[int, int, int]:
        """(remaining %, pack voltage mV, current cA) from the coulomb count."""
        remaining = _clamp(1.0 - self._consumed_mah / _BATTERY_CAPACITY_MAH, 0.0, 1.0)
        cell_v = 3.5 + 0.7 * remaining - 0.004 * self._current_a
        return (
            round(remaining * 100.0),
            round(cell_v * _BATTERY_CELLS * 1000.0),
            round(self._current_a * 100.0),
        )

    def _send_sys_status(self) -> None:
        remaining, voltage_mv, current_ca = self._battery()
        healthy = _SENSORS
        if self._arming_refusal() is not None and not self.armed:
            healthy &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        self._encoder.sys_status_send(
            _SENSORS, _SENSORS, healthy, 200, voltage_mv, current_ca, remaining, 0, 0, 0, 0, 0, 0
        )
        self._sent()

    def _send_battery_status(self) -> None:
        remaining, voltage_mv, current_ca = self._battery()
        cells = [voltage_mv // _BATTERY_CELLS] * _BATTERY_CELLS + [0xFFFF] * (10 - _BATTERY_CELLS)
        self._encoder.battery_status_send(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            0x7FFF,
            cells,
            current_ca,
            round(self._consumed_mah),
            -1,
            remaining,
            charge_state=mavlink.MAV_BATTERY_CHARGE_STATE_OK,
        )
        self._sent()

    def _send_gps_raw(self) -> None:
        s = self.airframe.state
        f = self._global_fields()
        ground_speed = math.hypot(float(s.velocity_mps[0]), float(s.velocity_mps[1]))
        course = math.atan2(float(s.velocity_mps[0]), float(s.velocity_mps[1]))  # from north
        cog = round(math.degrees(course) * 100.0) % 36000 if ground_speed > 0.1 else 0xFFFF
        self._encoder.gps_raw_int_send(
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

    def _send_autopilot_version(self) -> None:
        self._encoder.autopilot_version_send(
            _CAPABILITIES,
            PX4_FLIGHT_SW_VERSION,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x4550_0000 + self.system_id,
        )
        self._sent()
