"""``emulator run SCENARIO --mode hil``: the command's side of a hil run (JSON, summary, status)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from emulator.hil_runner import HilError, HilLog, run_hil
from emulator.scenario import Scenario

EXIT_LANDED, EXIT_NOT_LANDED, EXIT_BAD_INPUT = 0, 1, 2


def run_hil_command(scenario: Scenario, args: argparse.Namespace) -> int:
    """Run, write ``--json``, print the summary; exit status as fast mode's."""
    if args.plot_out:
        # The hil run has no sampled trace of its own yet: the companions' logs hold it.
        print(
            "emulator: --plot is not available in hil mode; record with --log DIR and plot "
            "each UAV's log with `companion replay LOG --plot OUT.png`",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    log = None
    if args.log_out:
        # One MCAP per companion process (each records its own flight, as on a vehicle).
        folder = Path(args.log_out)
        if folder.suffix == ".mcap":
            folder = folder.with_suffix("")
        log = HilLog(folder, args.log_frame_rate, args.log_max_mb)
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    try:
        live = getattr(args, "live", None)
        if live is not None and not args.quiet:
            ids = ", ".join(f"uav{u.id} ws://{live[0]}:{live[1] + u.id}" for u in scenario.uavs)
            print(f"live view: ws://{live[0]}:{live[1]} (truth); {ids}", flush=True)
        result, out = run_hil(scenario, args.estimator, log=log, live=live)
    except HilError as exc:
        print(f"emulator: {args.scenario}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json_out:
        path = Path(args.json_out)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=2) + "\n")
    if not args.quiet:
        print(result.summary())
        p50, p99 = out.get("setpoint_latency_p50_ms"), out.get("setpoint_latency_p99_ms")
        if p50 is not None:
            print(
                "  setpoint latency (telemetry in -> setpoint out): "
                f"p50 {p50:.2f} ms, p99 {p99:.2f} ms"
            )
        if out.get("logs"):
            print(f"  process logs kept in {out['logs']}")
        for path in out.get("flight_logs", []):
            print(f"  flight log: {path}")
        if out.get("truth_log"):
            print(f"  ground truth log: {out['truth_log']}")
        if args.json_out:
            print(f"  json: {args.json_out}")
    return EXIT_LANDED if result.success else EXIT_NOT_LANDED
