"""Every command answers any file with exit 0, 1 or 2 and one line: never a traceback (issue 13).

Run in process (each command's ``main``, as the console scripts call it), so
the seven commands times the nasty files cost a second, not a minute of
interpreter start-ups. ``tests/test_fuzz_inputs.py`` fuzzes the readers
behind them; this holds the commands' own edges (argument to file to exit).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.__main__ import main as companion_main
from emulator.__main__ import main as emulator_main
from rover_link.__main__ import main as rover_link_main

NASTY = {
    "empty": b"",
    "binary": bytes(range(256)) * 4,
    "not utf-8": b'name = "\xff\xfe"\n',
    "deep": b"a = " + b"[" * 5000 + b"]" * 5000 + b"\n",
    "wrong shapes": b"uav = 5\nrover = 3\nlink = []\nvehicle = 'x'\n[mission]\nuav_id = 1e9\n",
    "huge number": b"seed = 1" + b"0" * 400 + b"\n",
}
DEVICES = {"a directory": None, "/dev/zero": Path("/dev/zero"), "missing": Path("/nonexistent/x")}


def _commands(path: str) -> dict[str, tuple]:
    return {
        "emulator run": (emulator_main, ["run", path]),
        "emulator campaign": (emulator_main, ["campaign", path, "--out", "/nonexistent/out"]),
        "companion run": (companion_main, ["run", "--config", path]),
        "companion check-config": (companion_main, ["check-config", "--config", path]),
        "companion replay": (companion_main, ["replay", path]),
        "rover-link daemon": (rover_link_main, ["daemon", "--config", path]),
        "rover-link check-config": (rover_link_main, ["check-config", "--config", path]),
    }


def _run(main, argv) -> int:
    try:
        status = main(argv)
    except SystemExit as done:
        status = done.code
    return status


@pytest.mark.parametrize("kind", [*NASTY, *DEVICES])
def test_every_command_refuses_a_bad_file_in_one_line(tmp_path, capsys, kind):
    if kind in NASTY:
        path = tmp_path / "input.toml"
        path.write_bytes(NASTY[kind])
    else:
        path = DEVICES[kind] or tmp_path
    for name, (main, argv) in _commands(str(path)).items():
        status = _run(main, argv)
        captured = capsys.readouterr()
        said = (captured.err + captured.out).strip()
        assert status in (0, 1, 2), f"{name} on {kind}: exit {status}"
        assert status != 0, f"{name} accepted {kind}"
        assert "Traceback" not in said and "internal error" not in said, f"{name}: {said}"
        assert said and len(said.splitlines()[-1]) < 400, f"{name} on {kind}: {said!r}"
