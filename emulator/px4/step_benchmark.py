"""What the emulated PX4 costs per physics step, against the bare airframe it wraps.

``python -m emulator.px4.step_benchmark`` prints µs per step for the bare
``PointMassQuadrotor.step`` and for ``Px4Autopilot.step`` in offboard
attitude passthrough (what fast mode adds to each of its 200 Hz steps per
UAV) and in Hold (PX4's own position controller flying), each the best of
five runs of 20 000 steps, with wind, on a pad-top surface the vehicle
flies above (as fast mode's).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from companion.messages import AttitudeSetpoint
from emulator.px4 import modes
from emulator.px4.autopilot import Px4Autopilot
from emulator.px4.modes import Px4Mode
from emulator.px4.world import SurfaceSample
from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
from emulator.scenario import DisturbanceSpec, VehicleSpec
from emulator.wind import WindField

DT = 0.005


def _airframe() -> PointMassQuadrotor:
    return PointMassQuadrotor(
        VehicleSpec(), QuadrotorState(np.array([0.0, 0.0, 10.0]), np.zeros(3))
    )


def _pad(x_m: float, y_m: float, t_s: float) -> SurfaceSample:
    return SurfaceSample(0.4)


def _best_us(run: Callable[[int], None], steps: int, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run(steps)
        best = min(best, time.perf_counter() - start)
    return best / steps * 1e6


def measure(steps: int = 20_000) -> dict[str, float]:
    """µs per step: bare airframe, autopilot passthrough, autopilot in Hold."""
    wind_spec = DisturbanceSpec(wind_mps=(2.0, 0.0), gust_std_mps=0.5)
    sp = AttitudeSetpoint(0.0, 0.01, 0.02, 0.0, 0.0, VehicleSpec().hover_thrust)

    bare = _airframe()
    bare_wind = WindField(wind_spec, np.random.default_rng(0))

    def run_bare(n: int) -> None:
        for _ in range(n):
            bare.step(sp, bare_wind.step(DT), DT)

    def autopilot(mode: Px4Mode) -> Px4Autopilot:
        wind = WindField(wind_spec, np.random.default_rng(0))
        return Px4Autopilot(
            1, _airframe(), surface=_pad, wind=wind.step, surface_top_m=0.4, start_mode=mode
        )

    offboard = autopilot(modes.HOLD)
    clock = {"t": 0.0}
    for _ in range(3):
        offboard.offboard_attitude(clock["t"], sp)
        clock["t"] += DT
        offboard.step(clock["t"], DT)
    assert offboard.set_mode(modes.OFFBOARD) == 0

    def run_offboard(n: int) -> None:
        t = clock["t"]
        for i in range(n):
            if i % 4 == 0:  # a 50 Hz companion
                offboard.offboard_attitude(t, sp)
            t += DT
            offboard.step(t, DT)
        clock["t"] = t

    hold = autopilot(modes.HOLD)
    hold_clock = {"t": 0.0}

    def run_hold(n: int) -> None:
        t = hold_clock["t"]
        for _ in range(n):
            t += DT
            hold.step(t, DT)
        hold_clock["t"] = t

    out = {
        "bare_airframe_us": _best_us(run_bare, steps),
        "autopilot_offboard_us": _best_us(run_offboard, steps),
        "autopilot_hold_us": _best_us(run_hold, steps),
    }
    assert offboard.mode == modes.OFFBOARD and hold.mode == modes.HOLD
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    args = parser.parse_args(argv)
    r = measure(args.steps)
    bare, off, hold = r["bare_airframe_us"], r["autopilot_offboard_us"], r["autopilot_hold_us"]
    print(f"PointMassQuadrotor.step (bare, with wind)  {bare:6.2f} µs/step")
    print(f"Px4Autopilot.step, offboard attitude       {off:6.2f} µs/step  (+{off - bare:.2f} µs)")
    print(
        f"Px4Autopilot.step, Hold (position control) {hold:6.2f} µs/step  (+{hold - bare:.2f} µs)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
