"""Key files: made by `rover-link keygen`, refused (exit 2, naming the file) when untrustworthy.

Also holds the list of published keys complete: every key written in this
repository (examples, docs, tests) must be one check-config refuses in a file.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from rover_link.key_files import (
    KeyFileError,
    generate,
    is_published,
    public_bytes,
    read_public_key,
    read_secret_key,
    signing_key,
)

REPO = Path(__file__).resolve().parents[1]
KEY_LINE = re.compile(r"key[_a-z]*\s*=\s*.*?\"([0-9a-fA-F]{64})\"|\"([0-9a-fA-F]{64})\"\s*[,}]")


def test_keygen_makes_each_key_once_private_and_never_overwrites(tmp_path):
    made = generate(tmp_path / "keys", rover=True, uav_ids=[1, 2])
    names = sorted(p.name for p in made)
    assert names == ["rover.key", "rover.pub", "uav-1.key", "uav-2.key"]
    for path in made:
        mode = path.stat().st_mode & 0o777
        assert mode == (0o644 if path.suffix == ".pub" else 0o600)
    seed = read_secret_key(tmp_path / "keys/rover.key")
    public = read_public_key(tmp_path / "keys/rover.pub")
    assert public_bytes(signing_key(seed)) == public.public_bytes_raw()
    with pytest.raises(FileExistsError, match=r"uav-2\.key: exists"):
        generate(tmp_path / "keys", rover=False, uav_ids=[2])
    rotated = generate(tmp_path / "keys", rover=True, uav_ids=[2], next_keys=True)
    assert sorted(p.name for p in rotated) == ["rover.next.key", "rover.next.pub", "uav-2.next.key"]


@pytest.mark.parametrize(
    ("content", "mode", "why"),
    [
        ("ab" * 32 + "\n", 0o600, "published in the coopland repository"),
        (None, 0o640, "readable by group or others (mode 0640)"),
        (None, 0o604, "readable by group or others"),
        ("ab" * 16 + "\n", 0o600, "expected a key of 64 hex digits, got 32"),
        ("zz" * 32 + "\n", 0o600, "expected a key of 64 hex digits"),
        ("ab" * 40 + "\n", 0o600, "81 bytes; a key file is one line"),
    ],
)
def test_an_untrustworthy_key_file_is_refused_naming_it(tmp_path, content, mode, why):
    path = tmp_path / "uav-1.key"
    if content is None:
        generate(tmp_path, rover=False, uav_ids=[1])
    else:
        path.write_text(content)
    os.chmod(path, mode)
    with pytest.raises(KeyFileError) as caught:
        read_secret_key(path)
    assert str(caught.value).startswith(f"{path}: ") and why in str(caught.value)


def test_a_device_or_a_directory_is_no_key_file(tmp_path):
    for path in (Path("/dev/zero"), tmp_path):
        with pytest.raises(KeyFileError, match="not a regular file"):
            read_secret_key(path)


def test_a_public_key_others_could_replace_is_refused(tmp_path):
    generate(tmp_path, rover=True, uav_ids=[])
    os.chmod(tmp_path / "rover.pub", 0o666)
    with pytest.raises(KeyFileError, match="writable by group or others"):
        read_public_key(tmp_path / "rover.pub")


def test_check_config_refuses_a_field_config_with_a_world_readable_key(tmp_path):
    config = tmp_path / "rover.toml"
    config.write_text((REPO / "rover_link/examples/rover-field.toml").read_text())
    generate(tmp_path / "keys", rover=True, uav_ids=[1, 2])
    os.chmod(tmp_path / "keys/uav-2.key", 0o644)
    result = subprocess.run(
        [sys.executable, "-m", "rover_link", "check-config", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2
    assert f"{tmp_path / 'keys/uav-2.key'}: readable by group or others" in result.stderr
    assert "Traceback" not in result.stderr


def _written_keys() -> set[str]:
    """Every 64-hex-digit key the repository writes down (configs, docs, tests)."""
    found: set[str] = set()
    roots = ["companion/examples", "rover_link/examples", "docs", "tests", "README.md", "deploy"]
    for root in roots:
        base = REPO / root
        files = [base] if base.is_file() else [p for p in base.rglob("*") if p.is_file()]
        for path in files:
            if path.suffix not in (".toml", ".md", ".py", ".sh", ".conf"):
                continue
            for match in KEY_LINE.finditer(path.read_text(errors="replace")):
                found.add((match.group(1) or match.group(2)).lower())
    return found


def test_every_key_written_in_the_repository_is_refused_as_published():
    keys = _written_keys()
    assert "00112233445566778899aabbccddeeff" * 2 in keys  # the examples' key was found
    unlisted = sorted(k for k in keys if not is_published(bytes.fromhex(k)))
    assert unlisted == [], "add their SHA-256 to key_files.PUBLISHED_KEY_DIGESTS"
