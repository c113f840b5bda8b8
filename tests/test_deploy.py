"""deploy/: the units verify, and install.sh installs twice and uninstalls without a trace.

Everything happens in a staged root in tmp_path (``--root``), seeded like a
Debian system: accounts with dialout and video, and the host's
/usr/lib/systemd/system, which ``systemd-analyze verify --root`` needs to
resolve the units' dependencies. The venv is built for real; pip installs
coopland alone (``--no-deps``: the dependency set never comes from the
network) from a copy of the checkout, so the in-tree build leaves nothing in
the working tree.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DEPLOY = REPO / "deploy"
UNITS = ("coopland-companion.service", "coopland-rover.service")
HOST_UNITS = Path("/usr/lib/systemd/system")
TOOLS = ("systemd-analyze", "systemd-sysusers", "systemctl", "useradd", "userdel", "groupdel")

needs_root_and_systemd = pytest.mark.skipif(
    os.geteuid() != 0 or any(shutil.which(t) is None for t in TOOLS) or not HOST_UNITS.is_dir(),
    reason="install.sh needs root and systemd's tools (.ci/run installs them)",
)

ACCOUNTS = {
    "passwd": "root:x:0:0:root:/root:/bin/bash\n",
    "group": "root:x:0:\ndialout:x:20:\nvideo:x:44:\n",
    "shadow": "root:*:19000:0:99999:7:::\n",
    "gshadow": "root:*::\ndialout:*::\nvideo:*::\n",
}


def _base_python() -> str:
    """The interpreter the venv is built from (a venv's own python would nest venvs)."""
    return getattr(sys, "_base_executable", sys.executable)


def _snapshot(root: Path) -> dict[str, tuple[int, str]]:
    """Every path under ``root`` with its mode and content hash (symlinks: their target)."""
    entries: dict[str, tuple[int, str]] = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        if path.is_symlink():
            entries[rel] = (0, os.readlink(path))
        elif path.is_dir():
            entries[rel] = (path.stat().st_mode, "dir")
        else:
            entries[rel] = (path.stat().st_mode, hashlib.sha256(path.read_bytes()).hexdigest())
    return entries


@pytest.fixture
def staged_root(tmp_path: Path) -> Path:
    root = tmp_path / "root"
    (root / "etc").mkdir(parents=True)
    for name, text in ACCOUNTS.items():
        (root / "etc" / name).write_text(text)
    (root / "etc" / "shadow").chmod(0o640)
    (root / "etc" / "gshadow").chmod(0o640)
    shutil.copytree(HOST_UNITS, root / "usr/lib/systemd/system", symlinks=True)
    return root


@pytest.fixture
def checkout_copy(tmp_path: Path) -> Path:
    ignore = shutil.ignore_patterns(
        ".git", ".venv*", "build", "*.egg-info", "__pycache__", ".*_cache", "*.pyc"
    )
    copy = tmp_path / "src"
    shutil.copytree(REPO, copy, ignore=ignore)
    return copy


def _install(source: Path, root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    command = ["bash", str(source / "deploy" / "install.sh"), "--root", str(root), *args]
    # The staged venv holds coopland alone (--no-deps); what install.sh runs with it
    # (rover-link keygen) finds its dependencies in this interpreter's site-packages.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(site.getsitepackages())}
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=240, check=False, env=env
    )
    assert result.returncode == 0, f"{command}\n{result.stdout}\n{result.stderr}"
    return result


def _verify(root: Path, *units: str) -> subprocess.CompletedProcess[str]:
    paths = [f"/etc/systemd/system/{unit}" for unit in units]
    return subprocess.run(
        ["systemd-analyze", "verify", f"--root={root}", *paths],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@needs_root_and_systemd
def test_install_twice_verify_then_uninstall_leaves_nothing_behind(
    staged_root: Path, checkout_copy: Path
) -> None:
    before = _snapshot(staged_root)
    install = ("--role", "rover", "--python", _base_python(), "--pip-args", "--no-deps")
    _install(checkout_copy, staged_root, *install)
    first = _snapshot(staged_root)
    venv_cfg = staged_root / "opt/coopland/venv/pyvenv.cfg"
    assert "include-system-site-packages = false" in venv_cfg.read_text()
    # Again (with apt's packages visible, as for picamera2): updates in place, changes nothing
    # outside the venv.
    _install(checkout_copy, staged_root, *install, "--system-site-packages")
    assert "include-system-site-packages = true" in venv_cfg.read_text()
    second = _snapshot(staged_root)
    venv_files = "opt/coopland/venv/"
    assert {k: v for k, v in first.items() if not k.startswith(venv_files)} == {
        k: v for k, v in second.items() if not k.startswith(venv_files)
    }

    etc = staged_root / "etc"
    assert "coopland:x:" in (etc / "passwd").read_text()
    group = (etc / "group").read_text()
    assert "dialout:x:20:coopland" in group and "video:x:44:coopland" in group
    wants = etc / "systemd/system/multi-user.target.wants"
    assert (wants / "coopland-rover.service").is_symlink()
    assert not (wants / "coopland-companion.service").exists(), "--role rover enables the rover"
    assert (etc / "systemd/network/80-coopland-can0.network").is_file()
    wait_online = "network-online.target.wants/systemd-networkd-wait-online.service"
    assert (wants / "systemd-networkd.service").is_symlink(), "networkd brings can0 up"
    assert not (etc / "systemd/system" / wait_online).exists(), (
        "networkd's wait-online would stall the boot next to NetworkManager"
    )
    for tool in ("rover-link", "companion"):
        assert os.access(staged_root / "opt/coopland/venv/bin" / tool, os.X_OK)
    keys = etc / "coopland/keys"
    assert {k.name for k in keys.iterdir()} == {"rover.key", "rover.pub", "uav-1.key", "uav-2.key"}
    assert all(k.stat().st_mode & 0o777 == 0o600 for k in keys.glob("*.key"))
    assert (keys / "rover.pub").stat().st_mode & 0o777 == 0o644
    uid = next(
        line.split(":")[2]
        for line in (etc / "passwd").read_text().splitlines()
        if line.startswith("coopland:")
    )
    assert all(k.stat().st_uid == int(uid) for k in keys.iterdir()), "the service reads them"
    # The examples come from the installed packages (package data), not from the checkout.
    shipped = [*(REPO / "companion/examples").glob("*.toml")]
    shipped += [*(REPO / "rover_link/examples").glob("*.toml")]
    assert {p.name for p in (etc / "coopland/examples").glob("*.toml")} == {p.name for p in shipped}
    assert (etc / "coopland/companion.toml").read_text() == (
        REPO / "companion/examples/companion-px4-serial.toml"
    ).read_text()

    verify = _verify(staged_root, *UNITS)
    assert verify.returncode == 0 and not verify.stderr.strip(), verify.stderr

    # The live config made from the field example validates as installed, key and all.
    check = subprocess.run(
        [
            sys.executable,
            "-m",
            "rover_link",
            "check-config",
            "--config",
            str(etc / "coopland/rover.toml"),
        ],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert check.returncode == 0, check.stderr

    _install(checkout_copy, staged_root, "--uninstall")
    after = _snapshot(staged_root)
    assert after == before, {
        "left behind": sorted(set(after) - set(before)),
        "removed": sorted(set(before) - set(after)),
        "changed": sorted(k for k in set(after) & set(before) if after[k] != before[k]),
    }


@needs_root_and_systemd
def test_verify_catches_a_unit_whose_executable_is_missing(staged_root: Path) -> None:
    unit_dir = staged_root / "etc/systemd/system"
    unit_dir.mkdir(parents=True)
    shutil.copy(DEPLOY / "systemd" / "coopland-rover.service", unit_dir)
    verify = _verify(staged_root, "coopland-rover.service")
    assert verify.returncode != 0
    assert "/opt/coopland/venv/bin/rover-link" in verify.stderr


def test_units_run_as_the_sandboxed_service_user_with_health_watchdog() -> None:
    for unit in UNITS:
        text = (DEPLOY / "systemd" / unit).read_text()
        for directive in (
            "Type=notify",
            "WatchdogSec=",
            "Restart=on-failure",
            "RestartPreventExitStatus=2",
            "User=coopland",
            "NoNewPrivileges=yes",
            "ProtectSystem=strict",
            "DevicePolicy=closed",
            "ExecStartPre=/opt/coopland/venv/bin/",
        ):
            assert f"\n{directive}" in text, f"{unit}: {directive}"
    rover = (DEPLOY / "systemd" / "coopland-rover.service").read_text()
    assert "check-config --config /etc/coopland/rover.toml" in rover
    assert "rover-link daemon --config /etc/coopland/rover.toml" in rover
    companion = (DEPLOY / "systemd" / "coopland-companion.service").read_text()
    assert "companion run --config /etc/coopland/companion.toml" in companion


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="needs systemd-analyze")
def test_systemd_rates_both_units_exposure_at_most_2() -> None:
    """Issue 13's bound: systemd's own rating of the sandbox, not our reading of the directives."""
    for unit in UNITS:
        rated = subprocess.run(
            ["systemd-analyze", "security", "--offline=yes", str(DEPLOY / "systemd" / unit)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        match = re.search(r"Overall exposure level for \S+: ([0-9.]+)", rated.stdout)
        assert match, f"{unit}: {rated.stdout[-300:]}{rated.stderr[-300:]}"
        assert float(match.group(1)) <= 2.0, f"{unit}: exposure {match.group(1)}"


def test_can0_bitrate_matches_the_can_example() -> None:
    network = (DEPLOY / "network" / "80-coopland-can0.network").read_text()
    assert "BitRate=500K" in network
    assert "bitrate = 500000" in (REPO / "rover_link" / "examples" / "rover-can.toml").read_text()


def _unsupported_python() -> str | None:
    """A real interpreter outside 3.11-3.13 on this machine (pyenv keeps old ones), if any."""
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv")) / "versions"
    for path in sorted(pyenv.glob("3.*/bin/python3")):
        version = path.parent.parent.name.split(".")
        if len(version) >= 2 and version[1].isdigit() and not 11 <= int(version[1]) <= 13:
            return str(path)
    return None


@needs_root_and_systemd
@pytest.mark.skipif(_unsupported_python() is None, reason="no Python outside 3.11-3.13 here")
def test_install_refuses_a_python_outside_3_11_to_3_13_and_writes_nothing(staged_root: Path):
    before = _snapshot(staged_root)
    python = _unsupported_python()
    command = ["bash", str(DEPLOY / "install.sh"), "--root", str(staged_root), "--python", python]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert "not 3.11-3.13" in result.stderr
    assert _snapshot(staged_root) == before
