"""The pure emulated PX4 (Px4Autopilot): PX4's mode logic on a simulated clock, no sockets.

These are what fast mode relies on: offboard attitude flies exactly the bare
airframe, the commander's refusals and failsafes, the pilot's RC switch, the
navigator's Takeoff / Hold / Land / Return, and the estimate hook that PX4's
own position controller flies on.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.messages import AttitudeSetpoint, VehicleTelemetry
from emulator.px4 import MavResult, OffboardLossAction, Px4Autopilot, Px4Params, modes
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import VehicleSpec
from emulator.wind import WindField

DT = 0.005
HOVER = VehicleSpec().hover_thrust


def airframe_at(x=0.0, y=0.0, z=0.0, yaw=0.0) -> PointMassQuadrotor:
    return PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([x, y, z]), np.zeros(3), yaw_rad=yaw)
    )


class Sim:
    """Steps one autopilot on a simulated clock; ``stream`` plays a companion at 50 Hz."""

    def __init__(self, autopilot: Px4Autopilot) -> None:
        self.ap = autopilot
        self.t_s = 0.0
        self.steps = 0

    def run(self, seconds: float, stream: AttitudeSetpoint | None = None) -> None:
        for _ in range(round(seconds / DT)):
            if stream is not None and self.steps % 4 == 0:
                self.ap.offboard_attitude(self.t_s, stream)
            self.steps += 1
            self.t_s = self.steps * DT
            self.ap.step(self.t_s, DT)

    def run_until(self, condition, timeout_s: float) -> float:
        start = self.t_s
        while not condition():
            assert self.t_s - start < timeout_s, "condition not reached"
            self.run(DT)
        return self.t_s - start


def test_offboard_attitude_flies_exactly_the_bare_airframe():
    """Passthrough adds no dynamics: the same setpoints and wind give the same bits."""
    scenario_wind = dataclasses.replace(
        __import__("emulator.scenario", fromlist=["DisturbanceSpec"]).DisturbanceSpec(),
        wind_mps=(2.0, -1.0),
        gust_std_mps=0.5,
    )
    bare = airframe_at(z=10.0)
    bare.state.thrust = HOVER
    wind_a = WindField(scenario_wind, np.random.default_rng(3))
    wind_b = WindField(scenario_wind, np.random.default_rng(3))
    ap = Px4Autopilot(1, airframe_at(z=10.0), wind=wind_b.step)
    sim = Sim(ap)
    sp = AttitudeSetpoint(0.0, 0.1, -0.05, 0.3, 0.0, 0.55)
    sim.run(0.1, stream=sp)
    assert ap.set_mode(modes.OFFBOARD) == MavResult.ACCEPTED
    # Bring the bare airframe to the same state, then fly both under the same setpoints.
    bare.state = dataclasses.replace(
        ap.state, position_m=ap.state.position_m.copy(), velocity_mps=ap.state.velocity_mps.copy()
    )
    wind_a = WindField(scenario_wind, np.random.default_rng(4))
    ap.wind = WindField(scenario_wind, np.random.default_rng(4)).step
    for i in range(2000):
        sp = AttitudeSetpoint(i * DT, 0.1 * math.sin(i / 90), 0.05 * math.cos(i / 70), 0.3, 0, 0.55)
        ap.offboard_attitude(sim.t_s, sp)
        bare.step(sp, wind_a.step(DT), DT)
        sim.steps += 1
        sim.t_s = sim.steps * DT
        ap.step(sim.t_s, DT)
    assert ap.mode == modes.OFFBOARD
    assert ap.state.position_m.tolist() == bare.state.position_m.tolist()
    assert ap.state.velocity_mps.tolist() == bare.state.velocity_mps.tolist()
    assert (ap.state.roll_rad, ap.state.pitch_rad) == (bare.state.roll_rad, bare.state.pitch_rad)


def test_airborne_start_is_armed_in_position_mode_and_holds_there():
    ap = Px4Autopilot(1, airframe_at(3.0, -2.0, 10.0, yaw=0.4))
    assert ap.armed and not ap.landed and ap.mode == modes.POSCTL
    Sim(ap).run(3.0)
    assert ap.state.position_m.tolist() == pytest.approx([3.0, -2.0, 10.0], abs=0.02)
    t = ap.telemetry(ap.t_s)
    assert (t.flight_mode, t.armed, t.landed) == ("POSCTL", True, False)
    ground = Px4Autopilot(2, airframe_at())
    assert not ground.armed and ground.landed and ground.mode == modes.HOLD


def test_offboard_needs_a_stream_and_offboard_loss_runs_com_obl_rc_act():
    for action, failsafe in [
        (OffboardLossAction.HOLD, modes.HOLD),
        (OffboardLossAction.LAND, modes.AUTO_LAND),
        (OffboardLossAction.RETURN, modes.AUTO_RTL),
    ]:
        params = Px4Params(com_of_loss_t_s=0.5, offboard_loss_action=action)
        ap = Px4Autopilot(1, airframe_at(z=5.0), params)
        sim = Sim(ap)
        assert ap.set_mode(modes.OFFBOARD) == MavResult.DENIED
        hover = AttitudeSetpoint(0.0, 0.0, 0.0, 0.0, 0.0, HOVER)
        ap.offboard_attitude(sim.t_s, hover)
        sim.run(0.6)  # PX4 checks the last setpoint's age against COM_OF_LOSS_T
        assert ap.set_mode(modes.OFFBOARD) == MavResult.DENIED
        sim.run(0.1, stream=hover)
        ap.refuse_offboard = True
        assert ap.set_mode(modes.OFFBOARD) == MavResult.DENIED
        ap.refuse_offboard = False
        assert ap.set_mode(modes.OFFBOARD) == MavResult.ACCEPTED
        sim.run(1.0, stream=hover)
        last = sim.t_s - DT * (sim.steps % 4)
        waited = sim.run_until(lambda ap=ap: ap.mode != modes.OFFBOARD, timeout_s=2.0)
        assert ap.mode == failsafe
        assert sim.t_s - last == pytest.approx(0.5, abs=0.03)
        assert waited < 0.6
        assert ap.commander.offboard_losses == 1


def test_the_pilots_rc_switch_is_obeyed_at_once_and_position_mode_holds():
    ap = Px4Autopilot(1, airframe_at(z=8.0), start_mode=modes.HOLD)
    sim = Sim(ap)
    forward = AttitudeSetpoint(0.0, 0.0, 0.2, 0.0, 0.0, HOVER / math.cos(0.2))
    assert not ap.rc_mode_switch(modes.OFFBOARD)  # no stream yet
    sim.run(0.1, stream=forward)
    assert ap.rc_mode_switch(modes.OFFBOARD) and ap.mode == modes.OFFBOARD
    sim.run(2.0, stream=forward)
    assert ap.state.velocity_mps[0] > 2.0
    assert ap.rc_mode_switch(modes.POSCTL)
    assert ap.telemetry(ap.t_s).flight_mode == "POSCTL"
    sim.run(10.0, stream=forward)  # the companion streams on: PX4 ignores it outside Offboard
    x_stop = float(ap.state.position_m[0])
    sim.run(3.0, stream=forward)
    assert ap.mode == modes.POSCTL
    assert float(ap.state.position_m[0]) == pytest.approx(x_stop, abs=0.1)
    assert np.linalg.norm(ap.state.velocity_mps) < 0.1


def test_refused_arming_and_arming_rules():
    ap = Px4Autopilot(1, airframe_at())
    ap.refuse_arming = True
    assert ap.arm() == MavResult.DENIED and not ap.armed
    ap.refuse_arming = False
    assert ap.takeoff() == MavResult.DENIED  # disarmed
    assert ap.set_mode(modes.POSCTL) == MavResult.DENIED  # no RC: no manual modes
    assert ap.arm() == MavResult.ACCEPTED and ap.armed
    flying = Px4Autopilot(2, airframe_at(z=5.0))
    assert flying.disarm() == MavResult.DENIED and flying.armed
    assert flying.disarm(force=True) == MavResult.ACCEPTED and not flying.armed


def test_takeoff_holds_at_mis_takeoff_alt_and_land_touches_down_and_disarms():
    params = Px4Params(mis_takeoff_alt_m=3.0, com_disarm_land_s=1.0)
    ap = Px4Autopilot(1, airframe_at(), params)
    sim = Sim(ap)
    assert ap.arm() == MavResult.ACCEPTED
    assert ap.takeoff() == MavResult.ACCEPTED and ap.mode == modes.AUTO_TAKEOFF
    climb = sim.run_until(lambda: ap.mode == modes.HOLD, timeout_s=10.0)
    # COM_SPOOLUP_TIME 1 s + MPC_TKO_RAMP_T 3 s, then MPC_TKO_SPEED up to NAV_MC_ALT_RAD below
    assert 4.5 < climb < 6.5
    sim.run(3.0)
    assert float(ap.state.position_m[2]) == pytest.approx(3.0, abs=0.1)
    assert ap.land() == MavResult.ACCEPTED
    sim.run_until(lambda: ap.landed, timeout_s=10.0)
    touchdown = ap.contacts[-1]
    assert touchdown.mode == "Land" and touchdown.armed
    assert touchdown.velocity_mps[2] == pytest.approx(-0.7, abs=0.1)  # MPC_LAND_SPEED
    sim.run_until(lambda: not ap.armed, timeout_s=2.0)
    assert ap.mode == modes.HOLD


def test_reposition_then_return_to_launch_comes_home_and_lands():
    params = Px4Params(rtl_return_alt_m=6.0, rtl_descend_alt_m=4.0, com_disarm_land_s=0.5)
    ap = Px4Autopilot(1, airframe_at(z=5.0), params)
    sim = Sim(ap)
    assert ap.reposition(15.0, 5.0, 5.0) == MavResult.ACCEPTED and ap.mode == modes.HOLD
    sim.run(12.0)
    assert ap.state.position_m.tolist() == pytest.approx([15.0, 5.0, 5.0], abs=0.3)
    assert ap.return_to_launch() == MavResult.ACCEPTED
    assert ap.telemetry(ap.t_s).flight_mode == "RETURN_TO_LAUNCH"
    sim.run_until(lambda: not ap.armed, timeout_s=40.0)
    x, y, z = ap.state.position_m.tolist()
    assert math.hypot(x, y) < 0.5 and z == 0.0
    assert max(c.position_m[2] for c in ap.contacts) == 0.0


def test_position_control_flies_the_estimate_so_a_drifting_bias_moves_the_vehicle():
    bias = {"x": 0.0}

    def biased(truth: VehicleTelemetry) -> VehicleTelemetry:
        x, y, z = truth.position_m
        return dataclasses.replace(truth, position_m=(x + bias["x"], y, z))

    ap = Px4Autopilot(1, airframe_at(z=10.0), estimate=biased, start_mode=modes.HOLD)
    sim = Sim(ap)
    sim.run(1.0)
    for _ in range(100):  # the estimate drifts 1.5 m east over 5 s
        bias["x"] += 0.015
        sim.run(0.05)
    sim.run(6.0)
    assert float(ap.state.position_m[0]) == pytest.approx(-1.5, abs=0.1)  # truth went west
    reported = ap.telemetry(ap.t_s)
    assert reported.position_m[0] == pytest.approx(0.0, abs=0.1)  # PX4 believes it holds


def test_battery_geofence_and_rc_loss_failsafes_act_as_their_parameters_say():
    # Battery: COM_LOW_BAT_ACT 3 returns at critical, lands at emergency.
    params = Px4Params().with_px4(COM_LOW_BAT_ACT=3)
    ap = Px4Autopilot(1, airframe_at(z=10.0), params, start_mode=modes.HOLD)
    sim = Sim(ap)
    ap.battery.consumed_mah = (1.0 - 0.06) * 5000.0  # 6 %: critical
    sim.run(0.05)
    assert ap.mode == modes.AUTO_RTL
    ap.battery.consumed_mah = (1.0 - 0.04) * 5000.0  # 4 %: emergency
    sim.run(0.05)
    assert ap.mode == modes.AUTO_LAND

    # Geofence: 20 m around home, GF_ACTION 3 (Return).
    params = Px4Params().with_px4(GF_MAX_HOR_DIST=20.0, GF_ACTION=3)
    ap = Px4Autopilot(2, airframe_at(z=10.0), params, start_mode=modes.HOLD)
    sim = Sim(ap)
    assert ap.reposition(30.0, 0.0, 10.0) == MavResult.ACCEPTED
    sim.run_until(lambda: ap.mode == modes.AUTO_RTL, timeout_s=15.0)
    assert 19.0 < float(ap.state.position_m[0]) < 23.0

    # RC loss while the pilot flies Position: NAV_RCL_ACT 3 (Land) after COM_RC_LOSS_T.
    ap = Px4Autopilot(3, airframe_at(z=10.0), Px4Params().with_px4(NAV_RCL_ACT=3))
    sim = Sim(ap)
    assert ap.mode == modes.POSCTL
    ap.rc_signal(False)
    sim.run(0.4)
    assert ap.mode == modes.POSCTL
    sim.run(0.2)
    assert ap.mode == modes.AUTO_LAND
