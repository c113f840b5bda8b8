"""The figure of a flight log: what happened, read from the log alone.

Why from the log and not from the emulator's trace: the same figure then
serves an emulated run, a real flight and a log someone sends in. Where the
log holds ground truth (``/truth/*``, emulator only) errors are measured
against it; otherwise against what the UAV itself received (its telemetry
and the rover's broadcast state), and the axis says so.

Left: plan view of the rover's and each UAV's track, touchdowns marked.
Right, over time: distance and height to the pad, relative velocity, each
UAV's automaton mode with the rover's landing flag shaded where landing is
safe, and — when the log has them — the detection rate and the estimator's
error against truth.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from companion.flight_log.log_reader import FlightLog
from companion.messages import FlightMode

MODE_ORDER = list(FlightMode)
_PLOTTED = {
    "telemetry",
    "rover_state",
    "flag",
    "mode_transition",
    "detection",
    "estimate",
    "truth_uav",
    "truth_rover",
}


@dataclass
class _Track:
    t: list[float] = field(default_factory=list)
    position: list[tuple[float, float, float]] = field(default_factory=list)
    velocity: list[tuple[float, float, float]] = field(default_factory=list)

    def add(self, t: float, position: tuple[float, ...], velocity: tuple[float, ...]) -> None:
        self.t.append(t)
        self.position.append((position[0], position[1], position[2]))
        self.velocity.append((velocity[0], velocity[1], velocity[2]))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.asarray(self.t, dtype=float),
            np.asarray(self.position, dtype=float).reshape(-1, 3),
            np.asarray(self.velocity, dtype=float).reshape(-1, 3),
        )


@dataclass
class _UavSeries:
    own: _Track = field(default_factory=_Track)  # telemetry: what the UAV believed
    truth: _Track = field(default_factory=_Track)
    rover_seen: _Track = field(default_factory=_Track)  # the rover state it received
    flag_t: list[float] = field(default_factory=list)
    flag_safe: list[bool] = field(default_factory=list)
    transitions: list[tuple[float, FlightMode]] = field(default_factory=list)
    detection_t: list[float] = field(default_factory=list)
    detection_found: list[bool] = field(default_factory=list)
    estimate_t: list[float] = field(default_factory=list)
    estimate_rel: list[tuple[float, float, float]] = field(default_factory=list)


@dataclass
class _LogSeries:
    rover_truth: _Track = field(default_factory=_Track)
    uavs: dict[int, _UavSeries] = field(default_factory=lambda: defaultdict(_UavSeries))


def _collect(log: FlightLog) -> _LogSeries:
    series = _LogSeries()
    for item in log.messages(_PLOTTED):
        m, kind, t = item.message, item.channel.kind, item.t_s
        if kind == "truth_rover":
            series.rover_truth.add(t, m.position_m, m.velocity_mps)
            continue
        assert item.channel.uav_id is not None
        uav = series.uavs[item.channel.uav_id]
        if kind == "telemetry":
            uav.own.add(t, m.position_m, m.velocity_mps)
        elif kind == "truth_uav":
            uav.truth.add(t, m.position_m, m.velocity_mps)
        elif kind == "rover_state":
            uav.rover_seen.add(t, m.position_m, m.velocity_mps)
        elif kind == "flag":
            uav.flag_t.append(t)
            uav.flag_safe.append(m.safe)
        elif kind == "mode_transition":
            uav.transitions.append((t, m.to_mode))
        elif kind == "detection":
            uav.detection_t.append(t)
            uav.detection_found.append(m.found)
        elif kind == "estimate":
            uav.estimate_t.append(t)
            uav.estimate_rel.append(m.rel_position_m)
    return series


def _interp(t: np.ndarray, src_t: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, src_t, values[:, i]) for i in range(values.shape[1])])


def _relative(
    uav: _UavSeries, rover_truth: _Track
) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
    """(t, pad − UAV position, pad − UAV velocity, from truth?) over the UAV's samples."""
    truth = bool(uav.truth.t) and bool(rover_truth.t)
    uav_track = uav.truth if truth else uav.own
    rover_track = rover_truth if truth else uav.rover_seen
    t, p, v = uav_track.arrays()
    rt, rp, rv = rover_track.arrays()
    if len(t) == 0 or len(rt) == 0:
        empty = np.zeros((0, 3))
        return np.zeros(0), empty, empty, truth
    return t, _interp(t, rt, rp) - p, _interp(t, rt, rv) - v, truth


