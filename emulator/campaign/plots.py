"""The campaign's figures: success rate against each swept parameter, error distributions.

Success rates are drawn with their 95 % Wilson intervals as error bars,
pooled over the other parameters; touchdown errors are drawn per value of
each swept parameter, so a trend (error growing with rover speed) is visible
at a glance. Figures are written with the Agg backend: no display needed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pandas as pd

from emulator.campaign.statistics import wilson


def plot_campaign(rows: pd.DataFrame, swept: Sequence[str], out_dir: Path) -> list[Path]:
    """Write ``success_rate.png`` and ``touchdown_error.png``; return the paths written."""
    if rows.empty:
        return []
    return [_success_rate(rows, swept, out_dir), _touchdown_error(rows, swept, out_dir)]


def _panels(count: int) -> tuple[plt.Figure, list[plt.Axes]]:
    fig, axes = plt.subplots(1, count, figsize=(4.5 * count, 3.8), squeeze=False)
    return fig, list(axes[0])


def _success_rate(rows: pd.DataFrame, swept: Sequence[str], out_dir: Path) -> Path:
    keys = list(swept) or [None]
    fig, axes = _panels(len(keys))
    for ax, key in zip(axes, keys, strict=True):
        hue = _hue(rows, swept, key)
        series: list[tuple[str, pd.DataFrame]] = [("all runs", rows)]
        if hue is not None:
            parts = list(rows.groupby(hue, sort=False))
            names = _short([str(v) for v, _ in parts])
            series += [(name, part) for name, (_, part) in zip(names, parts, strict=True)]
        numeric = key is not None and pd.api.types.is_numeric_dtype(rows[key])
        for name, part in series:
            groups = [("all", part)] if key is None else list(part.groupby(key, sort=False))
            rates, lo_err, hi_err = [], [], []
            for _, group in groups:
                succeeded, runs = int(group["success"].sum()), len(group)
                lo, hi = wilson(succeeded, runs) or (0.0, 0.0)
                rate = succeeded / runs
                rates.append(rate)
                lo_err.append(max(rate - lo, 0.0))  # Wilson ends can round past the rate
                hi_err.append(max(hi - rate, 0.0))
            x = [float(v) for v, _ in groups] if numeric else list(range(len(groups)))
            pooled = name == "all runs"
            ax.errorbar(
                x,
                rates,
                yerr=[lo_err, hi_err] if pooled else None,
                fmt="o-" if pooled else ".--",
                capsize=3,
                color="black" if pooled else None,
                label=name,
            )
            if not numeric:
                ax.set_xticks(x, _short([str(v) for v, _ in groups]), rotation=20, fontsize=8)
        if hue is not None:
            ax.legend(title=hue, fontsize=7, title_fontsize=7)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(key or "")
        ax.set_ylabel("success rate (95 % Wilson)")
        ax.grid(alpha=0.3)
    fig.suptitle(f"success rate, {len(rows)} runs (bars: pooled runs, 95 % Wilson)")
    fig.tight_layout()
    return _save(fig, out_dir / "success_rate.png")


def _hue(rows: pd.DataFrame, swept: Sequence[str], key: str | None) -> str | None:
    """The other swept key to split a curve by: the first non-numeric one with few values."""
    for other in swept:
        categorical = not pd.api.types.is_numeric_dtype(rows[other])
        if other != key and categorical and rows[other].nunique() <= 6:
            return other
    return None


def _short(labels: list[str]) -> list[str]:
    """``sine(amplitude_m=2, ...)`` reads ``sine`` when that alone tells the values apart."""
    short = [label.split("(")[0] for label in labels]
    return short if len(set(short)) == len(set(labels)) else labels


def _touchdown_error(rows: pd.DataFrame, swept: Sequence[str], out_dir: Path) -> Path:
    # Only runs where every UAV landed: a partial landing's error would flatter the run.
    landed = rows[rows["success"]]
    keys = [None, *swept]
    fig, axes = _panels(len(keys))
    for ax, key in zip(axes, keys, strict=True):
        if key is None:
            ax.hist(landed.get("touchdown_error_max_m", pd.Series(dtype=float)), bins=30)
            ax.set_xlabel("touchdown error (worst UAV) [m]")
            ax.set_ylabel("runs")
            ax.set_title(f"{len(landed)} runs with every UAV down")
        else:
            groups = list(landed.groupby(key, sort=False))
            data = [g["touchdown_error_max_m"].to_numpy(dtype=float) for _, g in groups]
            if data:
                ax.boxplot(data, tick_labels=_short([str(v) for v, _ in groups]))
                ax.tick_params(axis="x", labelrotation=20, labelsize=8)
            ax.set_xlabel(key)
            ax.set_ylabel("touchdown error [m]")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, out_dir / "touchdown_error.png")


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
