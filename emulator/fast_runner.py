"""Fast mode: the whole cooperative landing in one process on the simulated clock.

The emulator owns the world (rover motion, wind, cameras, the pad, scoring);
each UAV is an emulated PX4 (``emulator.px4.Px4Autopilot``: modes,
failsafes, position control over the point mass) flown by the companion's
real objects — the landing pipeline under the safety supervisor
(``companion.flight_cycle``), engaged by an emulated pilot's RC switch —
and the rover daemon's real schedule (``RoverCoordinator``). They talk
through the DBC message set on a python-can virtual bus (``fast_link``) —
the same bytes a CAN-linked rover and UAV exchange. ``[faults]`` enter at
these edges. The run is a pure function of the scenario and its seed: no
wall clock, no threads, no global random state.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import cv2
import numpy as np

from companion.estimation.truth import relative_estimate
from companion.messages import FlightMode, LandingFlag, RoverState
from emulator.fast_link import FastRoverLink
from emulator.fast_uav import EmulatedUav, pipeline_config, start_state
from emulator.link_attacks import LinkAttacker
from emulator.pad_surface import pad_or_ground
from emulator.px4.world import SurfaceSample
from emulator.realism.link import link_faults
from emulator.realism.rover_broadcast import RoverBroadcast
from emulator.realism.uav_realism import UavRealism
from emulator.referee import CompanionEnd, Referee
from emulator.result import RunResult
from emulator.rover_motion import RoverMotion
from emulator.run_trace import RunTrace, UavTrace
from emulator.scenario import LandingPolicySpec, Scenario
from emulator.touchdown import step_contact
from emulator.wind import WindField
from rover_link.landing_policy import SafetyThresholds
from rover_link.landing_window import StraightBounds, landing_window
from rover_link.messages import LandingWindow, UavPhase

__all__ = [
    "CAMERA_ESTIMATORS",
    "EstimatorUnavailableError",
    "FastRun",
    "RunTrace",
    "UavTrace",
    "pipeline_config",
    "run_fast",
    "start_state",
]

SUPPORTED_ESTIMATORS = ("truth", "vision", "cooperative")
CAMERA_ESTIMATORS = ("vision", "cooperative")
LEFT_PAD_M = 0.3
"""Above the pad by this much, a UAV that landed has left it again."""


class EstimatorUnavailableError(ValueError):
    """The scenario asks for an estimator this build cannot run in fast mode."""


class HilOnlyFaultError(EstimatorUnavailableError):
    """The scenario injects a fault only hil can (a process to kill): the CLI exits 2."""


class _RoverAt:
    """The rover at one instant, evaluated on the first call only: most physics steps never ask.

    A two-slot class rather than ``functools.cache(partial(...))``: it is built 200 times a
    simulated second, and the cache's wrapper cost more than the path evaluations it saved.
    """

    __slots__ = ("_motion", "_state", "_t_s")

    def __init__(self, motion: RoverMotion, t_s: float) -> None:
        self._motion = motion
        self._t_s = t_s
        self._state: RoverState | None = None

    def __call__(self) -> RoverState:
        if self._state is None:
            self._state = self._motion.state_at(self._t_s)
        return self._state


def safety_thresholds(landing: LandingPolicySpec) -> SafetyThresholds:
    """The rover's landing policy as the scenario's ``[landing]`` table gives it."""
    return SafetyThresholds(
        policy=landing.policy,
        max_yaw_rate_dps=landing.max_yaw_rate_dps,
        max_accel_mps2=landing.max_accel_mps2,
        settle_s=landing.settle_s,
        headings_deg=landing.headings_deg,
        heading_tolerance_deg=landing.heading_tolerance_deg,
        min_window_s=landing.min_window_s,
    )


def route_window_of(
    landing: LandingPolicySpec, motion: RoverMotion
) -> Callable[[float], LandingWindow] | None:
    """The rover's landing window over time, where its policy uses its route ("route").

    Other policies broadcast no window, so their UAVs land exactly as before: the
    route is what a field rover must be configured with, not something it always has.
    """
    if landing.policy != "route":
        return None
    bounds = StraightBounds(landing.straight_max_lateral_mps2, landing.straight_max_yaw_rate_dps)

    def window_at(t_s: float) -> LandingWindow:
        s_m, speed_mps, _ = motion.speed.at(t_s)
        return landing_window(motion.path.curvature, s_m, speed_mps, bounds)

    return window_at


class FastRun:
    """One fast-mode run; ``run()`` returns the result and the trace for plotting."""

    def __init__(self, scenario: Scenario, estimator: str | None = None) -> None:
        self.scenario = scenario
        self.estimator = estimator or scenario.estimator
        if self.estimator not in SUPPORTED_ESTIMATORS:
            raise EstimatorUnavailableError(
                f"estimator {self.estimator!r} is not available in fast mode yet "
                f"(available: {', '.join(SUPPORTED_ESTIMATORS)}); run with --estimator truth"
            )
        if scenario.faults.companion_restart_at_s is not None:
            raise HilOnlyFaultError(
                "faults.companion_restart_at_s kills and restarts the companion process: "
                "hil only (run with --mode hil)"
            )
        self.rover_motion = RoverMotion(scenario.rover)
        rover0 = self.rover_motion.state_at(0.0)
        self._pad_top_m = rover0.position_m[2]  # the rover is level
        self._rover_at: Callable[[], RoverState] = lambda: rover0
        seeds = np.random.SeedSequence(scenario.seed).spawn(len(scenario.uavs))
        self.winds = [
            WindField(scenario.disturbance, np.random.default_rng(seed)) for seed in seeds
        ]
        # Each UAV's camera draws from a child of its own seed: adding a camera leaves
        # the wind of a seed unchanged.
        self.uavs = [
            EmulatedUav(
                spec,
                scenario,
                rover0,
                self.estimator,
                np.random.default_rng(seed.spawn(1)[0]),
                wind.step,
                self._surface,
                self._pad_top_m + 0.01,
                UavRealism(scenario, index, self.rover_motion),
            )
            for index, (spec, seed, wind) in enumerate(
                zip(scenario.uavs, seeds, self.winds, strict=True)
            )
        ]
        self.rover_broadcast = RoverBroadcast(scenario.realism, scenario.seed)
        self.link = FastRoverLink(
            safety_thresholds(scenario.landing),
            [u.spec.id for u in self.uavs],
            faults=link_faults(scenario.faults, scenario.realism),
            seed=scenario.seed,
            route_window=route_window_of(scenario.landing, self.rover_motion),
        )
        self.referee = Referee([u.spec.id for u in self.uavs], scenario.rover.body_size_m)
        self.trace = RunTrace(uavs={u.spec.id: u.trace_of for u in self.uavs})
        self._flag: LandingFlag | None = None
        faults = scenario.faults
        self.attacker: LinkAttacker | None = None
        if faults.replay_attack_at_s is not None or faults.forge_as_rover_at_s is not None:
            self.attacker = LinkAttacker(self.link)
        self._attacks_done: set[str] = set()

    # ---------------------------------------------------------------- the world

    def _surface(self, x_m: float, y_m: float, t_s: float) -> SurfaceSample:
        """The pad (a square on the rover at pad height) or the ground around it."""
        return pad_or_ground(self._rover_at(), self.scenario.rover.pad_size_m, x_m, y_m)

    def _landing_flag(self, rover: RoverState) -> LandingFlag:
        """The rover's cycle: its coordinator decides, the flag goes out on the bus.

        What the rover knows of itself, and broadcasts, is its own navigation
        estimate in its own frame (``realism.rover_broadcast``; the truth when ideal).
        """
        flag = self.link.broadcast(self.rover_broadcast(rover))
        if self.attacker is not None:
            self._attack(rover.t_s, flag)
        return flag

    def _attack(self, t_s: float, flag: LandingFlag) -> None:
        """SPEC §5.5's attacks, on the bus right after the rover's cycle (``link_attacks``)."""
        attacker, faults = self.attacker, self.scenario.faults
        assert attacker is not None
        attacker.overhear()
        replay_at, forge_at = faults.replay_attack_at_s, faults.forge_as_rover_at_s
        if replay_at is not None and t_s >= replay_at and "replay" not in self._attacks_done:
            self._attacks_done.add("replay")
            attacker.replay_all()
        if forge_at is not None and t_s >= forge_at and "forge" not in self._attacks_done:
            self._attacks_done.add("forge")
            attacker.forge_as_rover(self._forger(), t_s, flag.seq + 1)

    def _forger(self) -> int:
        """The UAV whose files were stolen: the faults' first ``uav``, else the last in line."""
        uav = self.scenario.faults.uav
        return uav[0] if uav else max(u.spec.id for u in self.uavs)

    def _control(self, uav: EmulatedUav, rover: RoverState, flag: LandingFlag) -> None:
        """One companion cycle on what this UAV heard (``flag`` is the rover's, for the trace)."""
        heard_flag, heard_rover = self.link.hear(uav.spec.id, rover.t_s)
        known = self._rover_known(uav, rover, heard_rover)
        decision = uav.control(rover.t_s, heard_flag, known)
        self.link.report_phase(uav.spec.id, uav.cycle.phase(), rover.t_s)
        out = decision.out
        tr = uav.trace_of
        if out is not None:
            for transition in out.transitions:
                tr.transitions.append(transition)
                if (
                    transition.from_mode is FlightMode.LAND
                    and transition.to_mode is FlightMode.HOVER_TRACK
                ):
                    self.referee.results[uav.spec.id].aborts += 1
        telemetry = uav.autopilot.airframe.telemetry(rover.t_s)
        truth = relative_estimate(rover, telemetry)
        tr.t_s.append(rover.t_s)
        tr.position_m.append(telemetry.position_m)
        tr.rel_position_m.append(truth.rel_position_m)
        tr.rel_velocity_mps.append(truth.rel_velocity_mps)
        mode = uav.cycle.mode
        engagement = uav.cycle.supervisor.engagement
        tr.mode.append(
            mode.value if mode is not None and uav.cycle.supervisor.flying else engagement.value
        )

    @staticmethod
    def _rover_known(
        uav: EmulatedUav, truth: RoverState, heard: RoverState | None
    ) -> RoverState | None:
        """What this UAV's estimator is given of the rover besides its camera.

        truth: the ground truth (a debugging aid), in the frame of the UAV's own
        estimate, so that pad − telemetry is the true relative state even when the
        telemetry is PX4's estimate (the field profile) — an oracle of the relative
        state, not "a perfect rover and a GNSS-wrong UAV"; cooperative: what the
        link carried (DBC-quantised, None once stale); vision: nothing.
        """
        if uav.estimator == "truth":
            t_s = truth.t_s
            seen, real = uav.autopilot.telemetry(t_s), uav.autopilot.airframe.telemetry(t_s)
            if seen is real:
                return truth
            dp = [a - b for a, b in zip(seen.position_m, real.position_m, strict=True)]
            dv = [a - b for a, b in zip(seen.velocity_mps, real.velocity_mps, strict=True)]
            return dataclasses.replace(
                truth,
                position_m=tuple(p + d for p, d in zip(truth.position_m, dp, strict=True)),
                velocity_mps=tuple(v + d for v, d in zip(truth.velocity_mps, dv, strict=True)),
            )
        if uav.estimator == "cooperative":
            return heard
        return None

    def _physics(self, uav: EmulatedUav, t_s: float, dt: float) -> None:
        """One physics step of this UAV's PX4 and airframe, then the referee looks."""
        if uav.down:
            return
        autopilot = uav.autopilot
        autopilot.step(t_s, dt)
        state = autopilot.state
        z = float(state.position_m[2])
        previous_z, uav.previous_z_m = uav.previous_z_m, z
        if uav.on_pad:
            if z > self._pad_top_m + LEFT_PAD_M:
                uav.on_pad, uav.left_pad = False, True  # took off again for its goal
            elif not self.referee.resting(
                uav.spec.id, state.position_m, self._rover_at(), self.scenario.rover.pad_size_m
            ):
                uav.down = True
                self.link.report(uav.spec.id, UavPhase.DONE, t_s)
            return
        if z > self._pad_top_m and z > 0.0:
            return  # nothing to touch: detect_contact's own first test, without the rover
        rover = self._rover_at()
        contact, uav.contacts_seen = step_contact(
            t_s,
            state.position_m,
            state.velocity_mps,
            autopilot.contacts,
            uav.contacts_seen,
            rover,
            self.scenario,
            previous_z,
        )
        if contact is None:
            return
        flag = self._flag
        self.referee.contact(
            uav.spec.id,
            contact,
            rover,
            autopilot_mode=autopilot.mode.mavsdk_name,
            cleared_uav_id=None if flag is None else flag.cleared_uav_id,
            leaving=uav.left_pad,
        )
        uav.trace_of.contact = contact
        if uav.spec.id in self.referee.down:
            uav.down = True
            # Scoring the others needs the pad free, so it leaves the schedule (reported
            # as DONE) — a simplification: a UAV wrecked on a real pad would block it.
            self.link.report(uav.spec.id, UavPhase.DONE, t_s)
        else:
            uav.on_pad = True

    def _done(self, t_s: float) -> bool:
        return all(u.settled(t_s) for u in self.uavs)

    def run(self) -> tuple[RunResult, RunTrace]:
        try:
            return self._run()
        finally:
            if self.attacker is not None:
                self.attacker.close()
            self.link.close()

    def _run(self) -> tuple[RunResult, RunTrace]:
        wall_start = time.perf_counter()
        sim = self.scenario.sim
        dt = sim.physics_dt_s
        steps_per_control = max(1, round(1.0 / (sim.control_rate_hz * dt)))
        max_steps = math.ceil(self.scenario.max_time_s / dt)
        step = 0
        t_s = 0.0
        rover_next = self.rover_motion.state_at(0.0)
        while step < max_steps:
            t_s = step * dt
            rover = rover_next
            if step % steps_per_control == 0:
                flag = self._flag = self._landing_flag(rover)
                self.referee.flag(t_s, flag.cleared_uav_id)
                for uav in self.uavs:
                    if not uav.down:
                        self._control(uav, rover, flag)
                self.referee.separation(
                    t_s, {u.spec.id: u.autopilot.state.position_m for u in self.uavs if not u.down}
                )
                self.trace.t_s.append(t_s)
                self.trace.rover_position_m.append(rover.position_m)
                self.trace.rover_heading_rad.append(rover.heading_rad)
                self.trace.landing_safe.append(flag.safe)
                if self._done(t_s):
                    break
            step += 1
            rover_next_at = _RoverAt(self.rover_motion, step * dt)
            self._rover_at = rover_next_at
            for uav in self.uavs:
                self._physics(uav, step * dt, dt)
                uav.capture(step * dt, rover_next_at)
            if (step % steps_per_control == 0) or step >= max_steps:
                rover_next = rover_next_at()
        ends = {u.spec.id: companion_end(u) for u in self.uavs}
        for uav in self.uavs:  # what each companion's receiver refused (SPEC §5.5)
            refused = self.link.security_stats(uav.spec.id)
            counts = self.referee.results[uav.spec.id]
            counts.link_frames_forged, counts.link_frames_replayed = (
                refused.forged,
                refused.replayed,
            )
        result = RunResult(
            scenario=self.scenario.name,
            mode="fast",
            estimator=self.estimator,
            seed=self.scenario.seed,
            sim_time_s=round(t_s, 6),
            wall_time_s=time.perf_counter() - wall_start,
            uavs=self.referee.finish(ends, self.scenario.max_time_s),
            landing_order=list(self.referee.landing_order),
            min_separation_m=None if len(self.uavs) < 2 else self.referee.min_separation_m,
            faults=self.scenario.faults.injected(),
        )
        return result, self.trace


def companion_end(uav: EmulatedUav) -> CompanionEnd:
    """How this UAV's companion ended, in the referee's terms."""
    supervisor = uav.cycle.supervisor
    reason = supervisor.reason.text
    pipeline = uav.cycle.pipeline
    if pipeline is not None and pipeline.automaton.abort_reason:
        reason = f"landing aborted: {reason}"
    waiting = pipeline.automaton.window_note if pipeline is not None else ""
    return CompanionEnd(uav.engaged_ever, supervisor.engagement.value, reason, waiting)


def run_fast(scenario: Scenario, estimator: str | None = None) -> tuple[RunResult, RunTrace]:
    """One fast-mode run, with OpenCV single-threaded while it lasts.

    A fast run's OpenCV calls are many and small (a 640×480 frame, a region
    of it): waking OpenCV's thread pool for each cost more wall time than it
    saved and half again the CPU time, measured — and a campaign already runs
    one process per core. The caller's setting is restored afterwards. Only
    speed depends on it: the results with one thread and with two were the
    same bit for bit (every scenario compared).
    """
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return FastRun(scenario, estimator).run()
    finally:
        cv2.setNumThreads(threads)
