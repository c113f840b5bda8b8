"""The installed coopland version: ``--version`` of all three commands (one place, not three).

Here because every package may import ``rover_link`` (README, Layout) and
this imports nothing of the project.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version


def coopland_version() -> str:
    """The version pip installed (``pyproject.toml``), or a note that it is not installed."""
    try:
        return version("coopland")
    except PackageNotFoundError:  # run from a checkout that was never pip-installed
        return "unknown (not installed with pip)"


def version_text(prog: str) -> str:
    """What ``PROG --version`` prints."""
    return f"{prog} (coopland) {coopland_version()}"
