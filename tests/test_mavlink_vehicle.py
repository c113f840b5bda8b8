"""The emulated PX4 behaves like PX4 on the wire: for a plain pymavlink peer and for MAVSDK.

Everything runs over real loopback UDP sockets. The pymavlink peer stands
where MAVSDK would (system 245, component 190, bound port the vehicle sends
to); the MAVSDK tests use the real native binding. Tests that need exact
timing drive the vehicle on an injected clock instead of real time.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from collections.abc import AsyncIterator, Callable

import mavsdk
import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, OffboardError, OffboardResult
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from companion.messages import VehicleTelemetry
from emulator.loopback_ports import free_udp_port
from emulator.mavlink_frames import GeodeticOrigin, quaternion_ned_from_world
from emulator.mavlink_vehicle import (
    PX4_FLIGHT_SW_VERSION,
    EmulatedPx4,
    OffboardLossAction,
    Px4Params,
    SurfaceSample,
)
from emulator.px4.modes import POSCTL
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec

pytestmark = [pytest.mark.asyncio, pytest.mark.timeout(40)]

GCS_SYSTEM, GCS_COMPONENT = 245, 190
HOVER = VehicleSpec().hover_thrust
NORTH = math.pi / 2  # world yaw (from east, counter-clockwise) of a vehicle facing north
CUSTOM = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


def airframe_at(x=0.0, y=0.0, z=0.0, yaw=NORTH) -> PointMassQuadrotor:
    return PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([x, y, z]), np.zeros(3), yaw_rad=yaw)
    )


class GroundStation(asyncio.DatagramProtocol):
    """A plain pymavlink peer on 127.0.0.1, standing where MAVSDK's ``udpin`` socket would."""

    def __init__(self) -> None:
        self.encoder = mavlink.MAVLink(self, GCS_SYSTEM, GCS_COMPONENT)
        self.parser = mavlink.MAVLink(None, GCS_SYSTEM, GCS_COMPONENT)
        self.parser.robust_parsing = True
        self.messages: list[mavlink.MAVLink_message] = []
        self.sources: set[tuple[str, int]] = set()
        self.vehicle_addr: tuple[str, int] | None = None
        self.transport: asyncio.DatagramTransport | None = None
        self._arrived = asyncio.Event()

    @property
    def port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.sources.add(addr)
        self.messages.extend(self.parser.parse_buffer(data) or [])
        self._arrived.set()

    def write(self, buf):
        """pymavlink's encoder writes here; also used to send raw bytes."""
        assert self.transport is not None and self.vehicle_addr is not None
        self.transport.sendto(bytes(buf), self.vehicle_addr)

    async def next(
        self,
        kind: str,
        where: Callable[[mavlink.MAVLink_message], bool] = lambda m: True,
        timeout=3.0,
    ) -> mavlink.MAVLink_message:
        """The first ``kind`` message arriving from now on that satisfies ``where``."""
        seen = len(self.messages)
        async with asyncio.timeout(timeout):
            while True:
                for message in self.messages[seen:]:
                    if message.get_type() == kind and where(message):
                        return message
                seen = len(self.messages)
                self._arrived.clear()
                await self._arrived.wait()

    async def command(self, command: int, *params: float, timeout=3.0) -> mavlink.MAVLink_message:
        padded = [*params, *([0.0] * (7 - len(params)))]
        ack = asyncio.ensure_future(
            self.next("COMMAND_ACK", lambda m: m.command == command, timeout)
        )
        await asyncio.sleep(0)
        self.encoder.command_long_send(1, 1, command, 0, *padded)
        return await ack

    def send_attitude(self, roll=0.0, pitch=0.0, yaw=NORTH, thrust=HOVER) -> None:
        """A type_mask 7 SET_ATTITUDE_TARGET for a FLU/ENU attitude, as MAVSDK's set_attitude."""
        q = quaternion_ned_from_world(roll, pitch, yaw)
        self.encoder.set_attitude_target_send(0, 1, 1, 7, q, 0.0, 0.0, 0.0, thrust)

    def send_rates(self, p_frd=0.0, q_frd=0.0, r_frd=0.0, thrust=HOVER) -> None:
        """A type_mask 128 SET_ATTITUDE_TARGET, as MAVSDK's set_attitude_rate (q all zero)."""
        self.encoder.set_attitude_target_send(
            0, 1, 1, 128, [0, 0, 0, 0], p_frd, q_frd, r_frd, thrust
        )

    def count(self, kind: str, since: int) -> int:
        return sum(1 for m in self.messages[since:] if m.get_type() == kind)


