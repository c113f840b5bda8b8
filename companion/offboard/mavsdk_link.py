"""The vehicle link to PX4 through MAVSDK 4 (native binding, no mavsdk_server).

Facts this is built on (../shared/notes/MAVSDK4.md): every plugin call is a
blocking C call run in an executor, so each has a timeout here; subscriptions
are async generators that ``destroy()`` does not end, so their tasks are
cancelled first; destroying while a command waits for its ACK hangs the
executor, so ``close()`` lets pending commands finish (≤ ~2 s) first; MAVSDK
keeps re-sending the last setpoint at 20 Hz, which is why the service has
its own watchdog. Telemetry is stamped on the companion's monotonic clock at
receipt; frames are converted NED/FRD → ENU/FLU in ``ned_frames``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from companion.messages import AttitudeSetpoint, AutopilotTime, VehicleTelemetry
from companion.offboard.ned_frames import enu_from_ned, flu_attitude_from_frd, frd_attitude_from_flu
from companion.offboard.vehicle_link import VehicleLink, VehicleLinkError

log = logging.getLogger(__name__)

COMMAND_TIMEOUT_S = 5.0
COMPANION_COMPONENT_ID = 195
"""The component MAVSDK 4's ComponentType.COMPANION_COMPUTER speaks as (seen on the wire)."""
OFFBOARD_PRIME_SETPOINTS = 10
OFFBOARD_PRIME_PERIOD_S = 0.02


def _errors() -> tuple[type[BaseException], ...]:
    from mavsdk.asyncio import MavsdkError

    return (MavsdkError,)


