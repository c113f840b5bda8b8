"""The link's key files: made by ``rover-link keygen``, refused when they cannot be trusted.

Every device has its own key (``link_security`` says why and what each
signs). On disk each key is one line of 64 hexadecimal digits (32 bytes):

* ``rover.key``: the rover's Ed25519 private key (its seed); on the rover only.
* ``rover.pub``: its public key; on every UAV.
* ``uav-<id>.key``: the key UAV ``id`` shares with the rover; on that UAV and the rover.

A secret key file is refused (check-config exits 2, naming the file) when it
is readable or writable by group or others (it must be 0600 or 0400, owned
by the service's user), when it is not a regular file of exactly one key
(``/dev/zero`` or a 2 GB file is not read whole: at most 130 bytes are), or
when it holds a key published in this repository (the examples' and the
tests'): a published key authenticates nothing. A public key file may be
world-readable but not writable by group or others (whoever could replace it
could make the UAVs obey their own signatures).
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
from collections.abc import Iterable
from pathlib import Path

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey
from cryptography.hazmat.primitives.serialization import Encoding, PublicFormat

KEY_BYTES = 32
KEY_HEX_DIGITS = 2 * KEY_BYTES
MAX_KEY_FILE_BYTES = KEY_HEX_DIGITS + 2  # the digits and a line end (\n or \r\n)
SECRET_MODE = 0o600
PUBLIC_MODE = 0o644
ROVER_KEY = "rover.key"
ROVER_PUB = "rover.pub"
NEXT = ".next"
"""Inserted before the suffix for the key that replaces the current one (rotation)."""

PUBLISHED_KEY_DIGESTS = frozenset(
    {
        # SHA-256 of every key that appears in this repository (examples, tests, docs);
        # tests/test_link_keys.py fails if one is added without being listed here.
        "4773d12e2371bb935b9a0f5439b4a1c3ad3f2414b86980f8418d1cfabdfadfef",  # 00112233..eeff
        "e76604b23bcf585db509e04e004493783d40ca603611f2e566d22bf62bf983a1",  # its public key
        "9a2db2e23f1504cd056606553ac049c5e718e8f9ce9233876df1a7a1821af885",  # ab * 32
        "3340df54cb41c460f52c2ee61132f47e75459cb674577ae972767f953dad2227",  # its public key
    }
)


class KeyFileError(ValueError):
    """A key file that must not be used; the message names the file and says why."""


def key_digest(key: bytes) -> str:
    return hashlib.sha256(key).hexdigest()


def is_published(key: bytes) -> bool:
    return key_digest(key) in PUBLISHED_KEY_DIGESTS


def parse_key_hex(text: str, where: str) -> bytes:
    """32 bytes from 64 hex digits; KeyFileError naming ``where`` otherwise."""
    text = text.strip()
    if len(text) != KEY_HEX_DIGITS:
        digits = KEY_HEX_DIGITS
        raise KeyFileError(f"{where}: expected a key of {digits} hex digits, got {len(text)}")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise KeyFileError(f"{where}: expected a key of {KEY_HEX_DIGITS} hex digits") from None


def _read(path: Path, secret: bool) -> bytes:
    try:
        info = os.stat(path)
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the key file: {exc.strerror}") from None
    if not stat.S_ISREG(info.st_mode):
        raise KeyFileError(f"{path}: not a regular file")
    mode = stat.S_IMODE(info.st_mode)
    if secret and mode & 0o077:
        raise KeyFileError(
            f"{path}: readable by group or others (mode {mode:04o}); chmod 600 it, owned by the "
            "service's user"
        )
    if not secret and mode & 0o022:
        raise KeyFileError(f"{path}: writable by group or others (mode {mode:04o}); chmod 644 it")
    if info.st_size > MAX_KEY_FILE_BYTES:
        raise KeyFileError(f"{path}: {info.st_size} bytes; a key file is one line of 64 hex digits")
    try:
        with path.open("rb") as handle:
            raw = handle.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the key file: {exc.strerror}") from None
    if len(raw) > MAX_KEY_FILE_BYTES:
        raise KeyFileError(f"{path}: longer than one key")
    key = parse_key_hex(raw.decode("ascii", errors="replace"), str(path))
    if is_published(key):
        raise KeyFileError(
            f"{path}: a key published in the coopland repository; make your own with "
            "'rover-link keygen'"
        )
    return key


def read_secret_key(path: Path) -> bytes:
    return _read(path, secret=True)


def read_public_key(path: Path) -> Ed25519PublicKey:
    return Ed25519PublicKey.from_public_bytes(_read(path, secret=False))


def signing_key(seed: bytes) -> Ed25519PrivateKey:
    return Ed25519PrivateKey.from_private_bytes(seed)


def public_bytes(key: Ed25519PrivateKey) -> bytes:
    return key.public_key().public_bytes(Encoding.Raw, PublicFormat.Raw)


def uav_key_name(uav_id: int, next_key: bool = False) -> str:
    return f"uav-{uav_id}{NEXT if next_key else ''}.key"


def _write(path: Path, key: bytes, mode: int, owner: tuple[int, int] | None) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    try:
        os.fchmod(fd, mode)  # whatever the umask
        if owner is not None:
            os.fchown(fd, *owner)
        os.write(fd, (key.hex() + "\n").encode())
        os.fsync(fd)
    finally:
        os.close(fd)


def generate(
    directory: Path,
    rover: bool,
    uav_ids: Iterable[int],
    next_keys: bool = False,
    owner: tuple[int, int] | None = None,
) -> list[Path]:
    """New random keys in ``directory``; never overwrites one (FileExistsError names it).

    ``next_keys`` writes ``rover.next.key`` etc. for a rotation; ``owner`` (uid, gid)
    is who the service runs as (install.sh: the coopland user).
    """
    suffix = NEXT if next_keys else ""
    planned: list[tuple[Path, bytes, int]] = []
    if rover:
        seed = secrets.token_bytes(KEY_BYTES)
        public = public_bytes(signing_key(seed))
        planned.append((directory / f"rover{suffix}.key", seed, SECRET_MODE))
        planned.append((directory / f"rover{suffix}.pub", public, PUBLIC_MODE))
    for uav in uav_ids:
        key = secrets.token_bytes(KEY_BYTES)
        planned.append((directory / uav_key_name(uav, next_keys), key, SECRET_MODE))
    for path, _, _ in planned:
        if path.exists():
            raise FileExistsError(f"{path}: exists; keys are never overwritten")
    directory.mkdir(mode=0o750, parents=True, exist_ok=True)
    for path, key, mode in planned:
        _write(path, key, mode, owner)
    return [path for path, _, _ in planned]
