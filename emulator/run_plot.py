"""The figure a person looks at after a run: the paper's Fig. 6 (tracks) and Fig. 7 (errors).

Left: plan view of the rover's and every UAV's track, touchdowns marked.
Right, over time: height above the pad, position error along and across the
rover's heading, relative velocity along it, each UAV's mode and the
rover's landing flag (shaded where landing is safe).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from emulator.fast_runner import RunTrace
from emulator.result import RunResult

MODE_LEVELS = {
    "idle": -1,
    "hover_track": 0,
    "land": 1,
    "landed": 2,
    "takeoff": 3,
    "goal": 4,
    "aborted": 5,
    "released": 6,
    "handed_over": 7,
    "done": 8,
}
"""The automaton's modes while the companion flies; the supervisor's state otherwise."""


def _heading_frame_errors(
    rel_p: np.ndarray, rel_v: np.ndarray, heading: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Along-track, cross-track position error and along-track velocity error (rover − UAV)."""
    c, s = np.cos(heading), np.sin(heading)
    along = c * rel_p[:, 0] + s * rel_p[:, 1]
    across = -s * rel_p[:, 0] + c * rel_p[:, 1]
    v_along = c * rel_v[:, 0] + s * rel_v[:, 1]
    return along, across, v_along


def safe_legend(safe: np.ndarray) -> str:
    """The time axis's key to the green shading, saying so when it is all or nothing."""
    text = "green: rover says landing is safe"
    if len(safe) and safe.all():
        return f"{text}: the whole run"
    if not safe.any():
        return f"{text}: never in this run"
    return text


def _shade_safe(ax: plt.Axes, t: np.ndarray, safe: np.ndarray) -> None:
    """Green where the rover's flag said landing is safe (all of it when safe the whole run)."""
    if len(t) < 2:
        return
    ax.fill_between(
        t,
        0,
        1,
        where=safe,
        transform=ax.get_xaxis_transform(),
        color="tab:green",
        alpha=0.08,
        linewidth=0,
    )


def plot_run(result: RunResult, trace: RunTrace, out_path: str | Path) -> Path:
    out = Path(out_path)
    fig = plt.figure(figsize=(14, 8), constrained_layout=True)
    grid = fig.add_gridspec(4, 2, width_ratios=[1.1, 1.0])
    ax_plan = fig.add_subplot(grid[:, 0])
    ax_h = fig.add_subplot(grid[0, 1])
    ax_e = fig.add_subplot(grid[1, 1], sharex=ax_h)
    ax_v = fig.add_subplot(grid[2, 1], sharex=ax_h)
    ax_m = fig.add_subplot(grid[3, 1], sharex=ax_h)

    t_run = np.array(trace.t_s)
    rover = np.array(trace.rover_position_m)
    safe = np.array(trace.landing_safe, dtype=bool)
    heading_all = np.array(trace.rover_heading_rad)
    ax_plan.plot(rover[:, 0], rover[:, 1], color="black", lw=2, label="rover")
    for ax in (ax_h, ax_e, ax_v, ax_m):
        _shade_safe(ax, t_run, safe)

    for uav_result in result.uavs:
        ut = trace.uavs[uav_result.id]
        if not ut.t_s:
            continue
        t = np.array(ut.t_s)
        pos = np.array(ut.position_m)
        rel_p = np.array(ut.rel_position_m)
        rel_v = np.array(ut.rel_velocity_mps)
        heading = np.interp(t, t_run, heading_all)
        along, across, v_along = _heading_frame_errors(rel_p, rel_v, heading)
        if ut.contact is not None:  # errors to the pad mean nothing once on it or past it
            after = t > ut.contact.t_s
            for series in (along, across, v_along):
                series[after] = np.nan
        label = f"UAV {uav_result.id}"
        (line,) = ax_plan.plot(pos[:, 0], pos[:, 1], lw=1.2, label=label)
        colour = line.get_color()
        if ut.contact is not None:
            idx = min(len(pos) - 1, int(np.searchsorted(t, ut.contact.t_s)))
            marker = "*" if uav_result.landed else "x"
            ax_plan.plot(
                pos[idx, 0],
                pos[idx, 1],
                marker,
                ms=14,
                color=colour,
                label=f"{label} touchdown ({uav_result.outcome})",
            )
        height = -rel_p[:, 2]
        if ut.contact is not None:
            height[t > ut.contact.t_s] = np.nan
        ax_h.plot(t, height, color=colour, label=label)
        ax_e.plot(t, along, color=colour, label=f"{label} along")
        ax_e.plot(t, across, color=colour, ls="--", label=f"{label} across")
        ax_v.plot(t, v_along, color=colour, label=label)
        ax_m.step(
            t, [MODE_LEVELS.get(m, -2) for m in ut.mode], where="post", color=colour, label=label
        )

    ax_plan.set_aspect("equal", adjustable="datalim")
    ax_plan.set_xlabel("x [m]")
    ax_plan.set_ylabel("y [m]")
    ax_plan.set_title("tracks (plan view)")
    ax_plan.legend(loc="best", fontsize=8)
    ax_plan.grid(alpha=0.3)
    ax_h.set_ylabel("height above pad [m]")
    ax_e.set_ylabel("pad − UAV [m]")
    ax_e.axhline(0, color="grey", lw=0.5)
    ax_v.set_ylabel("rel. velocity\nalong track [m/s]")
    ax_v.axhline(0, color="grey", lw=0.5)
    ax_m.set_yticks(list(MODE_LEVELS.values()), list(MODE_LEVELS.keys()), fontsize=7)
    ax_m.set_xlabel(f"time [s]  ({safe_legend(safe)})")
    for ax in (ax_h, ax_e, ax_v, ax_m):
        ax.grid(alpha=0.3)
    ax_e.legend(fontsize=7, ncol=2)
    verdict = "success" if result.success else "FAILED"
    errors = ", ".join(
        f"UAV {u.id}: {u.touchdown_error_m:.2f} m"
        if u.touchdown_error_m is not None
        else f"UAV {u.id}: {u.outcome}"
        for u in result.uavs
    )
    fig.suptitle(f"{result.scenario} — {verdict} ({errors}); estimator {result.estimator}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
