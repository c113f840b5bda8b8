"""What ships to the vehicles imports neither the emulator nor the analysis stack (SPEC §2).

``companion`` and ``rover_link`` are what a UAV's and the rover's Pi run;
``emulator`` (and the campaign and plotting stack it brings: pandas, dask,
statsmodels, matplotlib, scikit-image; and the optional live view and ULog
tools) is for laptops and CI. Two checks, because each
misses what the other sees: every ``import`` statement in the two packages,
function-level ones included, read from the source; and the services' real
entry points run in a fresh interpreter, whose loaded modules are listed.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VEHICLE_PACKAGES = ("companion", "rover_link")
NOT_ON_A_VEHICLE = (
    "emulator",
    "pandas",
    "dask",
    "distributed",
    "statsmodels",
    "matplotlib",
    "skimage",  # the emulator's field photographs: not in a vehicle install
    "foxglove",  # the live view's SDK: the `live` extra, off on a vehicle unless installed
    "pyulog",  # the ground tool's ULog reader: the `ulog` extra
)

# A fresh interpreter runs the command's own main() (as the console script does), then
# imports what `run` / `daemon` build at start-up, and prints the top-level modules loaded.
_PROBE = """
import atexit, importlib, json, sys
def report():
    print(json.dumps(sorted({name.split(".")[0] for name in sys.modules})), file=sys.stderr)
atexit.register(report)
for name in sys.argv[2:]:
    importlib.import_module(name)
module, _, args = sys.argv[1].partition(" ")
sys.argv = [module, *args.split()]
main = importlib.import_module(module + ".__main__").main
sys.exit(main())
"""


def _imported_modules(tree: ast.AST) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", VEHICLE_PACKAGES)
def test_no_vehicle_module_imports_the_emulator(package: str) -> None:
    offenders = []
    for path in sorted((REPO / package).rglob("*.py")):
        for name in _imported_modules(ast.parse(path.read_text(), str(path))):
            if name.split(".")[0] == "emulator":
                offenders.append(f"{path.relative_to(REPO)}: import {name}")
    assert not offenders, offenders


def test_the_import_scan_sees_function_level_imports() -> None:
    tree = ast.parse("def f():\n    from emulator.fast_runner import run_fast\n")
    assert "emulator.fast_runner" in _imported_modules(tree)


def _loaded_by(command: str, *also_import: str) -> set[str]:
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, command, *also_import],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return set(json.loads(done.stderr.strip().splitlines()[-1]))


def test_companion_service_loads_no_emulator_and_no_analysis_stack() -> None:
    config = REPO / "companion/examples/companion-emulator.toml"
    loaded = _loaded_by(
        f"companion check-config --config {config}",
        "companion.service.main",  # what `companion run` starts with
        "companion.estimation.estimator_factory",
        "companion.sensing.camera_source",
        "mavsdk",
    )
    assert {"companion", "cv2", "mavsdk", "filterpy", "scipy"} <= loaded  # the probe saw them
    assert not loaded & set(NOT_ON_A_VEHICLE), sorted(loaded & set(NOT_ON_A_VEHICLE))


def test_rover_daemon_loads_no_emulator_and_no_analysis_stack() -> None:
    config = REPO / "rover_link/examples/rover-emulator.toml"
    loaded = _loaded_by(
        f"rover_link check-config --config {config}",
        "rover_link.daemon",
        "rover_link.rover_sources",
        "pymavlink.mavutil",
    )
    assert {"rover_link", "cantools", "can"} <= loaded
    assert not loaded & set(NOT_ON_A_VEHICLE), sorted(loaded & set(NOT_ON_A_VEHICLE))