@contextlib.asynccontextmanager
async def linked(**vehicle_kwargs) -> AsyncIterator[tuple[EmulatedPx4, GroundStation]]:
    loop = asyncio.get_running_loop()
    transport, gs = await loop.create_datagram_endpoint(GroundStation, local_addr=("127.0.0.1", 0))
    vehicle = EmulatedPx4(1, gs.port, **vehicle_kwargs)
    try:
        await vehicle.start()
        gs.vehicle_addr = ("127.0.0.1", vehicle.local_port)
        yield vehicle, gs
        assert vehicle.stats.handler_errors == 0
    finally:
        await vehicle.stop()
        transport.close()


@contextlib.asynccontextmanager
async def streaming(send: Callable[[], None], rate_hz=20.0) -> AsyncIterator[None]:
    """Send setpoints like MAVSDK does (20 Hz) for as long as the block runs."""

    async def loop():
        while True:
            send()
            await asyncio.sleep(1.0 / rate_hz)

    task = asyncio.create_task(loop())
    try:
        yield
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def mode_name(heartbeat) -> str:
    return mavutil.mode_string_v10(heartbeat)


# ---------------------------------------------------------------- plain pymavlink peer


async def test_heartbeat_is_a_px4_quadrotor_sent_from_its_own_port():
    async with linked() as (vehicle, gs):
        hb = await gs.next("HEARTBEAT", timeout=2.0)
        assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
        assert mode_name(hb) == "LOITER"
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        assert gs.sources == {("127.0.0.1", vehicle.local_port)}
        assert vehicle.local_port not in (0, gs.port)


async def test_arm_sets_the_armed_bit_and_acks_go_back_to_the_sender():
    async with linked() as (_vehicle, gs):
        ack = await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert (ack.target_system, ack.target_component) == (GCS_SYSTEM, GCS_COMPONENT)
        hb = await gs.next("HEARTBEAT", lambda m: m.base_mode & 128, timeout=2.0)
        assert hb.system_status == mavlink.MAV_STATE_ACTIVE
        ack = await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        await gs.next("HEARTBEAT", lambda m: not m.base_mode & 128, timeout=2.0)


async def test_arming_refused_is_denied_and_reported_not_armable():
    async with linked(refuse_arming=True) as (vehicle, gs):
        ack = await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        assert not vehicle.armed
        status = await gs.next("SYS_STATUS")
        assert status.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        vehicle.refuse_arming = False
        ack = await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert vehicle.stats.commands_denied == 1


async def test_disarm_in_the_air_is_denied_unless_forced():
    async with linked(airframe=airframe_at(z=5.0)) as (vehicle, gs):
        assert vehicle.armed
        ack = await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        ack = await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, 21196.0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert not vehicle.armed


async def test_offboard_is_denied_without_a_setpoint_stream_and_accepted_with_one():
    async with linked() as (vehicle, gs):
        set_offboard = (mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6.0, 0.0)
        assert (await gs.command(*set_offboard)).result == mavlink.MAV_RESULT_DENIED
        async with streaming(gs.send_attitude):
            await asyncio.sleep(0.2)
            vehicle.refuse_offboard = True
            assert (await gs.command(*set_offboard)).result == mavlink.MAV_RESULT_DENIED
            vehicle.refuse_offboard = False
            assert (await gs.command(*set_offboard)).result == mavlink.MAV_RESULT_ACCEPTED
            hb = await gs.next("HEARTBEAT", lambda m: mode_name(m) == "OFFBOARD", timeout=2.0)
            assert hb.custom_mode == 6 << 16
        assert vehicle.stats.commands_denied == 2


