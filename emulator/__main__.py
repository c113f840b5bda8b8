"""``python -m emulator`` / ``emulator``: fly scenarios, campaigns and the bench.

``emulator run`` exits 0 when every UAV landed, 1 when any did not, 2 on bad
input or when ``--log`` could not be written (the run is still flown and
scored, its JSON and plot written, so the landing result is not lost).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from emulator.scenario_loader import ESTIMATORS, ScenarioError, load_scenario
from rover_link.version import version_text

EXIT_LANDED, EXIT_NOT_LANDED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_NOT_RECORDED = EXIT_BAD_INPUT  # --log's file could not be written: the output asked is bad

_DESCRIPTION = """\
coopland's emulator: emulated PX4s, rover and camera standing in for the
vehicles. run flies one scenario and scores it, campaign flies many (Monte
Carlo, on dask), bench prints the performance figures.
"""

_RUN_DESCRIPTION = """\
Fly a scenario and score every landing.

exit status:
  0  every UAV landed
  1  some UAV did not land (or landed unsafely)
  2  bad input: the scenario or an option is refused (the message names the
     file, the key and what was expected), or --log could not be written
     (the run is still flown and scored; --json and --plot are written)
"""

_MODE_HELP = (
    "fast (default): one process on a simulated clock, far faster than real time; "
    "hil: each UAV an emulated PX4 on loopback UDP, each companion a separate process "
    "through MAVSDK, the rover daemon over the UDP radio link, in real time"
)


DEFAULT_LOG_FRAME_RATE_HZ = 5.0
CAMPAIGN_EXTRA = frozenset({"dask", "distributed", "pandas", "statsmodels", "tqdm"})


def _frame_rate(text: str) -> float | None:
    """``--log-frame-rate``: "all" (None: every frame, lossless) or a rate ≥ 0 in Hz."""
    if text == "all":
        return None
    try:
        rate = float(text)
    except ValueError:
        rate = -1.0
    if not rate >= 0.0:
        raise argparse.ArgumentTypeError(f"expected 'all' or a rate in Hz >= 0, got {text!r}")
    return rate


def _size_mb(text: str) -> float:
    """``--log-max-mb``: a size > 0 in MB (10^6 bytes)."""
    try:
        size = float(text)
    except ValueError:
        size = -1.0
    if not size > 0.0:
        raise argparse.ArgumentTypeError(f"expected a size in MB > 0, got {text!r}")
    return size


def _live_address(text: str) -> tuple[str, int]:
    from companion.flight_log.live_view import parse_address

    try:
        return parse_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def _parser() -> argparse.ArgumentParser:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(prog="emulator", description=_DESCRIPTION, formatter_class=raw)
    parser.add_argument("--version", action="version", version=version_text("emulator"))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = sub.add_parser(
        "run",
        help="fly a scenario and score the landings (exit 0 all landed, 1 not, 2 bad input)",
        description=_RUN_DESCRIPTION,
        formatter_class=raw,
    )
    run.add_argument("scenario", help="scenario TOML file (see scenarios/ and README, Scenarios)")
    run.add_argument("--mode", choices=("fast", "hil"), default="fast", help=_MODE_HELP)
    run.add_argument("--json", dest="json_out", help="write the result JSON here")
    run.add_argument("--plot", dest="plot_out", help="write the tracks/errors figure here (PNG)")
    run.add_argument("--log", dest="log_out", help="record the run to this MCAP file")
    run.add_argument(
        "--log-frame-rate",
        type=_frame_rate,
        default=DEFAULT_LOG_FRAME_RATE_HZ,
        metavar="HZ|all",
        help=f"camera frames kept in the log: HZ per second as JPEG (default "
        f"{DEFAULT_LOG_FRAME_RATE_HZ:g}; replay feeds the logged detections), or 'all' as PNG "
        "(large; replay runs the detector on them)",
    )
    run.add_argument(
        "--log-max-mb",
        type=_size_mb,
        metavar="MB",
        help="rotate the log to OUT_000.mcap, OUT_001.mcap … at this size (replayed as one log)",
    )
    run.add_argument(
        "--live",
        type=_live_address,
        metavar="[HOST:]PORT",
        help="serve the run live to Foxglove over its WebSocket protocol (host 127.0.0.1 unless "
        "given); fast mode then flies at --live-pace times real time",
    )
    run.add_argument(
        "--live-pace",
        type=float,
        default=1.0,
        metavar="X",
        help="with --live in fast mode: X times real time (default 1; 0: as fast as it runs)",
    )
    run.add_argument("--estimator", choices=ESTIMATORS, help="override the scenario's estimator")
    run.add_argument("--quiet", action="store_true", help="print nothing but errors")
    from emulator.campaign.command import add_parser as add_campaign_parser

    add_campaign_parser(sub)
    from emulator.bench.command import add_parser as add_bench_parser

    add_bench_parser(sub)
    from emulator.vehicle_command import add_parser as add_vehicle_parser

    add_vehicle_parser(sub)
    return parser


def _run(args: argparse.Namespace) -> int:
    try:
        scenario = load_scenario(args.scenario)
    except ScenarioError as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.mode == "hil":
        from emulator.hil_cli import run_hil_command

        return run_hil_command(scenario, args)
    from emulator.fast_runner import EstimatorUnavailableError, run_fast

    log_files: list[Path] = []
    live = None
    try:
        if args.live is not None:
            from companion.flight_log.live_view import LiveView, LiveViewError

            try:
                live = LiveView(*args.live, name=f"coopland {scenario.name}")
            except LiveViewError as exc:
                print(f"emulator: {exc}", file=sys.stderr)
                return EXIT_BAD_INPUT
            print(f"live view: {live.url}", flush=True)
        if args.log_out or live is not None:
            from emulator.recorded_run import run_fast_recorded

            result, trace, log_files = run_fast_recorded(
                scenario,
                args.log_out,
                args.estimator,
                frame_rate_hz=args.log_frame_rate,
                max_bytes=None if args.log_max_mb is None else max(1, round(args.log_max_mb * 1e6)),
                live=live,
                pace=args.live_pace if live is not None and args.live_pace > 0 else None,
            )
        else:
            result, trace = run_fast(scenario, args.estimator)
    except EstimatorUnavailableError as exc:
        print(f"emulator: {args.scenario}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        if live is not None:
            live.close()
    if args.json_out:
        out = Path(args.json_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result.to_json(), indent=2) + "\n")
    if args.plot_out:
        from emulator.run_plot import plot_run

        plot_run(result, trace, args.plot_out)
    if not args.quiet:
        print(result.summary())
        if args.plot_out:
            print(f"  plot: {args.plot_out}")
        if args.json_out:
            print(f"  json: {args.json_out}")
        if len(log_files) == 1:
            print(f"  log: {log_files[0]}")
        elif log_files:
            print(f"  log: {log_files[0]} … {log_files[-1].name} ({len(log_files)} segments)")
    if args.log_out and not log_files:
        print(
            f"emulator: {args.log_out}: the run was not recorded (see above); "
            f"exit status {EXIT_NOT_RECORDED}",
            file=sys.stderr,
        )
        return EXIT_NOT_RECORDED
    return EXIT_LANDED if result.success else EXIT_NOT_LANDED


def main(argv: list[str] | None = None) -> None:
    from rover_link.command_guard import guarded

    raise SystemExit(guarded("emulator", lambda: _main(argv)))


def _main(argv: list[str] | None) -> None:
    args = _parser().parse_args(argv)
    if args.command == "run":
        raise SystemExit(_run(args))
    if args.command == "campaign":
        try:
            from emulator.campaign.command import main as campaign_main

            raise SystemExit(campaign_main(args))
        except ModuleNotFoundError as exc:
            if exc.name not in CAMPAIGN_EXTRA:
                raise
            print(
                f"emulator campaign: {exc.name} is not installed: "
                "pip install 'coopland[campaign]' (the vehicle install leaves it out)",
                file=sys.stderr,
            )
            raise SystemExit(EXIT_BAD_INPUT) from None
    if args.command == "bench":
        from emulator.bench.command import main as bench_main

        raise SystemExit(bench_main(args))
    if args.command == "vehicle":
        from emulator.vehicle_command import main as vehicle_main

        raise SystemExit(vehicle_main(args))


if __name__ == "__main__":
    main()