def _mode_steps(uav: _UavSeries, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    t0 = uav.own.t[0] if uav.own.t else 0.0
    times = [t0] + [t for t, _ in uav.transitions] + [t_end]
    modes = [FlightMode.HOVER_TRACK] + [m for _, m in uav.transitions]
    levels = [MODE_ORDER.index(m) for m in modes] + [MODE_ORDER.index(modes[-1])]
    return np.asarray(times), np.asarray(levels)


def _touchdowns(uav: _UavSeries) -> list[tuple[float, np.ndarray]]:
    t, p, _ = (uav.truth if uav.truth.t else uav.own).arrays()
    if len(t) == 0:
        return []
    return [
        (td, _interp(np.array([td]), t, p)[0])
        for td, mode in uav.transitions
        if mode is FlightMode.LANDED
    ]


def _detection_rate(t: np.ndarray, found: np.ndarray, window_s: float = 1.0) -> np.ndarray:
    """Fraction of cycles with the target found over the trailing ``window_s``."""
    cumulative = np.concatenate([[0.0], np.cumsum(found)])
    start = np.searchsorted(t, t - window_s, side="right")
    count = np.arange(1, len(t) + 1) - start
    return (cumulative[1:] - cumulative[start]) / np.maximum(count, 1)


def _plan_view(ax: Axes, series: _LogSeries) -> None:
    _, rover_p, _ = series.rover_truth.arrays()
    if len(rover_p) == 0:  # no truth: the rover as the UAVs heard it
        seen = [u.rover_seen.arrays()[1] for u in series.uavs.values() if u.rover_seen.t]
        rover_p = max(seen, key=len) if seen else rover_p
    if len(rover_p):
        ax.plot(rover_p[:, 0], rover_p[:, 1], color="black", lw=2, label="rover")
    for uav_id, uav in sorted(series.uavs.items()):
        _, p, _ = (uav.truth if uav.truth.t else uav.own).arrays()
        if len(p) == 0:
            continue
        (line,) = ax.plot(p[:, 0], p[:, 1], lw=1.2, label=f"UAV {uav_id}")
        ax.plot(p[0, 0], p[0, 1], "o", color=line.get_color(), ms=5)
        for td, where in _touchdowns(uav):
            ax.plot(where[0], where[1], "x", color=line.get_color(), ms=11, mew=2.5)
            ax.annotate(
                f"touchdown {td:.1f} s",
                (where[0], where[1]),
                fontsize=8,
                xytext=(6, -12),
                textcoords="offset points",
            )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("plan view (o start, x touchdown)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _shade_safe(ax: Axes, uav: _UavSeries) -> None:
    if len(uav.flag_t) < 2:
        return
    ax.fill_between(
        np.asarray(uav.flag_t),
        0,
        1,
        where=np.asarray(uav.flag_safe),
        transform=ax.get_xaxis_transform(),
        color="tab:green",
        alpha=0.12,
        linewidth=0,
        step="post",
    )


def _time_panels(axes: list[Axes], series: _LogSeries, t_end: float) -> None:
    ax_p, ax_v, ax_mode, ax_est = axes
    any_truth = False
    for uav_id, uav in sorted(series.uavs.items()):
        t, rel_p, rel_v, truth = _relative(uav, series.rover_truth)
        any_truth = any_truth or truth
        if len(t):
            (line,) = ax_p.plot(
                t, np.hypot(rel_p[:, 0], rel_p[:, 1]), label=f"UAV {uav_id} horizontal"
            )
            ax_p.plot(t, -rel_p[:, 2], "--", color=line.get_color(), label=f"UAV {uav_id} height")
            ax_v.plot(
                t,
                np.hypot(rel_v[:, 0], rel_v[:, 1]),
                color=line.get_color(),
                label=f"UAV {uav_id} horizontal",
            )
            ax_v.plot(t, rel_v[:, 2], "--", color=line.get_color(), label=f"UAV {uav_id} vertical")
        steps_t, levels = _mode_steps(uav, t_end)
        ax_mode.step(steps_t, levels + 0.04 * (uav_id - 1), where="post", label=f"UAV {uav_id}")
        _shade_safe(ax_mode, uav)
        _estimation(ax_est, uav_id, uav, series.rover_truth)
    source = "truth" if any_truth else "UAV's own telemetry vs received rover state"
    ax_p.set_ylabel("pad − UAV [m]")
    ax_p.set_title(f"position error ({source})", fontsize=9)
    ax_v.set_ylabel("relative velocity [m/s]")
    ax_v.set_title(f"velocity error ({source})", fontsize=9)
    ax_mode.set_yticks(range(len(MODE_ORDER)), [m.value for m in MODE_ORDER], fontsize=7)
    ax_mode.set_title("automaton mode (green: rover says landing is safe)", fontsize=9)
    for ax in (ax_p, ax_v, ax_mode):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    ax_est.set_xlabel("time [s] (log clock)")


def _estimation(ax: Axes, uav_id: int, uav: _UavSeries, rover_truth: _Track) -> None:
    shown = False
    if uav.detection_t:
        t = np.asarray(uav.detection_t)
        ax.plot(
            t,
            _detection_rate(t, np.asarray(uav.detection_found, dtype=float)),
            label=f"UAV {uav_id} detection rate (1 s)",
        )
        shown = True
    if uav.estimate_t and uav.truth.t and rover_truth.t:
        t = np.asarray(uav.estimate_t)
        ut, up, _ = uav.truth.arrays()
        rt, rp, _ = rover_truth.arrays()
        truth_rel = _interp(t, rt, rp) - _interp(t, ut, up)
        error = np.linalg.norm(np.asarray(uav.estimate_rel) - truth_rel, axis=1)
        ax.plot(t, error, "--", label=f"UAV {uav_id} estimate error [m]")
        shown = True
    if shown:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
        ax.set_title("detection rate / estimator error vs truth", fontsize=9)
    elif not ax.lines:
        ax.text(
            0.5,
            0.5,
            "no detections or truth in this log",
            ha="center",
            va="center",
            transform=ax.transAxes,
            fontsize=9,
            color="gray",
        )


def render_log_plot(log: str | Path | FlightLog, out_png: str | Path) -> Path:
    """Draw the log's figure to ``out_png`` (Agg, no display needed) and return its path."""
    flight_log = log if isinstance(log, FlightLog) else FlightLog(Path(log))
    series = _collect(flight_log)
    ends = [u.own.t[-1] for u in series.uavs.values() if u.own.t]
    t_end = max(ends, default=0.0)
    figure = Figure(figsize=(15, 9), layout="constrained")
    FigureCanvasAgg(figure)
    grid = figure.add_gridspec(4, 2, width_ratios=(1.0, 1.3))
    _plan_view(figure.add_subplot(grid[:, 0]), series)
    first = figure.add_subplot(grid[0, 1])
    axes = [first] + [figure.add_subplot(grid[i, 1], sharex=first) for i in range(1, 4)]
    _time_panels(axes, series, t_end)
    name = ", ".join(p.name for p in flight_log.paths)
    status = "" if flight_log.complete else " — cut short (unfinished log)"
    figure.suptitle(f"{name}{status}\nclock: {flight_log.metadata.get('clock', 'unknown')}")
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=90)
    return out
