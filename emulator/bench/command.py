"""``python -m emulator bench [--json OUT.json]``: the performance figures of SPEC §6.

Exit status: 0 when every figure was measured (the figures are reported, not
judged: a ratio below its target is for the reader to see), 2 when a
``--scenario`` is unreadable.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from emulator.scenario_loader import ScenarioError

EXIT_MEASURED, EXIT_BAD_INPUT = 0, 2

_DESCRIPTION = """\
Measure the performance figures side by side in one run: the SDRE step in
closed form against scipy's CARE, the red-target detector against OpenCV's
ArUco on the same frame, one companion cycle, and fast mode's real-time
factor. --json writes them with the keys README's Performance section lists.

exit status: 0 measured (the figures are reported, not judged), 2 the
--scenario is refused
"""


def add_parser(sub: Any) -> None:
    """The ``bench`` subcommand of ``python -m emulator``."""
    cmd = sub.add_parser(
        "bench",
        help="performance figures (SDRE, detection vs ArUco, cycle, fast mode), side by side",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    cmd.add_argument("--json", dest="json_out", metavar="OUT.json", help="write the figures here")
    cmd.add_argument(
        "--scenario",
        metavar="SCENARIO.toml",
        help="scenario for the real-time factor (default: one UAV, rover straight at 2 m/s)",
    )


def main(args: argparse.Namespace) -> int:
    """Entry point from ``emulator.__main__``; returns the exit status."""
    from emulator.bench.report import format_report, run_bench

    try:
        figures = run_bench(args.scenario)
    except ScenarioError as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(format_report(figures))
    if args.json_out:
        out = Path(args.json_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(figures, indent=2) + "\n")
    return EXIT_MEASURED