@pytest.mark.parametrize(
    ("action", "failsafe_mode"),
    [(OffboardLossAction.HOLD, "LOITER"), (OffboardLossAction.LAND, "LAND")],
)
async def test_offboard_loss_fails_over_after_com_of_loss_t(action, failsafe_mode):
    params = Px4Params(com_of_loss_t_s=0.5, offboard_loss_action=action)
    async with linked(airframe=airframe_at(z=5.0), params=params) as (vehicle, gs):
        loop = asyncio.get_running_loop()
        async with streaming(gs.send_attitude):
            await asyncio.sleep(0.2)
            ack = await gs.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6.0, 0.0)
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED
            await asyncio.sleep(0.5)
        last_setpoint = loop.time()
        while vehicle.mode.main == 6:
            await asyncio.sleep(0.005)
            assert loop.time() - last_setpoint < 2.0
        switched_after = loop.time() - last_setpoint
        assert 0.45 <= switched_after <= 0.65
        assert vehicle.stats.offboard_losses == 1
        await gs.next("HEARTBEAT", lambda m: mode_name(m) == failsafe_mode, timeout=2.0)
        texts = [m.text for m in gs.messages if m.get_type() == "STATUSTEXT"]
        assert "Failsafe: offboard lost" in texts
        if action is OffboardLossAction.HOLD:
            await asyncio.sleep(0.5)
            assert vehicle.state.position_m[2] == pytest.approx(5.0, abs=0.3)
        else:
            extended = await gs.next("EXTENDED_SYS_STATE", timeout=1.0)
            assert extended.landed_state == mavlink.MAV_LANDED_STATE_LANDING


async def test_garbage_bad_crc_unknown_ids_and_truncation_are_counted_not_fatal():
    async with linked() as (vehicle, gs):
        sender = mavlink.MAVLink(None, GCS_SYSTEM, GCS_COMPONENT)
        good = bytearray(sender.heartbeat_encode(6, 8, 0, 0, 0).pack(sender))
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        unknown = bytearray(good)
        unknown[7:10] = (0xCD, 0xAB, 0x00)  # message id 43981: not in the common dialect
        ping = sender.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(sender)
        for datagram in (b"this is not mavlink at all", bad_crc, unknown, ping[:12]):
            gs.write(datagram)
        ack = await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        stats = vehicle.stats
        assert (stats.malformed, stats.unknown_ids, stats.handler_errors) == (3, 1, 0)
        assert stats.commands["MAV_CMD_COMPONENT_ARM_DISARM"] == 1


async def test_ping_version_request_and_message_intervals_answer_like_px4():
    async with linked() as (_vehicle, gs):
        reply = asyncio.ensure_future(gs.next("PING", lambda m: m.seq == 77))
        await asyncio.sleep(0)
        gs.encoder.ping_send(123456, 77, 0, 0)
        pong = await reply
        assert (pong.time_usec, pong.target_system, pong.target_component) == (123456, 245, 190)

        version = asyncio.ensure_future(gs.next("AUTOPILOT_VERSION"))
        ack = await gs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148.0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert (await version).flight_sw_version == PX4_FLIGHT_SW_VERSION
        ack = await gs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 12345.0)
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        ack = await gs.command(4242)
        assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED

        ack = await gs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, 100_000.0)  # ATTITUDE
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        since = len(gs.messages)
        await asyncio.sleep(2.0)
        assert 17 <= gs.count("ATTITUDE", since) <= 23  # 10 Hz as asked
        assert 85 <= gs.count("LOCAL_POSITION_NED", since) <= 110  # default 50 Hz
        assert 85 <= gs.count("ATTITUDE_QUATERNION", since) <= 110
        assert 1 <= gs.count("HEARTBEAT", since) <= 3
        for kind in ("GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE", "SYS_STATUS", "GPS_RAW_INT"):
            assert gs.count(kind, since) >= 4, kind


