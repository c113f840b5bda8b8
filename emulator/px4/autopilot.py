"""The emulated PX4, pure: an airframe and PX4's mode logic, stepped on any clock, no sockets.

``Px4Autopilot`` is what both fast mode (in process, simulated clock) and
the MAVLink vehicle (``emulator.px4.mavlink_link.EmulatedPx4``) fly. Each
``step(t_s, dt)`` runs, in PX4's order: land detector → commander
(failsafes, auto-disarm) → navigator + position control, or the offboard
setpoint → airframe physics → ground/pad contact.

API (what a companion or a pilot does to a PX4, and what it sees):

* ``offboard_attitude(t_s, AttitudeSetpoint)`` / ``offboard_rates(t_s,
  rates_flu, thrust)``: what SET_ATTITUDE_TARGET carries;
  ``offboard_trajectory(t_s, TrajectorySetpoint, yaw_rate_radps=nan)``:
  what SET_POSITION_TARGET_LOCAL_NED / GLOBAL_INT carry (NaN = free).
* ``arm()``, ``disarm()``, ``takeoff(altitude_m=None)``, ``land()``,
  ``hold()``, ``return_to_launch()``, ``reposition(x, y, z, yaw)``,
  ``set_mode(mode)``: what COMMAND_LONG carries; each returns the
  MAV_RESULT PX4 would ACK (``MavResult``: 0 accepted, 2 denied, ...).
* ``rc_mode_switch(mode) -> bool``: the pilot's RC transmitter, obeyed at
  once (Offboard only with a setpoint stream).
* ``refuse_arming``, ``refuse_offboard``: fault injection.
* ``telemetry(t_s) -> VehicleTelemetry``: position, velocity, attitude,
  ``armed``, ``landed``, ``flight_mode`` (MAVSDK's FlightMode names),
  passed through ``estimate``; ``reported()`` is the same at the last step.
* Truth: ``mode``, ``armed``, ``landed``, ``contacts``, ``state``,
  ``home_m``, ``t_s``.

``estimate(truth) -> estimate`` (default None: the truth) is the realism
hook: everything the autopilot reports goes through it, and PX4's own
position controller (Hold, Position, Land, Return, Takeoff) flies on the
estimate, as a real PX4 flies on EKF2, so a biased estimate makes the held
point wander. It is called at most once per physics step, on that step's
truth stamped with the step's time, and only when something needs it.

``surface_top_m``: no surface reaches above this height (e.g. the pad's
top), so the surface is not asked while the vehicle flies higher — the
surface callback is the costly part of a step in fast mode. Below it the
height above the surface sampled last step goes to the airframe (ground
effect, when the realism profile gives the rotors a radius). PX4's
position controller and land detector use the airframe's present hover
thrust, as PX4's hover-thrust estimator (``MPC_USE_HTE``) tracks it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from companion.messages import AttitudeSetpoint, VehicleTelemetry
from emulator.px4 import modes
from emulator.px4.battery import Battery
from emulator.px4.commander import MANUAL_MODES, Commander, MavResult, Severity, StatusFn
from emulator.px4.land_detector import LandDetector, LandedState
from emulator.px4.mission import MissionItem
from emulator.px4.modes import Px4Mode
from emulator.px4.navigator import Navigator
from emulator.px4.offboard import Offboard, body_rates_from_euler_rates
from emulator.px4.params import Px4Params
from emulator.px4.position_control import PositionControl, TrajectorySetpoint
from emulator.px4.world import ContactRecord, SurfaceFn, SurfaceSample, Vec3, WindFn, flat_ground
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState, wrap_angle

EstimateFn = Callable[[VehicleTelemetry], VehicleTelemetry]
AIRBORNE_MARGIN_M = 0.05
"""A vehicle created this far above the surface starts in flight."""
_NO_WIND = np.zeros(3)
_IDLE_MODES = (modes.HOLD, *MANUAL_MODES)
"""Modes in which a landed, armed vehicle idles its motors (throttle down)."""


class Px4Autopilot:
    """One emulated PX4 multicopter: airframe + commander, navigator, position control."""

    def __init__(
        self,
        system_id: int,
        airframe: PointMassQuadrotor,
        params: Px4Params | None = None,
        *,
        surface: SurfaceFn = flat_ground,
        wind: WindFn | None = None,
        start_airborne: bool | None = None,
        start_mode: Px4Mode = modes.POSCTL,
        estimate: EstimateFn | None = None,
        surface_top_m: float = math.inf,
        on_contact: Callable[[ContactRecord], None] | None = None,
        on_status: StatusFn | None = None,
    ) -> None:
        if not 1 <= system_id <= 255:
            raise ValueError(f"system_id must be 1..255, got {system_id}")
        self.system_id = system_id
        self.airframe = airframe
        self.params = params or Px4Params()
        self.surface = surface
        self.wind = wind
        self.estimate = estimate
        self.surface_top_m = surface_top_m
        self.on_contact = on_contact
        self.contacts: list[ContactRecord] = []
        self.t_s = 0.0
        self.steps = 0

        state = airframe.state
        px, py, pz = state.position_m.tolist()
        ground = surface(px, py, 0.0)
        airborne = (
            start_airborne
            if start_airborne is not None
            else pz > ground.height_m + AIRBORNE_MARGIN_M
        )
        self.home_m: Vec3 = (px, py, ground.height_m)
        """Where PX4 armed (or was created): Return flies here, HOME_POSITION reports it."""
        self.in_contact = not airborne
        self._ground_z_m: float | None = None if pz > surface_top_m else ground.height_m
        self.land_detector = LandDetector(landed=not airborne)
        self.navigator = Navigator((px, py, pz), state.yaw_rad, self.home_m)
        self.position_control = PositionControl()
        self.offboard = Offboard()
        self.battery = Battery()
        self.commander = Commander(
            start_mode if airborne else modes.HOLD,
            armed=airborne,
            enter_mode=self._enter_mode,
            on_status=on_status or _ignore_status,
        )
        if airborne and start_mode in MANUAL_MODES:
            self.commander.rc_connected = True  # the pilot flew it there
        self.thrust_sp = 0.0
        if airborne:
            self.thrust_sp = state.thrust = airframe.spec.hover_thrust
        self._previous_euler: Vec3 = (state.roll_rad, state.pitch_rad, state.yaw_rad)
        self._last_dt = 0.0
        self._estimate_step = -1
        self._estimate: VehicleTelemetry | None = None
        self._pending_reposition: tuple[float, float, float, float] | None = None
        if estimate is not None:  # PX4 holds where it believes it is
            position, _, yaw = self._estimated()
            self.navigator.setpoint.hold_at(*position, yaw)

    # ---------------------------------------------------------------- the truth

    @property
    def state(self) -> QuadrotorState:
        """The true state (world ENU, body FLU): what the orchestrator scores."""
        return self.airframe.state

    @property
    def mode(self) -> Px4Mode:
        return self.commander.mode

    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def landed(self) -> bool:
        return self.land_detector.landed

    @property
    def landed_state(self) -> LandedState:
        if self.landed:
            return LandedState.ON_GROUND
        if self.mode == modes.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode == modes.AUTO_LAND or self.mode == modes.AUTO_PRECLAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    @property
    def refuse_arming(self) -> bool:
        return self.commander.refuse_arming

    @refuse_arming.setter
    def refuse_arming(self, value: bool) -> None:
        self.commander.refuse_arming = value

    @property
    def refuse_offboard(self) -> bool:
        return self.commander.refuse_offboard

    @refuse_offboard.setter
    def refuse_offboard(self, value: bool) -> None:
        self.commander.refuse_offboard = value

    @property
    def on_status(self) -> StatusFn:
        return self.commander.on_status

    @on_status.setter
    def on_status(self, fn: StatusFn) -> None:
        self.commander.on_status = fn

    @property
    def body_rates_flu(self) -> Vec3:
        """Body rates (FLU) over the last step: what the gyro would read."""
        s = self.airframe.state
        if self._last_dt <= 0.0:
            return (0.0, 0.0, 0.0)
        r0, p0, y0 = self._previous_euler
        dt = self._last_dt
        return body_rates_from_euler_rates(
            s.roll_rad,
            s.pitch_rad,
            (s.roll_rad - r0) / dt,
            (s.pitch_rad - p0) / dt,
            wrap_angle(s.yaw_rad - y0) / dt,
        )

    # ---------------------------------------------------------------- what it reports

    def _truth_telemetry(self, t_s: float) -> VehicleTelemetry:
        s = self.airframe.state
        return VehicleTelemetry(
            t_s,
            tuple(s.position_m.tolist()),
            tuple(s.velocity_mps.tolist()),
            s.roll_rad,
            s.pitch_rad,
            s.yaw_rad,
            self.commander.armed,
            self.land_detector.landed,
            self.commander.mode.mavsdk_name,
        )

    def reported(self) -> VehicleTelemetry:
        """The state at the last step as PX4 reports it (through ``estimate``), cached per step."""
        if self._estimate_step != self.steps or self._estimate is None:
            truth = self._truth_telemetry(self.t_s)
            self._estimate = truth if self.estimate is None else self.estimate(truth)
            self._estimate_step = self.steps
        return self._estimate

    def telemetry(self, t_s: float) -> VehicleTelemetry:
        """What the companion sees at ``t_s`` (normally the last step's time)."""
        if t_s == self.t_s:
            return self.reported()
        truth = self._truth_telemetry(t_s)
        return truth if self.estimate is None else self.estimate(truth)

    def _estimated(self) -> tuple[Vec3, Vec3, float]:
        """(position, velocity, yaw) PX4's own controllers fly on."""
        if self.estimate is None:
            s = self.airframe.state
            return tuple(s.position_m.tolist()), tuple(s.velocity_mps.tolist()), s.yaw_rad  # type: ignore[return-value]
        e = self.reported()
        return e.position_m, e.velocity_mps, e.yaw_rad

    # ---------------------------------------------------------------- commands

    def offboard_ok(self, t_s: float | None = None) -> bool:
        """Whether an offboard setpoint stream is alive (Offboard may be entered)."""
        return self.offboard.stream_ok(self.t_s if t_s is None else t_s, self.params)

    def offboard_attitude(self, t_s: float, setpoint: AttitudeSetpoint) -> None:
        """An attitude + thrust setpoint (SET_ATTITUDE_TARGET, rates ignored), FLU/ENU."""
        self.offboard.set_attitude(t_s, setpoint)

    def offboard_rates(self, t_s: float, rates_flu: Vec3, thrust: float) -> None:
        """A body-rate + thrust setpoint (SET_ATTITUDE_TARGET, attitude ignored), FLU rad/s."""
        self.offboard.set_rates(t_s, rates_flu, thrust)

    def offboard_trajectory(
        self, t_s: float, setpoint: TrajectorySetpoint, yaw_rate_radps: float = math.nan
    ) -> None:
        """A position / velocity / acceleration setpoint (SET_POSITION_TARGET_*), world ENU.

        NaN components are not controlled (PX4's trajectory_setpoint); yaw NaN
        with a yaw rate turns at that rate, both NaN hold the heading.
        """
        self.offboard.set_trajectory(t_s, setpoint, yaw_rate_radps)

    def arm(self, force: bool = False, t_s: float | None = None) -> int:
        was_armed = self.armed
        result = self.commander.request_arm(self.landed, self.offboard_ok(t_s), force)
        if result == MavResult.ACCEPTED and not was_armed:
            px, py, _ = self.airframe.state.position_m.tolist()
            self.home_m = (px, py, self._ground(px, py, self.t_s).height_m)
            self.navigator.home_m = self.home_m  # PX4 sets home where it arms
        return result

    def disarm(self, force: bool = False) -> int:
        return self.commander.request_disarm(self.landed, force)

    def takeoff(self, altitude_m: float | None = None, *, world_z_m: float | None = None) -> int:
        """NAV_TAKEOFF: climb ``altitude_m`` (default MIS_TAKEOFF_ALT) above the ground here.

        ``world_z_m`` names the target height in the world frame instead (the
        MAVLink command's AMSL altitude, converted by the link). Denied unless armed.
        """
        if not self.armed:
            self.commander.on_status(Severity.CRITICAL, "Takeoff denied: disarmed")
            return MavResult.DENIED
        (px, py, pz), _, yaw = self._estimated()
        if world_z_m is None or not math.isfinite(world_z_m):
            rel = self.params.mis_takeoff_alt_m if altitude_m is None else altitude_m
            ground = self._ground(*self.airframe.state.position_m[:2].tolist(), self.t_s)
            world_z_m = ground.height_m + rel + (pz - float(self.airframe.state.position_m[2]))
        self.commander.switch(modes.AUTO_TAKEOFF)
        from_ground = self.t_s if self.landed else None
        self.navigator.takeoff((px, py, pz), yaw, world_z_m, from_ground)
        return MavResult.ACCEPTED

    def land(self, precision: int = 0) -> int:
        """NAV_LAND; ``precision`` is its param2 (PRECISION_LAND_MODE).

        1: opportunistic (lands normally if the target is lost), 2: required
        (searches for it first); 0: a plain Land.
        """
        if precision in (1, 2):
            self.navigator.precland_mode = precision
            if self.mode == modes.AUTO_PRECLAND:
                self.navigator.precland.start(precision)
                return MavResult.ACCEPTED
            return self.set_mode(modes.AUTO_PRECLAND)
        return self.set_mode(modes.AUTO_LAND)

    def landing_target(self, t_s: float, position_m: Vec3) -> None:
        """A LANDING_TARGET measurement: the target's position in the (estimated) world frame."""
        self.navigator.precland.target.measure(t_s, position_m)

    def hold(self) -> int:
        return self.set_mode(modes.HOLD)

    def return_to_launch(self) -> int:
        return self.set_mode(modes.AUTO_RTL)

    def reposition(self, x_m: float, y_m: float, z_m: float, yaw_rad: float = math.nan) -> int:
        """DO_REPOSITION (MAVSDK goto_location): Hold at a new point, world frame; NaN keeps.

        During a take-off PX4 finishes the climb first and then goes there; from
        the ground (armed) it takes off to the point's altitude first.
        """
        if not self.armed:
            return MavResult.DENIED
        if self.mode == modes.AUTO_TAKEOFF:
            self._pending_reposition = (x_m, y_m, z_m, yaw_rad)
            return MavResult.ACCEPTED
        if self.landed:
            # A point above a landed vehicle makes PX4's position controller take off
            # (its TakeoffHandling: spool-up, ramp), then it flies there.
            up = z_m if math.isfinite(z_m) else math.nan
            altitude = None if up != up else max(0.0, up - self._estimated()[0][2])
            if altitude is not None and altitude < 0.5:
                return MavResult.DENIED
            self.takeoff(altitude)
            self._pending_reposition = (x_m, y_m, z_m, yaw_rad)
            return MavResult.ACCEPTED
        if self.mode != modes.HOLD:
            self.commander.switch(modes.HOLD)
        self.navigator.reposition(self.params, x_m, y_m, z_m, yaw_rad)
        return MavResult.ACCEPTED

    def terminate(self) -> int:
        """Flight termination (or MAVSDK kill): motors off now, wherever it is."""
        self.commander.terminate()
        return MavResult.ACCEPTED

    def set_mode(self, mode: Px4Mode | None, t_s: float | None = None) -> int:
        """DO_SET_MODE from a companion or ground station."""
        if mode == modes.AUTO_TAKEOFF:
            return self.takeoff()
        return self.commander.request_mode(mode, self.offboard_ok(t_s))

    def rc_signal(self, present: bool, t_s: float | None = None) -> None:
        """Fault injection: the pilot's RC signal stops (or comes back)."""
        if present:
            self.commander.rc_lost_since_s = None
        elif self.commander.rc_lost_since_s is None:
            self.commander.rc_lost_since_s = self.t_s if t_s is None else t_s

    def rc_mode_switch(self, mode: Px4Mode, t_s: float | None = None) -> bool:
        """The pilot flips the RC mode switch: PX4 obeys at once (Offboard only with a stream)."""
        return self.commander.rc_switch(mode, self.offboard_ok(t_s))

    def upload_mission(self, items: list[MissionItem]) -> None:
        """A new mission (world frame); Mission mode may be entered once it has items."""
        self.navigator.mission.replace(items)
        self.commander.has_mission = self.navigator.mission.valid

    def _enter_mode(self, mode: Px4Mode) -> None:
        """The commander switched: the navigator takes up the new mode from the estimate."""
        self.position_control.reset()
        position, velocity, yaw = self._estimated()
        self.navigator.enter(mode, self.params, position, velocity, yaw)
        if mode == modes.AUTO_MISSION:
            px, py, _ = self.airframe.state.position_m.tolist()
            ground = self._ground(px, py, self.t_s).height_m
            self.navigator.mission.start(self.params, self.landed, ground)
        if mode == modes.OFFBOARD:
            self.offboard.entered()

    # ---------------------------------------------------------------- one physics step

    def _ground(self, x_m: float, y_m: float, t_s: float) -> SurfaceSample:
        return self.surface(x_m, y_m, t_s)

    def step(self, t_s: float, dt: float) -> None:
        """One physics step ending at ``t_s``."""
        self.t_s = t_s
        self.steps += 1
        p = self.params
        airframe = self.airframe
        state = airframe.state
        commander = self.commander
        detector = self.land_detector
        touchdown = detector.update(
            dt,
            self.in_contact,
            commander.armed,
            self.thrust_sp,
            airframe.spec.hover_thrust,
            p.land_detect_s,
        )
        if touchdown and commander.mode == modes.HOLD:
            self.position_control.reset()
        offboard_age_s = t_s - self.offboard.last_t_s
        commander.update(p, dt, offboard_age_s, detector.landed, detector.landed_for_s)
        if commander.armed and not detector.landed:
            distance = height = 0.0
            if p.gf_max_hor_dist_m > 0.0 or p.gf_max_ver_dist_m > 0.0:  # the geofence is on
                (px, py, pz), _, _ = self._estimated()
                hx, hy, hz = self.home_m
                distance, height = math.hypot(px - hx, py - hy), pz - hz
            commander.check_failsafes(p, t_s, self.battery.remaining, distance, height)

        setpoint = self._control(t_s, dt)
        self.thrust_sp = setpoint.thrust if commander.armed else 0.0
        self._previous_euler = (state.roll_rad, state.pitch_rad, state.yaw_rad)
        self._last_dt = dt
        velocity_before = state.velocity_mps
        if commander.armed or not self.in_contact:
            wind = self.wind(dt) if self.wind is not None else _NO_WIND
            ground_z = self._ground_z_m  # sampled last step; None: far above any surface
            height = None if ground_z is None else float(state.position_m[2]) - ground_z
            airframe.step(setpoint, wind, dt, height)
        self._contact(t_s, dt, velocity_before)
        self.battery.update(dt, self.thrust_sp, commander.armed)

    def _idle(self) -> AttitudeSetpoint:
        return AttitudeSetpoint(self.t_s, 0.0, 0.0, self.airframe.state.yaw_rad, 0.0, 0.0)

    def _control(self, t_s: float, dt: float) -> AttitudeSetpoint:
        """What PX4 hands its attitude loop: the companion's setpoint or its own position loop."""
        commander = self.commander
        if not commander.armed:
            return self._idle()
        mode = commander.mode
        spec = self.airframe.spec
        if mode == modes.OFFBOARD:
            s = self.airframe.state
            out = self.offboard.output(
                t_s, dt, (s.roll_rad, s.pitch_rad, s.yaw_rad), math.radians(spec.max_tilt_deg)
            )
            if out is not None:
                return out
            if self.offboard.trajectory is not None:
                return self._fly_trajectory(t_s, dt, self.offboard.trajectory)
        if self.land_detector.landed and mode in _IDLE_MODES:
            return self._idle()
        position, velocity, heading = self._estimated()
        height = math.inf
        if mode in (modes.AUTO_LAND, modes.AUTO_RTL, modes.AUTO_MISSION, modes.AUTO_PRECLAND):
            px, py, pz = self.airframe.state.position_m.tolist()
            height = pz - self._ground(px, py, t_s).height_m  # the distance sensor: truth
        sp, then = self.navigator.update(mode, self.params, t_s, position, height)
        if then == "hold":  # take-off reached: PX4 holds there (or goes where it was sent)
            target = (sp.x_m, sp.y_m, sp.z_m, sp.yaw_rad)
            commander.switch(modes.HOLD)
            sp = self.navigator.setpoint.hold_at(*target)
            if self._pending_reposition is not None:
                self.navigator.reposition(self.params, *self._pending_reposition)
                self._pending_reposition = None
        elif then == "rtl":
            commander.switch(modes.AUTO_RTL)
            sp, _ = self.navigator.update(modes.AUTO_RTL, self.params, t_s, position, height)
        elif then == "land":
            commander.switch(modes.AUTO_LAND)
            sp, _ = self.navigator.update(modes.AUTO_LAND, self.params, t_s, position, height)
        hover = self.airframe.hover_thrust_now()  # PX4's hover-thrust estimate (MPC_USE_HTE)
        if self.land_detector.landed:
            self.position_control.reset()  # PX4 does not integrate while it sits on the ground
        roll, pitch, yaw, thrust = self.position_control.update(
            self.params, position, velocity, sp, hover, spec.max_tilt_deg, dt, heading
        )
        return AttitudeSetpoint(t_s, roll, pitch, yaw, 0.0, thrust)

    def _fly_trajectory(self, t_s: float, dt: float, sp: TrajectorySetpoint) -> AttitudeSetpoint:
        """Offboard position/velocity/acceleration through PX4's position controller."""
        position, velocity, heading = self._estimated()
        yaw = heading
        rate = self.offboard.yaw_rate_radps
        if sp.yaw_rad != sp.yaw_rad:
            sp.yaw_rad = yaw
        if rate == rate:
            sp.yaw_rad = wrap_angle(sp.yaw_rad + rate * dt)
        spec = self.airframe.spec
        hover = self.airframe.hover_thrust_now()
        roll, pitch, yaw_sp, thrust = self.position_control.update(
            self.params, position, velocity, sp, hover, spec.max_tilt_deg, dt, heading
        )
        return AttitudeSetpoint(t_s, roll, pitch, yaw_sp, 0.0 if rate != rate else rate, thrust)

    def _contact(self, t_s: float, dt: float, velocity_before: np.ndarray) -> None:
        """Ground or pad contact: a touchdown is recorded; resting on it carries the vehicle."""
        state = self.airframe.state
        pz = float(state.position_m[2])
        if pz > self.surface_top_m:
            self.in_contact = False
            self._ground_z_m = None
            return
        px, py = float(state.position_m[0]), float(state.position_m[1])
        ground = self.surface(px, py, t_s)
        self._ground_z_m = ground.height_m
        armed = self.commander.armed
        if pz <= ground.height_m:
            if not self.in_contact:
                self._record_contact(t_s, (px, py, ground.height_m), velocity_before, ground)
            self.in_contact = True
            if armed:
                state.position_m = np.array([px, py, ground.height_m])
                state.velocity_mps = np.array(ground.velocity_mps, dtype=float)
            else:
                self.airframe.rest_on(ground.height_m, np.array(ground.velocity_mps))
        else:
            self.in_contact = False
        if self.in_contact and not armed:
            # Carried by the surface: integrate the position it moves us to.
            vx, vy, _ = state.velocity_mps.tolist()
            px, py = float(state.position_m[0]), float(state.position_m[1])
            state.position_m = np.array([px + vx * dt, py + vy * dt, ground.height_m])

    def _record_contact(
        self, t_s: float, position: Vec3, velocity: np.ndarray, ground: SurfaceSample
    ) -> None:
        vx, vy, vz = velocity.tolist()
        record = ContactRecord(
            t_s=t_s,
            position_m=position,
            velocity_mps=(vx, vy, vz),
            surface_velocity_mps=ground.velocity_mps,
            armed=self.commander.armed,
            mode=self.commander.mode.name,
        )
        self.contacts.append(record)
        if self.on_contact is not None:
            self.on_contact(record)


def _ignore_status(severity: Severity, text: str) -> None:
    return None
