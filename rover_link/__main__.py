"""``python -m rover_link`` / ``rover-link``: the rover daemon and its config check (SPEC §5.2).

``rover-link daemon --config FILE.toml`` is the systemd service;
``rover-link check-config --config FILE.toml`` validates the file and exits
(0 good, 2 bad, every problem named by key), which the unit runs as
ExecStartPre so a bad edit is reported before anything opens.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from rover_link.command_guard import guarded
from rover_link.daemon import main as daemon_main


def main(argv: Sequence[str] | None = None) -> int:
    """The exit status; the console script passes it to ``sys.exit``."""
    return guarded("rover-link", lambda: daemon_main(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
