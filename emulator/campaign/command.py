"""``python -m emulator campaign FILE.toml``: fly what is missing, then write every output.

Outputs under ``--out`` (default ``campaign-results/<campaign name>``):
``runs/<run id>.json`` (one record per run, the resume state), ``runs.csv``
(one row per run), ``summary.csv`` and ``summary.md`` (one row per sweep
cell), ``summary.json`` (SPEC §5.4), ``sessions.jsonl`` (each invocation's
throughput) and the figures ``success_rate.png`` and ``touchdown_error.png``.

Exit status: 0 when every run has a record, 1 when the campaign was
interrupted (run it again to resume), 2 on a bad campaign file.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from emulator.campaign.result_store import STATUS_OK, ResultStore
from emulator.scenario_loader import ScenarioError

if TYPE_CHECKING:
    from emulator.campaign.campaign_file import CampaignSpec
    from emulator.campaign.execution import Task
    from emulator.campaign.variants import RunSpec

# dask, pandas and statsmodels are imported where they are used, so that building the
# `python -m emulator` parser (every `emulator run`) stays as quick as it was.

EXIT_COMPLETE, EXIT_INTERRUPTED, EXIT_BAD_INPUT = 0, 1, 2

_DESCRIPTION = """\
Fly every run of a campaign (a base scenario, a sweep grid, random draws,
seeds) that has no record yet, then write the per-run rows, the summary
(summary.json, .csv, .md, with Wilson intervals per sweep cell) and the
figures under --out. Run it again to resume.

exit status:
  0  every run has a record (runs that crashed count as failed, not missing)
  1  interrupted (Ctrl-C or SIGTERM): what was flown is saved; run it again
  2  the campaign file (or its base scenario) is refused
