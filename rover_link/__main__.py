"""``python -m rover_link``: the rover daemon (SPEC §5.2)."""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="rover-link", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("daemon", help="run the rover daemon (not in this build yet)")
    args = parser.parse_args(argv)
    if args.command == "daemon":
        parser.exit(2, "rover-link: the daemon is not available in this build yet\n")


if __name__ == "__main__":
    main()
