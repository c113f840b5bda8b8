"""The emulated PX4 on MAVLink: a ``Px4Autopilot`` behind a loopback UDP socket, like PX4 SITL.

hil mode and ``emulator vehicle`` must exercise unmodified MAVLink clients
(MAVSDK, pymavlink, ground stations), so each vehicle is a MAVLink system
on its own UDP socket: it sends from an ephemeral port to the companion's
``udpin://`` port, streams PX4's telemetry (``streams``), acknowledges
every command to its sender (``command_handlers``) and hands setpoints to
the autopilot, which holds all the behaviour. Everything inside is in the
project's frames (world ENU, body FLU); NED/FRD appear only in
``emulator.mavlink_frames`` calls at this edge.

Time: one clock (``loop.time`` by default, or injected) drives physics,
autopilot logic and telemetry schedules. Either the vehicle advances itself
in real time (``self_stepping=True``, a 200 Hz task) or the orchestrator
calls ``advance_to(clock())`` from its own loop.

Fault hooks for hil: ``rc_mode_switch(mode)`` (the pilot's RC),
``refuse_arming``, ``refuse_offboard``, and ``telemetry_blackout_until(t)``
(every outgoing datagram dropped until clock time ``t``, as a radio that
stops delivering the autopilot's telemetry).
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.messages import AttitudeSetpoint, VehicleTelemetry
from emulator.mavlink_frames import (
    GeodeticOrigin,
    flu_from_frd,
    normalised_quaternion,
    world_euler_from_quaternion_ned,
    world_from_ned,
)
from emulator.px4 import modes, position_targets
from emulator.px4.autopilot import EstimateFn, Px4Autopilot
from emulator.px4.command_handlers import CommandHandlers
from emulator.px4.commander import MavResult, Severity
from emulator.px4.land_detector import LandedState
from emulator.px4.mavlink_mission import MissionProtocol
from emulator.px4.mavlink_params import ParamProtocol
from emulator.px4.modes import Px4Mode
from emulator.px4.params import Px4Params
from emulator.px4.streams import TelemetryStreams
from emulator.px4.world import ContactRecord, SurfaceFn, Vec3, WindFn, flat_ground
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec

logger = logging.getLogger(__name__)

PX4_AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1
_IGNORE_ROLL_RATE = 1
_IGNORE_PITCH_RATE = 2
_IGNORE_YAW_RATE = 4
_IGNORE_THRUST = 64
_IGNORE_ATTITUDE = 128
_MAX_CATCHUP_S = 0.25
_MISSION_MESSAGES = frozenset(
    (
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_ITEM",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
    )
)


@dataclass
class LinkStats:
    """What arrived and what was done with it; bad input is counted here, never raised."""

    datagrams_received: int = 0
    messages_received: int = 0
    messages_sent: int = 0
    datagrams_dropped: int = 0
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
    landing_targets: int = 0
    offboard_losses: int = 0
    physics_steps: int = 0
    physics_time_skipped_s: float = 0.0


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
        self._vehicle._stats.send_errors += 1

    def connection_lost(self, exc: Exception | None) -> None:
        if not self._closed.done():
            self._closed.set_result(None)


class EmulatedPx4:
    """An emulated PX4 quadrotor on MAVLink: ``autopilot`` behind a UDP socket.

    ``system_id`` is the UAV id (component 1). The vehicle binds
    ``host:local_port`` (0 = ephemeral) and sends to ``host:companion_port``,
    where MAVSDK listens with ``udpin://127.0.0.1:PORT``. The true state is
    ``state``; ``contacts`` lists every touchdown.

    A vehicle created above the surface starts armed and in ``start_mode``
    (Hold by default here), as if it had taken off already (the paper's
    scenarios start in flight); pass ``start_airborne`` to force either way.

    Given an ``autopilot`` (another link's), this is a second MAVLink
    instance of that PX4, as PX4 SITL runs one for the API (14540) and one
    for a ground station (14550): it streams and answers commands, and its
    ``advance_to`` never steps the physics the owner steps.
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
        start_mode: Px4Mode = modes.HOLD,
        refuse_arming: bool = False,
        refuse_offboard: bool = False,
        on_contact: Callable[[ContactRecord], None] | None = None,
        estimate: EstimateFn | None = None,
        surface_top_m: float = math.inf,
        autopilot: Px4Autopilot | None = None,
    ) -> None:
        self._owns_physics = autopilot is None
        if autopilot is None:
            airframe = airframe or PointMassQuadrotor(
                spec or VehicleSpec(), QuadrotorState(np.zeros(3), np.zeros(3))
            )
            autopilot = Px4Autopilot(
                system_id,
                airframe,
                params,
                surface=surface,
                wind=wind,
                start_airborne=start_airborne,
                start_mode=start_mode,
                estimate=estimate,
                surface_top_m=surface_top_m,
                on_contact=on_contact,
                on_status=self._status_text,
            )
            autopilot.refuse_arming = refuse_arming
            autopilot.refuse_offboard = refuse_offboard
        else:  # a second MAVLink instance of the same PX4 (a ground station's link)
            if autopilot.system_id != system_id:
                raise ValueError(f"autopilot {autopilot.system_id} is not system {system_id}")
            first = autopilot.on_status

            def both(severity: Severity, text: str) -> None:
                first(severity, text)
                self._status_text(severity, text)

            autopilot.on_status = both
        self.autopilot = autopilot
        self.system_id = system_id
        self.companion_addr = (host, companion_port)
        self.origin = origin or GeodeticOrigin()
        self.local_origin_m = local_origin_m
        self._stats = LinkStats()

        self._clock = clock
        self._self_stepping = self_stepping
        self._dt_s = 1.0 / physics_rate_hz
        self._host = host
        self._local_port = local_port
        self._encoder = mavlink.MAVLink(_DatagramWriter(self), system_id, PX4_AUTOPILOT_COMPONENT)
        self.streams = TelemetryStreams(
            self.autopilot,
            self._encoder,
            self.origin,
            local_origin_m,
            stream_rates_hz,
            self._time_boot_ms,
            self.count_sent,
        )
        self.commands = CommandHandlers(self)
        self.params_protocol = ParamProtocol(self.autopilot, self._encoder, self.count_sent)
        self.mission_protocol = MissionProtocol(
            self.autopilot, self._encoder, self.origin, local_origin_m, self.count_sent
        )
        self._parser = self._new_parser()
        self._transport: asyncio.DatagramTransport | None = None
        self._closed: asyncio.Future[None] | None = None
        self._task: asyncio.Task[None] | None = None
        self._t_s: float | None = None
        self._boot_t_s = 0.0
        self._blackout_until_s = -math.inf

    # ------------------------------------------------------------------ the autopilot's face

    @property
    def airframe(self) -> PointMassQuadrotor:
        return self.autopilot.airframe

    @property
    def state(self) -> QuadrotorState:
        """The true state (world ENU, body FLU): what the orchestrator scores."""
        return self.autopilot.state

    @property
    def params(self) -> Px4Params:
        return self.autopilot.params

    @params.setter
    def params(self, value: Px4Params) -> None:
        self.autopilot.params = value

    @property
    def mode(self) -> Px4Mode:
        return self.autopilot.mode

    @property
    def armed(self) -> bool:
        return self.autopilot.armed

    @property
    def landed(self) -> bool:
        return self.autopilot.landed

    @property
    def landed_state(self) -> LandedState:
        return self.autopilot.landed_state

    @property
    def contacts(self) -> list[ContactRecord]:
        return self.autopilot.contacts

    @property
    def refuse_arming(self) -> bool:
        return self.autopilot.refuse_arming

    @refuse_arming.setter
    def refuse_arming(self, value: bool) -> None:
        self.autopilot.refuse_arming = value

    @property
    def refuse_offboard(self) -> bool:
        return self.autopilot.refuse_offboard

    @refuse_offboard.setter
    def refuse_offboard(self, value: bool) -> None:
        self.autopilot.refuse_offboard = value

    @property
    def stats(self) -> LinkStats:
        self._stats.offboard_losses = self.autopilot.commander.offboard_losses
        return self._stats

    @property
    def offboard_setpoint(self) -> AttitudeSetpoint | None:
        """The last attitude setpoint the companion streamed (FLU/ENU), None before one."""
        return self.autopilot.offboard.attitude

    def rc_mode_switch(self, mode: Px4Mode) -> bool:
        """The pilot's RC mode switch (takeover, or the operator's engage by RC)."""
        return self.autopilot.rc_mode_switch(mode, t_s=self.now())

    def rc_signal(self, present: bool) -> None:
        """Fault injection: the pilot's RC signal stops (or comes back): NAV_RCL_ACT applies."""
        self.autopilot.rc_signal(present, t_s=self.now())

    def telemetry_blackout_until(self, t_s: float) -> None:
        """Drop every outgoing datagram until clock time ``t_s`` (telemetry-loss fault)."""
        self._blackout_until_s = t_s

    def truth(self) -> VehicleTelemetry:
        t_s = self._t_s if self._t_s is not None else 0.0
        return self.airframe.telemetry(t_s, armed=self.armed, landed=self.landed)

    # ------------------------------------------------------------------ lifecycle

    @property
    def local_port(self) -> int:
        """The UDP port the vehicle sends from (known once started)."""
        if self._transport is None:
            return self._local_port
        return int(self._transport.get_extra_info("sockname")[1])

    @property
    def time_s(self) -> float | None:
        """The clock time physics has been advanced to (None before the first step)."""
        return self._t_s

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
        if self._owns_physics:
            self.autopilot.t_s = t_s
        self.streams.begin(t_s)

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
        if not self._owns_physics:
            self._t_s = max(self._t_s, t_s)
            if self._transport is not None:
                self.streams.send_due(self._t_s)
                self.mission_protocol.poll()
            return
        behind = t_s - self._t_s
        if behind > _MAX_CATCHUP_S:
            skipped = behind - _MAX_CATCHUP_S
            self._t_s += skipped
            self._stats.physics_time_skipped_s += skipped
        while self._t_s + self._dt_s <= t_s + 1e-9:
            self._t_s += self._dt_s
            self._stats.physics_steps += 1
            self.autopilot.step(self._t_s, self._dt_s)
        if self._transport is not None:
            self.streams.send_due(self._t_s)
            self.mission_protocol.poll()

    def now(self) -> float:
        """The vehicle's clock now (the injected one, or physics time before start)."""
        if self._clock is not None:
            return self._clock()
        return self._t_s if self._t_s is not None else 0.0

    def physics_time(self) -> float:
        return self._t_s if self._t_s is not None else 0.0

    # ------------------------------------------------------------------ receiving

    def _new_parser(self) -> mavlink.MAVLink:
        parser = mavlink.MAVLink(None, self.system_id, PX4_AUTOPILOT_COMPONENT)
        parser.robust_parsing = True
        return parser

    def _on_datagram(self, data: bytes) -> None:
        """Parse one datagram on its own: a truncated tail must not corrupt the next one."""
        self._stats.datagrams_received += 1
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:
            # pymavlink raises on a few inputs even with robust parsing (e.g. bad lengths).
            self._stats.malformed += 1
            self._parser = self._new_parser()
            return
        if self._parser.buf_len() > 0:
            self._stats.malformed += 1
            self._parser = self._new_parser()
        for message in messages:
            try:
                self._dispatch(message)
            except Exception:
                self._stats.handler_errors += 1
                logger.exception("vehicle %d: handling %s failed", self.system_id, message)

    def _dispatch(self, message: mavlink.MAVLink_message) -> None:
        stats = self._stats
        if isinstance(message, mavlink.MAVLink_bad_data):
            stats.malformed += 1
            return
        if isinstance(message, mavlink.MAVLink_unknown):
            stats.unknown_ids += 1
            return
        stats.messages_received += 1
        kind = message.get_type()
        if kind == "COMMAND_LONG":
            self._on_command(message, tuple(getattr(message, f"param{i}") for i in range(1, 8)))
        elif kind == "COMMAND_INT":
            m = message
            x, y = float(m.x), float(m.y)
            if m.frame in position_targets.GLOBAL_FRAMES or m.frame in (0, 3, 10):
                x, y = x * 1e-7, y * 1e-7  # degrees × 1e7, as PX4's receiver converts
            params = (m.param1, m.param2, m.param3, m.param4, x, y, m.z)
            self._on_command(message, params, m.frame)
        elif kind == "SET_ATTITUDE_TARGET":
            self._on_attitude_target(message)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._on_position_target(message, is_global=False)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._on_position_target(message, is_global=True)
        elif kind == "PARAM_REQUEST_LIST":
            if self._addressed_to_us(message.target_system, message.target_component):
                self.params_protocol.request_list()
        elif kind == "PARAM_REQUEST_READ":
            if self._addressed_to_us(message.target_system, message.target_component):
                self.params_protocol.request_read(message.param_id, message.param_index)
        elif kind == "PARAM_SET":
            if self._addressed_to_us(message.target_system, message.target_component):
                self.params_protocol.set(message.param_id, message.param_value, message.param_type)
        elif kind == "LANDING_TARGET":
            self._on_landing_target(message)
        elif kind in _MISSION_MESSAGES:
            self._on_mission(message, kind)
        elif kind == "HEARTBEAT":
            stats.peer_heartbeats += 1
        elif kind == "PING":
            self._on_ping(message)
        elif kind == "TIMESYNC":
            self._on_timesync(message)
        else:
            stats.unhandled[kind] += 1

    def _addressed_to_us(self, target_system: int, target_component: int) -> bool:
        ours = target_system in (0, self.system_id) and target_component in (
            0,
            PX4_AUTOPILOT_COMPONENT,
        )
        if not ours:
            self._stats.not_for_us += 1
        return ours

    def _on_attitude_target(self, m: mavlink.MAVLink_set_attitude_target_message) -> None:
        if not self._addressed_to_us(m.target_system, m.target_component):
            return
        mask = m.type_mask
        offboard = self.autopilot.offboard
        if mask & _IGNORE_THRUST:
            thrust = offboard.thrust if offboard.has_setpoint else self.airframe.spec.hover_thrust
        else:
            thrust = m.thrust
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
            self._stats.setpoints_rejected += 1
            return
        now = self.now()
        self._stats.setpoints += 1
        thrust = max(0.0, min(1.0, thrust))
        if attitude is not None:
            roll, pitch, yaw = attitude
            setpoint = AttitudeSetpoint(now, roll, pitch, yaw, 0.0, thrust)
            self.autopilot.offboard_attitude(now, setpoint)
        else:
            assert rates is not None
            self.autopilot.offboard_rates(now, rates, thrust)

    def _on_position_target(self, m: mavlink.MAVLink_message, is_global: bool) -> None:
        if not self._addressed_to_us(m.target_system, m.target_component):
            return
        ap = self.autopilot
        velocity = (m.vx, m.vy, m.vz)
        accel = (m.afx, m.afy, m.afz)
        if is_global:
            target = position_targets.global_target(
                m.coordinate_frame,
                m.type_mask,
                m.lat_int,
                m.lon_int,
                m.alt,
                velocity,
                accel,
                m.yaw,
                m.yaw_rate,
                self.origin,
                ap.home_m,
            )
        else:
            e = ap.reported()  # PX4's local frame is its estimate
            target = position_targets.local_target(
                m.coordinate_frame,
                m.type_mask,
                (m.x, m.y, m.z),
                velocity,
                accel,
                m.yaw,
                m.yaw_rate,
                e.position_m,
                e.yaw_rad,
                self.local_origin_m,
            )
        if target is None:
            self._stats.setpoints_rejected += 1
            return
        self._stats.setpoints += 1
        setpoint, yaw_rate = target
        ap.offboard_trajectory(self.now(), setpoint, yaw_rate)

    def _on_landing_target(self, m: mavlink.MAVLink_landing_target_message) -> None:
        """LANDING_TARGET as PX4's receiver takes it: a position in LOCAL_NED, or angles."""
        ap = self.autopilot
        e = ap.reported()
        if m.position_valid and m.frame == mavlink.MAV_FRAME_LOCAL_NED:
            east, north, up = world_from_ned((m.x, m.y, m.z))
            o = self.local_origin_m
            target = (east + o[0], north + o[1], up + o[2])
        elif m.distance > 0.0 and all(math.isfinite(a) for a in (m.angle_x, m.angle_y)):
            # Angles of a levelled down-looking sensor: x about forward (right +), y forward +.
            tx, ty = math.tan(m.angle_x), math.tan(m.angle_y)
            below = m.distance / math.sqrt(1.0 + tx * tx + ty * ty)
            forward, right = ty * below, tx * below
            c, s = math.cos(e.yaw_rad), math.sin(e.yaw_rad)
            x, y, z = e.position_m
            target = (x + c * forward + s * right, y + s * forward - c * right, z - below)
        else:
            self._stats.setpoints_rejected += 1
            return
        if not all(math.isfinite(v) for v in target):
            self._stats.setpoints_rejected += 1
            return
        self._stats.landing_targets += 1
        ap.landing_target(self.now(), target)

    def _on_mission(self, m: mavlink.MAVLink_message, kind: str) -> None:
        if not self._addressed_to_us(m.target_system, m.target_component):
            return
        to = (m.get_srcSystem(), m.get_srcComponent())
        mission_type = getattr(m, "mission_type", 0)
        server = self.mission_protocol
        if kind == "MISSION_COUNT":
            server.on_count(m.count, mission_type, to)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            server.on_item(m, kind == "MISSION_ITEM_INT", to)
        elif kind == "MISSION_REQUEST_LIST":
            server.on_request_list(mission_type, to)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            server.on_request(m.seq, mission_type, to)
        elif kind == "MISSION_CLEAR_ALL":
            server.on_clear_all(mission_type, to)
        elif kind == "MISSION_SET_CURRENT":
            server.on_set_current(m.seq)

    def _on_ping(self, m: mavlink.MAVLink_ping_message) -> None:
        if m.target_system == 0 and m.target_component == 0:
            self._encoder.ping_send(m.time_usec, m.seq, m.get_srcSystem(), m.get_srcComponent())
            self.count_sent()

    def _on_timesync(self, m: mavlink.MAVLink_timesync_message) -> None:
        if m.tc1 == 0:
            boot_ns = round((self.now() - self._boot_t_s) * 1e9)  # PX4 answers in its boot time
            self._encoder.timesync_send(max(0, boot_ns), m.ts1)
            self.count_sent()

    def _on_command(
        self, m: mavlink.MAVLink_message, params: tuple[float, ...], frame: int | None = None
    ) -> None:
        if not self._addressed_to_us(m.target_system, m.target_component):
            return
        name = mavlink.enums["MAV_CMD"].get(m.command)
        self._stats.commands[name.name if name else str(m.command)] += 1
        result = self.commands.handle(m.command, params, frame)
        if result == MavResult.DENIED:
            self._stats.commands_denied += 1
        elif result == MavResult.UNSUPPORTED:
            self._stats.commands_unsupported += 1
        self._encoder.command_ack_send(
            m.command,
            int(result),
            target_system=m.get_srcSystem(),
            target_component=m.get_srcComponent(),
        )
        self.count_sent()

    # ------------------------------------------------------------------ sending

    def _send_datagram(self, data: bytes) -> None:
        transport = self._transport
        if transport is None or transport.is_closing():
            return
        if self.now() < self._blackout_until_s:
            self._stats.datagrams_dropped += 1
            return
        transport.sendto(data, self.companion_addr)

    def count_sent(self) -> None:
        self._stats.messages_sent += 1

    def _time_boot_ms(self) -> int:
        t = self._t_s if self._t_s is not None else self._boot_t_s
        return max(0, round((t - self._boot_t_s) * 1000.0)) & 0xFFFFFFFF

    def _status_text(self, severity: Severity, text: str) -> None:
        if self._transport is None:
            return
        self._encoder.statustext_send(int(severity), text.encode()[:50])
        self.count_sent()