async def test_takeoff_climbs_then_holds_and_land_descends_and_disarms():
    params = Px4Params(mis_takeoff_alt_m=1.5, com_disarm_land_s=0.5)
    async with linked(params=params) as (vehicle, gs):
        ack = await gs.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
        assert ack.result == mavlink.MAV_RESULT_DENIED  # not armed
        await gs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        ack = await gs.command(mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        await gs.next("HEARTBEAT", lambda m: mode_name(m) == "TAKEOFF", timeout=2.0)
        # ON_GROUND through spool-up and ramp, as PX4's land detector; TAKEOFF once off.
        await gs.next("EXTENDED_SYS_STATE", lambda m: m.landed_state == 3, timeout=8.0)
        await gs.next("HEARTBEAT", lambda m: mode_name(m) == "LOITER", timeout=8.0)
        await gs.next("EXTENDED_SYS_STATE", lambda m: m.landed_state == 2)  # IN_AIR
        await asyncio.sleep(1.5)  # Hold from NAV_MC_ALT_RAD below, then up to the altitude
        local = await gs.next("LOCAL_POSITION_NED")
        assert local.z == pytest.approx(-1.5, abs=0.15)  # NED: up is negative down
        global_position = await gs.next("GLOBAL_POSITION_INT")
        assert global_position.relative_alt == pytest.approx(1500, abs=150)

        ack = await gs.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        await gs.next("EXTENDED_SYS_STATE", lambda m: m.landed_state == 4)  # LANDING
        await gs.next("EXTENDED_SYS_STATE", lambda m: m.landed_state == 1, timeout=6.0)
        await gs.next("HEARTBEAT", lambda m: not m.base_mode & 128, timeout=3.0)
        assert vehicle.state.position_m[2] == pytest.approx(0.0, abs=1e-9)
        touchdown = vehicle.contacts[-1]
        assert touchdown.mode == "Land" and touchdown.armed
        assert touchdown.velocity_mps[2] == pytest.approx(-0.7, abs=0.15)  # MPC_LAND_SPEED


# ---------------------------------------------------------------- injected clock


class SimClock:
    """The orchestrator's clock: advanced by the test, far faster than real time."""

    def __init__(self) -> None:
        self.t_s = 100.0

    def __call__(self) -> float:
        return self.t_s


async def drive(vehicle: EmulatedPx4, clock: SimClock, seconds: float, each=None, dt=0.01):
    """Advance sim time, letting datagrams in between steps (sleep(0) polls the socket)."""
    for _ in range(round(seconds / dt)):
        clock.t_s += dt
        if each is not None:
            each()
        vehicle.advance_to(clock.t_s)
        await asyncio.sleep(0)


def moving_pad(x_m: float, y_m: float, t_s: float) -> SurfaceSample:
    return SurfaceSample(0.4, (1.0, 0.0, 0.0))


async def test_injected_clock_lands_on_a_moving_pad_and_rides_it_disarmed():
    clock = SimClock()
    params = Px4Params(com_disarm_land_s=1.0)
    kwargs = dict(
        airframe=airframe_at(z=3.0),
        params=params,
        surface=moving_pad,
        clock=clock,
        self_stepping=False,
    )
    async with linked(**kwargs) as (vehicle, gs):
        await drive(vehicle, clock, 0.5)
        gs.encoder.command_long_send(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, math.nan, 0, 0, 0)
        await asyncio.sleep(0.02)
        await drive(vehicle, clock, 12.0)
        assert not vehicle.armed
        touchdown = vehicle.contacts[0]
        assert touchdown.position_m[2] == 0.4
        assert touchdown.surface_velocity_mps == (1.0, 0.0, 0.0)
        assert -1.0 < touchdown.velocity_mps[2] < -0.4
        x_before = float(vehicle.state.position_m[0])
        await drive(vehicle, clock, 2.0)
        assert float(vehicle.state.position_m[0]) - x_before == pytest.approx(2.0, abs=0.02)
        assert vehicle.state.position_m[2] == 0.4
        await asyncio.sleep(0.2)  # drain what the burst queued (a full buffer drops the newest)
        arriving = asyncio.ensure_future(gs.next("ATTITUDE", timeout=2.0))
        await asyncio.sleep(0)
        await drive(vehicle, clock, 0.1)
        stamped = await arriving
        # Telemetry is stamped on the injected clock: ~14.6 s of sim time since boot.
        assert stamped.time_boot_ms / 1000.0 == pytest.approx(14.6, abs=0.1)


async def test_body_rate_setpoints_integrate_to_an_attitude_in_flu():
    clock = SimClock()
    kwargs = dict(airframe=airframe_at(z=5.0), clock=clock, self_stepping=False)
    async with linked(**kwargs) as (vehicle, gs):
        await drive(vehicle, clock, 0.2, each=gs.send_rates)
        ack = asyncio.ensure_future(gs.next("COMMAND_ACK"))
        gs.encoder.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, CUSTOM, 6, 0, 0, 0, 0, 0)
        await drive(vehicle, clock, 0.1, each=gs.send_rates)
        assert (await ack).result == mavlink.MAV_RESULT_ACCEPTED
        # FRD pitch rate −0.4 rad/s is nose down: FLU pitch grows positive, flying forward.
        await drive(vehicle, clock, 0.5, each=lambda: gs.send_rates(q_frd=-0.4))
        state = vehicle.state
        assert 0.1 < state.pitch_rad < 0.2
        assert abs(state.roll_rad) < 1e-6
        await drive(vehicle, clock, 0.5, each=gs.send_rates)
        assert vehicle.state.velocity_mps[1] > 0.5  # north, the way it faces
        assert abs(vehicle.state.velocity_mps[0]) < 0.05
        # FRD yaw rate +0.5 rad/s turns clockwise seen from above: towards east.
        yaw_before = vehicle.state.yaw_rad
        await drive(vehicle, clock, 0.5, each=lambda: gs.send_rates(r_frd=0.5))
        assert vehicle.state.yaw_rad - yaw_before == pytest.approx(-0.25, abs=0.08)