"""


def add_parser(sub: Any) -> None:
    """The ``campaign`` subcommand of ``python -m emulator``."""
    cmd = sub.add_parser(
        "campaign",
        help="run a Monte Carlo campaign on dask (exit 0 complete, 1 interrupted, 2 bad file)",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cmd.add_argument("campaign", help="campaign TOML file (see campaigns/ and docs/campaigns.md)")
    cmd.add_argument(
        "--workers", type=int, help="LocalCluster worker processes (default: one per CPU)"
    )
    cmd.add_argument("--scheduler", help="address of a running dask scheduler, e.g. tcp://h:8786")
    cmd.add_argument("--out", help="output directory (default campaign-results/<name>)")
    cmd.add_argument(
        "--retry-failed", action="store_true", help="fly again runs that raised or crashed"
    )
    cmd.add_argument(
        "--rerun-all",
        action="store_true",
        help="fly every run again, replacing its record (throughput and determinism checks)",
    )
    cmd.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    """Entry point from ``emulator.__main__``; returns the exit status."""
    if args.workers is not None and args.workers < 1:
        print("emulator: --workers: expected an integer >= 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.workers is not None and args.scheduler:
        print("emulator: --workers and --scheduler exclude each other", file=sys.stderr)
        return EXIT_BAD_INPUT
    previous = signal.signal(signal.SIGTERM, _interrupt)  # a `kill` saves like Ctrl-C does
    try:
        report = run_campaign(
            args.campaign,
            out=args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.no_progress,
            retry_failed=args.retry_failed,
            rerun_all=args.rerun_all,
        )
    except ScenarioError as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        signal.signal(signal.SIGTERM, previous)
    _print_report(report)
    return EXIT_COMPLETE if report["complete"] else EXIT_INTERRUPTED


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run_campaign(
    campaign: str | Path,
    *,
    out: str | Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    retry_failed: bool = False,
    rerun_all: bool = False,
    task: Task | None = None,
) -> dict[str, Any]:
    """Validate, fly the missing runs, write every output; returns ``summary.json``'s content.

    Raises ``CampaignError`` (a ``ScenarioError``) before any run starts when
    the campaign file, its base scenario or any variant is invalid. ``task``
    replaces the per-run function (tests use it to make a run raise or crash).
    """
    from emulator.campaign.campaign_file import load_campaign
    from emulator.campaign.execution import fly
    from emulator.campaign.variants import expand, runs

    spec = load_campaign(campaign)
    planned = runs(spec, expand(spec))
    out_dir = Path(out) if out else Path("campaign-results") / spec.name
    store = ResultStore(out_dir)
    missing = set(store.missing((r.run_id for r in planned), retry_failed=retry_failed))
    todo = [r for r in planned if rerun_all or r.run_id in missing]
    if todo:
        task = task or fly
        session = _fly(spec.name, todo, store, len(planned), workers, scheduler, progress, task)
        with (out_dir / "sessions.jsonl").open("a") as f:
            f.write(json.dumps(session) + "\n")
    return write_outputs(spec, planned, store)


def _fly(
    name: str,
    todo: list[RunSpec],
    store: ResultStore,
    total: int,
    workers: int | None,
    scheduler: str | None,
    progress: bool,
    task: Task,
) -> dict[str, Any]:
    from tqdm import tqdm

    from emulator.campaign.execution import connect, execute

    unique = len({r.run_id for r in todo})
    with tqdm(
        total=total, initial=total - unique, unit="run", desc=name, disable=not progress
    ) as bar:
        failures = 0

        def tick(record: dict[str, Any]) -> None:
            nonlocal failures
            landed = record["status"] == STATUS_OK and record["result"]["success"]
            failures += not landed
            bar.update(1)
            bar.set_postfix(failed=failures, refresh=False)

        with connect(workers, scheduler) as (client, where):
            session = execute(client, todo, store, scheduler=where, on_record=tick, task=task)
    return session.to_json()


def write_outputs(spec: CampaignSpec, planned: list[RunSpec], store: ResultStore) -> dict[str, Any]:
    """The table, summaries and plots from whatever records exist (partial when interrupted)."""
    from emulator.campaign.plots import plot_campaign
    from emulator.campaign.statistics import cell_table, markdown_table, run_rows, summary

    out_dir = store.out_dir
    records = store.load_all(r.run_id for r in planned)
    rows = run_rows(planned, records)
    rows.to_csv(out_dir / "runs.csv", index=False)
    cells = cell_table(spec, rows) if len(rows) else None
    if cells is not None:
        cells.to_csv(out_dir / "summary.csv", index=False)
        (out_dir / "summary.md").write_text(markdown_table(cells))
    sessions_path = out_dir / "sessions.jsonl"
    sessions = (
        [json.loads(line) for line in sessions_path.read_text().splitlines() if line.strip()]
        if sessions_path.exists()
        else []
    )
    report = summary(spec, planned, rows, sessions)
    report["out_dir"] = str(out_dir)
    (out_dir / "summary.json").write_text(json.dumps(report, indent=2, default=_plain) + "\n")
    plot_campaign(rows, spec.swept_keys, out_dir)
    return json.loads(json.dumps(report, default=_plain))


def _plain(value: Any) -> Any:
    """numpy and pandas scalars as plain JSON values."""
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _print_report(report: dict[str, Any]) -> None:
    interval = report["success_rate_wilson95"]
    rate = report["success_rate"]
    lines = [
        f"{report['campaign']}: {report['runs']}/{report['planned_runs']} runs, "
        f"{report['succeeded']} succeeded, {report['failed']} failed "
        f"({report['errored']} raised, {report['crashed']} crashed)",
    ]
    if rate is not None and interval is not None:
        lines.append(f"  success rate {rate:.3f} (95 % Wilson {interval[0]:.3f}-{interval[1]:.3f})")
    for workers, rps in report["throughput"]["runs_per_s_by_workers"].items():
        lines.append(f"  throughput with {workers} worker(s): {rps:.2f} runs/s")
    if not report["complete"]:
        lines.append("  incomplete: run the same command again to fly the missing runs")
    lines.append(f"  outputs: {report['out_dir']}")
    print("\n".join(lines))
