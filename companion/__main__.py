"""``python -m companion`` / ``companion``: the on-vehicle app's commands.

The help texts are written for a terminal (plain text, exit codes spelled
out); what they promise is tested in tests/test_cli_help.py.
"""

from __future__ import annotations

import argparse

from rover_link.version import version_text

_DESCRIPTION = """\
coopland's companion, on each UAV next to PX4: the flight service (run), its
config check (check-config) and the flight-log replay (replay).
"""

_RUN_DESCRIPTION = """\
The on-vehicle service: reads the camera and the rover link, estimates the
rover, and streams attitude setpoints to PX4 through MAVSDK. It starts
disengaged and never arms or engages by itself (see README, Safety).

It runs until SIGTERM / SIGINT, idle between engagements and after a
mission, a hand-over or a safe action (each is one log line).

exit status:
  0  stopped (SIGTERM / SIGINT)
  1  the autopilot, the rover link or the camera could not be opened
     (nothing was commanded)
  2  the config does not validate (every wrong key is named on stderr)
"""

_CHECK_DESCRIPTION = """\
Validate a service config and exit; opens nothing (no autopilot, camera or
radio), so it is safe to run next to a flying service.

exit status: 0 the config is good, 2 it is not (every wrong key is named on
stderr)
"""

_REPLAY_DESCRIPTION = """\
Feed a flight log's recorded inputs through the same pipeline and compare
the setpoints it makes with the recorded ones.

exit status: 0 identical, 1 different (or no setpoint to compare),
2 the log cannot be read or replayed
"""


def _parser() -> argparse.ArgumentParser:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="companion", description=_DESCRIPTION, formatter_class=raw
    )
    parser.add_argument("--version", action="version", version=version_text("companion"))
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = sub.add_parser(
        "run",
        help="the on-vehicle service: idle until engaged, then fly offboard through MAVSDK "
        "(exit 0 stopped, 1 a link would not open, 2 bad config)",
        description=_RUN_DESCRIPTION,
        formatter_class=raw,
    )
    run.add_argument("--config", required=True, metavar="FILE.toml", help="the service's config")
    run.add_argument(
        "--stats-json", metavar="OUT.json", help="write setpoint counts and latency here on exit"
    )
    run.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING"),
        help="least severe level written to stderr (the journal) (default INFO)",
    )
    check = sub.add_parser(
        "check-config",
        help="validate a service config; exit 0 good, 2 bad",
        description=_CHECK_DESCRIPTION,
        formatter_class=raw,
    )
    check.add_argument("--config", required=True, metavar="FILE.toml", help="the service's config")
    from companion.flight_log.replay import add_replay_arguments

    replay = sub.add_parser(
        "replay",
        help="feed a flight log's inputs through the pipeline; exit 0 identical, 1 not, 2 bad log",
        description=_REPLAY_DESCRIPTION,
        formatter_class=raw,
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
    from rover_link.command_guard import guarded

    raise SystemExit(guarded("companion", lambda: _main(argv)))


def _main(argv: list[str] | None) -> None:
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
