"""The emulated PX4's take-off and landing held against a real PX4's log (README figures).

``python -m emulator.px4.takeoff_comparison [LOG.ulg]`` (pyulog, a test
dependency) reads a PX4 SITL log of an auto take-off and a Return that
lands at once (``shared/data/px4-ulog/sample_px4_events.ulg``: PX4 v1.15,
take-off to MIS_TAKEOFF_ALT 2.5 m, RTL within the acceptance radius, so it
lands where it is), flies the same sequence on ``Px4Autopilot`` with the
log's own parameters, and prints the same figures for both:

* take-off command → lift-off (0.1 m up), → 2 m up, → Hold (take-off done);
* the fastest climb; the height Hold starts at;
* the descent rate in Land (median between the first and the last second);
* PX4's land detector: ground contact → landed, landed → disarmed.

Heights are the vehicle's own estimate (vehicle_local_position) in the log,
the truth in the emulator (the ideal profile has no estimate error).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SAMPLE_LOG = "shared/data/px4-ulog/sample_px4_events.ulg"


def default_log() -> Path:
    """``../shared/…`` beside the checkout (a worktree one level deeper looks a level up),
    else the copy the repository's tests carry (``tests/data/px4-ulog``)."""
    repo = Path(__file__).resolve().parents[2]
    candidates = [
        repo.parent / SAMPLE_LOG,
        repo.parent.parent / SAMPLE_LOG,
        repo / "tests/data/px4-ulog" / Path(SAMPLE_LOG).name,
    ]
    return next((c for c in candidates if c.exists()), candidates[0])


NAV_STATE_LOITER, NAV_STATE_RTL, NAV_STATE_TAKEOFF = 4, 5, 17
LOG_PARAMETERS = (
    "MIS_TAKEOFF_ALT",
    "MPC_TKO_SPEED",
    "MPC_TKO_RAMP_T",
    "COM_SPOOLUP_TIME",
    "MPC_LAND_SPEED",
    "MPC_LAND_ALT1",
    "MPC_LAND_ALT2",
    "MPC_Z_V_AUTO_DN",
    "LNDMC_TRIG_TIME",
    "COM_DISARM_LAND",
)


@dataclass(frozen=True)
class Figures:
    command_to_liftoff_s: float
    command_to_2m_s: float
    command_to_hold_s: float
    peak_climb_mps: float
    hold_height_m: float
    descent_mps: float
    contact_to_landed_s: float
    landed_to_disarmed_s: float

    ROWS = (
        ("take-off command → lift-off (0.1 m)", "command_to_liftoff_s", "s"),
        ("take-off command → 2 m up", "command_to_2m_s", "s"),
        ("take-off command → Hold", "command_to_hold_s", "s"),
        ("fastest climb", "peak_climb_mps", "m/s"),
        ("height when Hold starts", "hold_height_m", "m"),
        ("descent rate in Land (median)", "descent_mps", "m/s"),
        ("ground contact → landed", "contact_to_landed_s", "s"),
        ("landed → disarmed", "landed_to_disarmed_s", "s"),
    )


def _first(t: np.ndarray, mask: np.ndarray) -> float:
    hits = np.flatnonzero(mask)
    return float(t[hits[0]]) if hits.size else math.nan


def _descent(t: np.ndarray, vz_up: np.ndarray, start_s: float, contact_s: float) -> float:
    window = (t > start_s + 1.0) & (t < contact_s - 1.0)
    return float(np.median(-vz_up[window]))