# ---------------------------------------------------------------- the real MAVSDK


@pytest.fixture(scope="module", autouse=True)
def quiet_mavsdk_logs():
    mavsdk.log_subscribe(lambda level, message, file, line: level < mavsdk.LogLevel.WARN)
    yield
    mavsdk.log_unsubscribe()


@contextlib.asynccontextmanager
async def mavsdk_system(port: int) -> AsyncIterator[object]:
    """MAVSDK 4 connected with udpin, torn down only once no command is pending."""
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await drone.first_autopilot(timeout_s=5.0)
        assert system is not None, "MAVSDK did not discover the emulated PX4"
        yield system
    finally:
        drone.destroy()


async def first_value(subscription, where=lambda v: True, timeout=5.0):
    """The first value of a MAVSDK subscription that satisfies ``where``; always unsubscribes."""
    try:
        async with asyncio.timeout(timeout):
            async for value in subscription:
                if where(value):
                    return value
    finally:
        await subscription.aclose()


async def test_mavsdk_flies_offboard_attitude_with_correct_signs():
    port = free_udp_port()
    params = Px4Params(com_disarm_land_s=0.0)  # disarm ourselves below
    vehicle = EmulatedPx4(1, port, airframe_at(), params=params)
    async with vehicle, mavsdk_system(port) as system:
        telemetry, action, offboard = (
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
        )
        position = await first_value(telemetry.subscribe_position())
        origin = GeodeticOrigin()
        assert position.latitude_deg == pytest.approx(origin.latitude_deg, abs=1e-7)
        assert position.relative_altitude_m == pytest.approx(0.0, abs=0.01)
        euler = await first_value(telemetry.subscribe_attitude_euler())
        assert euler.yaw_deg == pytest.approx(0.0, abs=0.1)  # facing north
        assert await first_value(telemetry.subscribe_landed_state()) == LandedState.ON_GROUND
        assert await first_value(telemetry.subscribe_armed()) is False

        await action.arm()
        await first_value(telemetry.subscribe_armed(), lambda armed: armed, timeout=3.0)

        # MAVSDK/NED: negative pitch is nose down, i.e. forward; thrust a little above hover.
        await offboard.set_attitude(Attitude(0.0, -10.0, 0.0, 0.56))
        await asyncio.sleep(0.15)
        await offboard.start()
        await first_value(
            telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, timeout=3.0
        )
        await asyncio.sleep(1.0)
        state = vehicle.state
        assert math.degrees(state.pitch_rad) == pytest.approx(10.0, abs=0.5)  # FLU: nose down
        assert state.velocity_mps[1] > 1.0  # accelerating north, the way it faces
        assert abs(state.velocity_mps[0]) < 0.1
        assert state.position_m[2] > 0.2  # and climbing off the ground
        euler = await first_value(telemetry.subscribe_attitude_euler())
        assert euler.pitch_deg == pytest.approx(-10.0, abs=0.5)
        velocity = await first_value(telemetry.subscribe_velocity_ned())
        assert velocity.north_m_s > 1.0 and velocity.down_m_s < 0.0
        assert (await first_value(telemetry.subscribe_landed_state())) == LandedState.IN_AIR

        await offboard.stop()
        await first_value(
            telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, timeout=3.0
        )
        await action.land()
        await first_value(
            telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, timeout=15.0
        )
        await action.disarm()
        await first_value(telemetry.subscribe_armed(), lambda armed: not armed, timeout=3.0)
    assert vehicle.stats.setpoints > 10
    assert vehicle.stats.handler_errors == 0


