"""The three commands as a person meets them: --version, help texts, exit codes, the run plot.

Help is read from the real parsers (every subcommand's ``--help`` text);
``--version`` through the installed console scripts, which is what a user
types on a vehicle.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure

from companion.__main__ import _parser as companion_parser
from emulator.__main__ import _parser as emulator_parser
from emulator.__main__ import main as emulator_main
from emulator.run_plot import _shade_safe, safe_legend
from rover_link.daemon import build_parser as rover_parser

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _helps(parser: argparse.ArgumentParser, name: str) -> dict[str, str]:
    """``{"companion run": <its --help>, ...}`` for the parser and every subcommand."""
    texts = {name: parser.format_help()}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                texts[f"{name} {sub_name}"] = sub.format_help()
    return texts


ALL_HELP = {
    **_helps(companion_parser(), "companion"),
    **_helps(rover_parser(), "rover-link"),
    **_helps(emulator_parser(), "emulator"),
}


@pytest.mark.parametrize("command", ["companion", "rover-link", "emulator"])
def test_each_console_command_prints_the_installed_version(command: str) -> None:
    done = subprocess.run(
        [str(BIN / command), "--version"], capture_output=True, text=True, timeout=60, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"{command} (coopland) {version('coopland')}"


@pytest.mark.parametrize("command", sorted(ALL_HELP))
def test_help_is_plain_text_and_cites_nothing_outside_the_repository(command: str) -> None:
    text = ALL_HELP[command]
    assert "`" not in text, "reStructuredText backticks in --help"
    assert "SPEC" not in text and "§" not in text, "SPEC is not shipped with the package"
    for path in re.findall(r"\b((?:docs|scenarios|campaigns)/[\w./-]*)", text):
        assert (REPO / path).exists(), f"--help of {command} names {path}, which is not there"


def test_every_option_and_argument_has_help() -> None:
    for command, parser in (
        ("companion", companion_parser()),
        ("rover-link", rover_parser()),
        ("emulator", emulator_parser()),
    ):
        parsers = {command: parser}
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                parsers.update({f"{command} {n}": p for n, p in action.choices.items()})
        for name, sub in parsers.items():
            for action in sub._actions:
                if isinstance(action, argparse._SubParsersAction) or action.help == "==SUPPRESS==":
                    continue
                assert action.help, f"{name}: {action.option_strings or action.dest} has no help"


@pytest.mark.parametrize(
    ("command", "codes"),
    [
        ("companion run", ("0", "1", "2")),
        ("emulator run", ("0", "1", "2")),
        ("emulator campaign", ("0", "1", "2")),
        ("companion check-config", ("0", "2")),
    ],
)
def test_exit_codes_are_in_the_help(command: str, codes: tuple[str, ...]) -> None:
    text = ALL_HELP[command]
    assert "exit status" in text
    for code in codes:
        assert re.search(rf"\b{code}\b", text.split("exit status", 1)[1]), (command, code)


def test_mode_help_says_what_fast_and_hil_are() -> None:
    text = " ".join(ALL_HELP["emulator run"].split())
    assert "fast (default)" in text and "hil:" in text and "MAVSDK" in text


def test_a_run_whose_log_cannot_be_written_exits_2_not_0(capsys) -> None:
    scenario = REPO / "scenarios" / "paper-6a-straight-1mps.toml"
    with pytest.raises(SystemExit) as done:
        emulator_main(["run", str(scenario), "--estimator", "truth", "--log", "/proc/x.mcap"])
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert "/proc/x.mcap: the run was not recorded" in err and "exit status 2" in err


@pytest.mark.parametrize(
    ("safe", "shaded_fraction", "legend_end"),
    [
        (np.ones(50, bool), 1.0, "the whole run"),
        (np.r_[np.zeros(25, bool), np.ones(25, bool)], 0.5, "landing is safe"),
        (np.zeros(50, bool), 0.0, "never in this run"),
    ],
)
def test_the_run_plot_shades_exactly_where_the_rover_said_safe(
    safe: np.ndarray, shaded_fraction: float, legend_end: str
) -> None:
    t = np.linspace(0.0, 49.0, 50)
    ax = Figure().add_subplot()
    _shade_safe(ax, t, safe)
    spans = [
        path.get_extents()
        for collection in ax.collections
        if isinstance(collection, PolyCollection)
        for path in collection.get_paths()
    ]
    covered = sum(box.x1 - box.x0 for box in spans) / (t[-1] - t[0])
    assert covered == pytest.approx(shaded_fraction, abs=0.03)
    assert safe_legend(safe).endswith(legend_end)