def from_ulog(path: Path) -> tuple[Figures, dict[str, float], float]:
    """The figures of a real PX4 log, its parameters the emulation takes over, Hold → Return s."""
    from pyulog import ULog

    log = ULog(str(path))

    def topic(name: str) -> dict[str, np.ndarray]:
        return log.get_dataset(name).data

    local = topic("vehicle_local_position")
    t0 = int(local["timestamp"][0])

    def seconds(stamps: np.ndarray) -> np.ndarray:
        return (stamps.astype(np.int64) - t0) * 1e-6

    status, land = topic("vehicle_status"), topic("vehicle_land_detected")
    st_t, nav, arming = seconds(status["timestamp"]), status["nav_state"], status["arming_state"]
    command_s = _first(st_t, nav == NAV_STATE_TAKEOFF)
    hold_s = _first(st_t, (nav == NAV_STATE_LOITER) & (st_t > command_s))
    land_start_s = _first(st_t, (nav == NAV_STATE_RTL) & (st_t > hold_s))
    disarmed_s = _first(st_t, (arming == 1) & (st_t > command_s))
    t = seconds(local["timestamp"])
    up, vz_up = -local["z"], -local["vz"]
    up0 = float(up[np.searchsorted(t, command_s)])
    ld_t = seconds(land["timestamp"])
    after = ld_t > land_start_s
    contact_s = _first(ld_t, after & (land["ground_contact"] == 1))
    landed_s = _first(ld_t, after & (land["landed"] == 1))
    flying = (t > command_s) & (t < hold_s)
    figures = Figures(
        command_to_liftoff_s=_first(t, (t > command_s) & (up - up0 > 0.1)) - command_s,
        command_to_2m_s=_first(t, (t > command_s) & (up - up0 >= 2.0)) - command_s,
        command_to_hold_s=hold_s - command_s,
        peak_climb_mps=float(vz_up[flying].max()),
        hold_height_m=float(up[np.searchsorted(t, hold_s)] - up0),
        descent_mps=_descent(t, vz_up, land_start_s, contact_s),
        contact_to_landed_s=landed_s - contact_s,
        landed_to_disarmed_s=disarmed_s - landed_s,
    )
    params = {k: float(log.initial_parameters[k]) for k in LOG_PARAMETERS}
    return figures, params, land_start_s - hold_s


def from_emulator(px4_parameters: dict[str, float], hold_for_s: float) -> Figures:
    """The same sequence on Px4Autopilot: arm + take-off, Hold for ``hold_for_s``, Return."""
    from emulator.px4 import Px4Autopilot, Px4Params, modes
    from emulator.quadrotor import PointMassQuadrotor, QuadrotorState
    from emulator.scenario import VehicleSpec

    params = Px4Params().with_px4(**px4_parameters)
    airframe = PointMassQuadrotor(VehicleSpec(), QuadrotorState(np.zeros(3), np.zeros(3)))
    ap = Px4Autopilot(1, airframe, params)
    dt = 0.005
    assert ap.arm() == 0 and ap.takeoff() == 0
    rows: list[tuple[float, float, float, str, bool, bool, bool]] = []
    t, hold_s, land_start_s = 0.0, math.nan, math.nan
    while t < 60.0:
        t += dt
        ap.step(t, dt)
        s = ap.state
        rows.append(
            (
                t,
                float(s.position_m[2]),
                float(s.velocity_mps[2]),
                ap.mode.mavsdk_name,
                ap.land_detector.ground_contact,
                ap.landed,
                ap.armed,
            )
        )
        if hold_s != hold_s and ap.mode == modes.HOLD:
            hold_s = t
        if land_start_s != land_start_s and t >= hold_s + hold_for_s:
            assert ap.return_to_launch() == 0
            land_start_s = t
        if not ap.armed:
            break
    tt = np.array([r[0] for r in rows])
    up = np.array([r[1] for r in rows])
    vz = np.array([r[2] for r in rows])
    contact = np.array([r[4] for r in rows]) & (tt > land_start_s)
    landed = np.array([r[5] for r in rows]) & (tt > land_start_s)
    contact_s, landed_s = _first(tt, contact), _first(tt, landed)
    return Figures(
        command_to_liftoff_s=_first(tt, up > 0.1),
        command_to_2m_s=_first(tt, up >= 2.0),
        command_to_hold_s=hold_s,
        peak_climb_mps=float(vz[tt < hold_s].max()),
        hold_height_m=float(up[np.searchsorted(tt, hold_s)]),
        descent_mps=_descent(tt, vz, land_start_s, contact_s),
        contact_to_landed_s=landed_s - contact_s,
        landed_to_disarmed_s=t - landed_s,
    )


def compare(path: Path | None = None) -> tuple[Figures, Figures, dict[str, float]]:
    """(real PX4, emulated PX4, the parameters taken from the log)."""
    real, params, hold_for_s = from_ulog(path or default_log())
    return real, from_emulator(params, hold_for_s), params


def table(real: Figures, emulated: Figures) -> str:
    lines = ["| | real PX4 (SITL log) | emulated PX4 |", "| --- | --- | --- |"]
    for label, key, unit in Figures.ROWS:
        a, b = getattr(real, key), getattr(emulated, key)
        lines.append(f"| {label} | {a:.2f} {unit} | {b:.2f} {unit} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("log", nargs="?", type=Path, default=None)
    args = parser.parse_args(argv)
    real, emulated, params = compare(args.log)
    print(table(real, emulated))
    print("parameters from the log: " + ", ".join(f"{k}={v:g}" for k, v in params.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
