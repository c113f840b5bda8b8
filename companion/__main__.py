"""``python -m companion``: the on-vehicle app's commands (SPEC §5.2)."""

from __future__ import annotations

import argparse


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="companion", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="the on-vehicle service: fly offboard through MAVSDK")
    run.add_argument("--config", required=True, help="the service's TOML config")
    run.add_argument("--stats-json", help="write setpoint counts and latency here on exit")
    run.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING"))
    check = sub.add_parser("check-config", help="validate a service config; exit 2 if bad")
    check.add_argument("--config", required=True, help="the service's TOML config")
    from companion.flight_log.replay import add_replay_arguments

    replay = sub.add_parser(
        "replay",
        help="feed a flight log's inputs through the pipeline; exit 0 identical, 1 not, 2 bad log",
    )
    add_replay_arguments(replay)
    from companion.flight_log.ulog_to_mcap import add_ulog_arguments

    ulog = sub.add_parser(
        "ulog",
        help="convert a PX4 ULog (.ulg) to MCAP beside a flight log (ground tool: coopland[ulog])",
    )
    add_ulog_arguments(ulog)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    if args.command == "run":
        from companion.service.main import run

        raise SystemExit(run(args.config, args.stats_json, args.log_level))
    elif args.command == "check-config":
        from companion.service.main import check_config

        raise SystemExit(check_config(args.config))
    elif args.command == "replay":
        from companion.flight_log.replay import run_replay

        raise SystemExit(run_replay(args))
    elif args.command == "ulog":
        from companion.flight_log.ulog_to_mcap import run_ulog

        raise SystemExit(run_ulog(args))


if __name__ == "__main__":
    main()