class MavsdkVehicleLink(VehicleLink):
    def __init__(
        self,
        connection_url: str,
        *,
        expected_system_id: int | None = None,
        home_height_m: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.connection_url = connection_url
        self.expected_system_id = expected_system_id
        self.home_height_m = home_height_m
        self.clock = clock
        self._mavsdk: Any = None
        self._system: Any = None
        self._tasks: list[asyncio.Task[None]] = []
        self._position: tuple[float, float, float] | None = None
        self._velocity: tuple[float, float, float] | None = None
        self._attitude: tuple[float, float, float] | None = None
        self._position_t_s: float | None = None
        self.armed = False
        self.landed = True
        self.health_ok = False
        self.armable = False
        self.flight_mode = ""
        self._telemetry: VehicleTelemetry | None = None
        self._pending: set[asyncio.Future[Any]] = set()
        # One offboard call at a time: destroying the plugin while a set_attitude runs in
        # the executor would free what the C call still uses.
        self._offboard_lock = asyncio.Lock()

    # -- connection ---------------------------------------------------------------------------

    async def connect(self, timeout_s: float) -> None:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

        # A companion computer of the vehicle it flies (PX4 sees no second ground station):
        # MAVSDK's component 195, on the autopilot's own system id.
        config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        config.system_id = self.expected_system_id or config.system_id
        self._mavsdk = Mavsdk(config)
        try:
            await asyncio.wait_for(self._mavsdk.add_any_connection(self.connection_url), 5.0)
        except (TimeoutError, *_errors()) as exc:
            raise VehicleLinkError(f"cannot open {self.connection_url!r}: {exc}") from exc
        system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
        if system is None:
            raise VehicleLinkError(
                f"no autopilot heartbeat on {self.connection_url!r} within {timeout_s:g} s"
            )
        sysid = await system.get_system_id()
        if self.expected_system_id is not None and sysid != self.expected_system_id:
            raise VehicleLinkError(
                f"autopilot on {self.connection_url!r} has system id {sysid}, "
                f"expected {self.expected_system_id}"
            )
        self._system = system
        self._start_subscriptions()
        log.info("connected to autopilot system %d on %s", sysid, self.connection_url)

    def _start_subscriptions(self) -> None:
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        telemetry = TelemetryAsync(self._system)
        self._telemetry_plugin = telemetry
        feeds: list[tuple[str, Callable[[], AsyncIterator[Any]], Callable[[Any], None]]] = [
            ("position", telemetry.subscribe_position_velocity_ned, self._on_position),
            ("attitude", telemetry.subscribe_attitude_euler, self._on_attitude),
            ("armed", telemetry.subscribe_armed, self._on_armed),
            ("landed", telemetry.subscribe_landed_state, self._on_landed),
            ("health", telemetry.subscribe_health, self._on_health),
            ("mode", telemetry.subscribe_flight_mode, self._on_mode),
        ]
        if self.on_autopilot_time is not None:
            # PX4 streams SYSTEM_TIME at 1 Hz on its onboard and normal links; MAVSDK's
            # telemetry exposes only its UTC part, MavlinkDirect the whole message.
            from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync

            direct = MavlinkDirectAsync(self._system)
            self._direct_plugin = direct
            feeds.append(
                ("system_time", lambda: direct.subscribe_message("SYSTEM_TIME"), self._on_time)
            )
        for name, subscribe, handler in feeds:
            self._tasks.append(asyncio.create_task(self._pump(name, subscribe, handler)))
        if self.on_geodetic_origin is not None:
            self._tasks.append(asyncio.create_task(self._fetch_origin(telemetry)))

    async def _fetch_origin(self, telemetry: Any) -> None:
        """The local frame's geodetic origin (GPS_GLOBAL_ORIGIN), once: for the log's map."""
        try:
            origin = await asyncio.wait_for(telemetry.get_gps_global_origin(), COMMAND_TIMEOUT_S)
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # no GNSS origin yet, or an autopilot that does not say
            log.info("autopilot gave no GPS global origin (%s): the log has no map fixes", exc)
            return
        values = (origin.latitude_deg, origin.longitude_deg, origin.altitude_m)
        if self.on_geodetic_origin is not None and all(math.isfinite(v) for v in values):
            self.on_geodetic_origin(*values)

    async def _pump(
        self, name: str, subscribe: Callable[[], AsyncIterator[Any]], handler: Callable[[Any], None]
    ) -> None:
        try:
            async for item in subscribe():
                handler(item)
        except asyncio.CancelledError:
            raise
        except Exception:
            log.exception("telemetry subscription %s ended", name)

    def _on_time(self, message: Any) -> None:
        fields = json.loads(message.fields_json)
        reading = AutopilotTime(
            t_s=self.clock(),
            boot_time_us=int(fields["time_boot_ms"]) * 1000,
            unix_time_us=int(fields["time_unix_usec"]),
            source="SYSTEM_TIME",
        )
        if self.on_autopilot_time is not None:
            self.on_autopilot_time(reading)

    def _on_position(self, item: Any) -> None:
        p, v = item.position, item.velocity
        x, y, z = enu_from_ned(p.north_m, p.east_m, p.down_m)
        self._position = (x, y, z + self.home_height_m)
        self._velocity = enu_from_ned(v.north_m_s, v.east_m_s, v.down_m_s)
        self._position_t_s = self.clock()
        self._compose()

    def _on_attitude(self, item: Any) -> None:
        self._attitude = flu_attitude_from_frd(
            math.radians(item.roll_deg), math.radians(item.pitch_deg), math.radians(item.yaw_deg)
        )
        self._compose()

    def _on_armed(self, armed: bool) -> None:
        self.armed = bool(armed)
        self._compose()  # the telemetry read next must not carry the old value

    def _on_landed(self, state: Any) -> None:
        self.landed = getattr(state, "name", str(state)) == "ON_GROUND"
        self._compose()

    def _on_health(self, health: Any) -> None:
        # Ready to fly needs a local position; "armable" is PX4's verdict on arming, which
        # the arm command itself reports (refused with a reason) when it matters.
        self.health_ok = bool(health.is_local_position_ok)
        self.armable = bool(health.is_armable)

    def _on_mode(self, mode: Any) -> None:
        self.flight_mode = getattr(mode, "name", str(mode))
        self._compose()

    def _compose(self) -> None:
        if self._position is None or self._attitude is None or self._velocity is None:
            return
        roll, pitch, yaw = self._attitude
        assert self._position_t_s is not None
        self._telemetry = VehicleTelemetry(
            t_s=self._position_t_s,
            position_m=self._position,
            velocity_mps=self._velocity,
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            armed=self.armed,
            landed=self.landed,
            flight_mode=self.flight_mode,
        )

    def latest_telemetry(self) -> VehicleTelemetry | None:
        return self._telemetry

    async def wait_ready(self, timeout_s: float) -> None:
        deadline = self.clock() + timeout_s
        while self.clock() < deadline:
            if self._telemetry is not None and self.health_ok:
                return
            await asyncio.sleep(0.05)
        missing = "telemetry" if self._telemetry is None else "local position (health)"
        raise VehicleLinkError(f"autopilot not ready after {timeout_s:g} s: no {missing}")

    # -- commands -----------------------------------------------------------------------------

    async def _command(self, what: str, call: Callable[[], Any]) -> Any:
        """Run one MAVSDK command with a timeout, keeping it tracked until its ACK (or timeout)."""
        future = asyncio.ensure_future(call())
        self._pending.add(future)
        future.add_done_callback(self._pending.discard)
        try:
            return await asyncio.wait_for(asyncio.shield(future), COMMAND_TIMEOUT_S)
        except TimeoutError as exc:
            raise VehicleLinkError(f"{what}: no answer from the autopilot") from exc
        except _errors() as exc:
            raise VehicleLinkError(f"{what} refused: {exc}") from exc

    def _action(self) -> Any:
        from mavsdk.asyncio.plugins.action import ActionAsync

        if not hasattr(self, "_action_plugin"):
            self._action_plugin = ActionAsync(self._system)
        return self._action_plugin

    def _offboard(self) -> Any:
        from mavsdk.asyncio.plugins.offboard import OffboardAsync

        if not hasattr(self, "_offboard_plugin"):
            self._offboard_plugin = OffboardAsync(self._system)
        return self._offboard_plugin

    async def arm(self) -> None:
        await self._command("arm", self._action().arm)

    async def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        action = self._action()
        await self._command(
            "set take-off altitude", lambda: action.set_takeoff_altitude(altitude_m)
        )
        await self._command("take-off", action.takeoff)
        deadline = self.clock() + timeout_s
        while self.clock() < deadline:
            t = self._telemetry
            if t is not None and t.position_m[2] - self.home_height_m >= 0.9 * altitude_m:
                return
            await asyncio.sleep(0.05)
        raise VehicleLinkError(f"take-off did not reach {altitude_m:g} m within {timeout_s:g} s")

    @staticmethod
    def _attitude_message(setpoint: AttitudeSetpoint) -> Any:
        from mavsdk.asyncio.plugins.offboard import Attitude

        roll, pitch, yaw = frd_attitude_from_flu(
            setpoint.roll_rad, setpoint.pitch_rad, setpoint.yaw_rad
        )
        thrust = max(0.0, min(1.0, setpoint.thrust))
        return Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw), thrust)

    async def start_offboard(self, initial: AttitudeSetpoint) -> None:
        # PX4 accepts offboard only once a setpoint *stream* is up (> 2 Hz, two in a row):
        # prime it for a moment first, as PX4's offboard guide asks.
        for _ in range(OFFBOARD_PRIME_SETPOINTS):
            await self.send_setpoint(initial)
            await asyncio.sleep(OFFBOARD_PRIME_PERIOD_S)
        await self.request_offboard()

    async def request_offboard(self) -> None:
        async with self._offboard_lock:
            await self._command("start offboard", self._offboard().start)

    async def send_setpoint(self, setpoint: AttitudeSetpoint) -> None:
        message = self._attitude_message(setpoint)
        async with self._offboard_lock:
            offboard = self._offboard()
            await self._command("send attitude setpoint", lambda: offboard.set_attitude(message))

    async def send_landing_target(self, fields: dict[str, Any]) -> None:
        from companion.offboard.landing_target import LandingTargetSender

        if not hasattr(self, "_landing_target"):
            # As this MAVSDK instance speaks: the companion computer on the vehicle's sysid.
            own = (self.expected_system_id or 1, COMPANION_COMPONENT_ID)
            self._landing_target = LandingTargetSender(self._system, *own)
        sender = self._landing_target
        await self._command("send LANDING_TARGET", lambda: sender.send(fields))

    async def stop_setpoints(self) -> None:
        """Destroy MAVSDK's offboard plugin: its 20 Hz re-sending stops, no command is sent.

        ``offboard.stop()`` would also stop it, but by switching PX4 to Hold — which
        after a pilot takeover takes the vehicle away from the pilot. Seen with MAVSDK
        4.1: after ``destroy()`` not one more SET_ATTITUDE_TARGET leaves, and a new
        plugin streams again on its first ``set_attitude``.
        """
        async with self._offboard_lock:
            plugin = getattr(self, "_offboard_plugin", None)
            if plugin is None:
                return
            del self._offboard_plugin
            await asyncio.get_running_loop().run_in_executor(None, plugin.destroy)

    async def hold(self) -> None:
        async with self._offboard_lock:
            await self._command("stop offboard (hold)", self._offboard().stop)

    async def land(self) -> None:
        await self._command("land", self._action().land)

    async def disarm(self) -> None:
        await self._command("disarm", self._action().disarm)

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks.clear()
        if self._pending:  # a command still waiting for its ACK must end before destroy()
            await asyncio.wait(list(self._pending), timeout=COMMAND_TIMEOUT_S)
        if self._mavsdk is not None:
            self._mavsdk.destroy()
            self._mavsdk = None