async def test_mavsdk_sees_refused_arming_and_refused_offboard_as_command_denied():
    port = free_udp_port()
    vehicle = EmulatedPx4(1, port, airframe_at(), refuse_arming=True, refuse_offboard=True)
    async with vehicle, mavsdk_system(port) as system:
        telemetry, action, offboard = (
            TelemetryAsync(system),
            ActionAsync(system),
            OffboardAsync(system),
        )
        health = await first_value(telemetry.subscribe_health())
        assert health.is_armable is False
        with pytest.raises(ActionError) as refused:
            await action.arm()
        assert refused.value.result == ActionResult.COMMAND_DENIED
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(0.15)
        with pytest.raises(OffboardError) as denied:
            await offboard.start()
        assert denied.value.result == OffboardResult.COMMAND_DENIED
    assert not vehicle.armed


async def test_telemetry_blackout_drops_every_datagram_and_the_pilots_rc_switch_is_obeyed():
    clock = SimClock()
    kwargs = dict(airframe=airframe_at(z=5.0), clock=clock, self_stepping=False)
    async with linked(**kwargs) as (vehicle, gs):
        await drive(vehicle, clock, 0.2)
        await asyncio.sleep(0.05)
        vehicle.telemetry_blackout_until(clock.t_s + 1.0)
        since = len(gs.messages)
        await drive(vehicle, clock, 0.9)
        await asyncio.sleep(0.05)
        assert len(gs.messages) == since
        assert vehicle.stats.datagrams_dropped >= 4 * 45  # 4 streams at 50 Hz, and the rest
        assert vehicle.rc_mode_switch(POSCTL)
        assert vehicle.mode == POSCTL
        switched = asyncio.ensure_future(gs.next("HEARTBEAT", lambda m: mode_name(m) == "POSCTL"))
        await drive(vehicle, clock, 1.5)
        await switched
        assert vehicle.state.position_m[2] == pytest.approx(5.0, abs=0.05)


async def test_every_stream_reports_the_estimate_not_the_truth():
    def biased(truth: VehicleTelemetry) -> VehicleTelemetry:
        x, y, z = truth.position_m
        return dataclasses.replace(truth, position_m=(x + 2.0, y, z - 0.5))

    async with linked(airframe=airframe_at(z=5.0), estimate=biased) as (vehicle, gs):
        local = await gs.next("LOCAL_POSITION_NED")
        assert (local.x, local.y, local.z) == pytest.approx((0.0, 2.0, -4.5), abs=1e-3)
        global_position = await gs.next("GLOBAL_POSITION_INT")
        assert global_position.relative_alt == pytest.approx(4500, abs=2)
        assert vehicle.state.position_m.tolist() == pytest.approx([0.0, 0.0, 5.0], abs=0.01)
