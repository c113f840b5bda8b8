"""The rover-link table (``[link]`` on the rover, ``[rover_link]`` on a UAV) and its keys.

One table means the same on both ends; what differs is the role. The rover
signs (``key_file``: its ``rover.key``) and knows each UAV's key
(``uav_key_dir``: ``uav-<id>.key`` for every id of ``[queue] uav_ids``, and
``uav-<id>.next.key`` too while that key is being rotated). A UAV MACs with
its own key (``key_file``: ``uav-<id>.key``) and trusts the rover's public
key(s) (``rover_public_key_files``: one, or two during a rotation).

Keys written into the config (``key_hex``, ``uav_keys_hex``,
``rover_public_key_hex``) are accepted only on a link that cannot leave the
machine (UDP on loopback, ``loop://`` serial, python-can ``virtual``): the
emulator and the tests. In the field the keys are files, checked by
``key_files`` (permissions, size, not a published key).

Bounds: ``max_age_s`` is at most 2 s (a flag older than that says nothing
about the rover now); a UAV's ``max_age_s`` must not exceed it either way.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from rover_link.codec import MAX_UAV_ID
from rover_link.config_table import Address, ConfigTable, parse_address
from rover_link.freshness_counter import CounterFileError, read_counter_file
from rover_link.key_files import (
    KeyFileError,
    parse_key_hex,
    read_public_key,
    read_secret_key,
    signing_key,
    uav_key_name,
)
from rover_link.link_security import ROVER_ID, LinkKeys
from rover_link.transports.can_transport import CanSettings
from rover_link.transports.serial_radio import SerialSettings
from rover_link.transports.udp_radio import UdpSettings

LINK_TRANSPORTS = ("can", "udp", "serial")
MAX_LINK_AGE_S = 2.0
MAX_TRUSTED_ROVER_KEYS = 2
_COMMON = ("transport", "max_age_s", "counter_file", "key_file", "key_hex")
_ROVER_KEYS = ("uav_key_dir", "uav_keys_hex")
_UAV_KEYS = ("rover_public_key_files", "rover_public_key_hex")
_TRANSPORT_KEYS = {
    "can": ("interface", "channel", "bitrate"),
    "udp": ("bind", "peers", "allow_broadcast"),
    "serial": ("port", "baud"),
}


@dataclass(frozen=True)
class LinkSettings:
    transport: str
    max_age_s: float
    settings: CanSettings | UdpSettings | SerialSettings


def config_path(table: ConfigTable, name: str, config_dir: Path) -> Path | None:
    """An optional path (relative to the config's folder); its directory may not exist yet at
    check time: systemd creates StateDirectory= and RuntimeDirectory= only when it starts."""
    if name not in table.data:
        table.used.add(name)
        return None
    text = table.text(name, None)
    if not text:
        return None
    return Path(text) if Path(text).is_absolute() else config_dir / text


def counter_file(table: ConfigTable, config_dir: Path) -> Path | None:
    path = config_path(table, "counter_file", config_dir)
    if path is not None:
        try:
            read_counter_file(path)
        except CounterFileError as exc:
            table.errors.append(f"{table.path}: key '{table.key('counter_file')}': {exc}")
    return path


def _is_local_host(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def is_local(transport: str, table: ConfigTable) -> bool:
    """Can nothing this link sends leave the machine? (Where inline keys are allowed.)"""
    data = table.data
    if transport == "can":
        return data.get("interface") == "virtual"
    if transport == "serial":
        port = data.get("port")
        return isinstance(port, str) and port.startswith("loop://")
    peers = data.get("peers", [])
    hosts = [data.get("bind"), *(peers if isinstance(peers, list) else [peers])]
    addresses = [parse_address(h) for h in hosts]
    return all(a is not None and _is_local_host(a[0]) for a in addresses)


class _KeyReader:
    """Reads the keys of one link table, recording every problem against its key."""

    def __init__(self, t: ConfigTable, config_dir: Path, transport: str) -> None:
        self.t = t
        self.config_dir = config_dir
        self.local = is_local(transport, t)

    def _inline(self, name: str) -> bool:
        if name not in self.t.data:
            return False
        if not self.local:
            self.t.error(
                name,
                "key files in the field (inline keys only on a loopback, loop:// or virtual link)",
            )
        return True

    def secret(self, file_key: str, hex_key: str, what: str) -> bytes | None:
        has_file, has_hex = file_key in self.t.data, hex_key in self.t.data
        self.t.used.update((file_key, hex_key))
        if has_file == has_hex:
            self.t.error(file_key, f'exactly one of "{file_key}" or "{hex_key}" ({what})')
            return None
        if self._inline(hex_key):
            return self._parse_hex(hex_key, self.t.data[hex_key])
        path = config_path(self.t, file_key, self.config_dir)
        return None if path is None else self._file(file_key, path, read_secret_key)

    def _parse_hex(self, name: str, value: Any) -> bytes | None:
        if not isinstance(value, str):
            self.t.error(name, "a key as a string of 64 hex digits", value)
            return None
        try:
            return parse_key_hex(value, f"key '{self.t.key(name)}'")
        except KeyFileError as exc:
            self.t.errors.append(f"{self.t.path}: {exc}")
            return None

    def _file(self, name: str, path: Path, reader: Any) -> Any:
        try:
            return reader(path)
        except KeyFileError as exc:
            self.t.errors.append(f"{self.t.path}: key '{self.t.key(name)}': {exc}")
            return None
        except ValueError as exc:  # not a valid Ed25519 point
            self.t.errors.append(f"{self.t.path}: key '{self.t.key(name)}': {path}: {exc}")
            return None

    def uav_keys(self, uav_ids: tuple[int, ...]) -> dict[int, tuple[bytes, ...]]:
        has_dir, has_hex = "uav_key_dir" in self.t.data, "uav_keys_hex" in self.t.data
        self.t.used.update(_ROVER_KEYS)
        if has_dir == has_hex:
            self.t.error("uav_key_dir", 'exactly one of "uav_key_dir" or "uav_keys_hex"')
            return {}
        if self._inline("uav_keys_hex"):
            return self._uav_keys_inline(uav_ids)
        folder = config_path(self.t, "uav_key_dir", self.config_dir)
        keys: dict[int, tuple[bytes, ...]] = {}
        for uav in uav_ids if folder is not None else ():
            assert folder is not None
            current = self._file("uav_key_dir", folder / uav_key_name(uav), read_secret_key)
            found = [current] if current is not None else []
            upcoming = folder / uav_key_name(uav, next_key=True)
            if upcoming.exists():
                nxt = self._file("uav_key_dir", upcoming, read_secret_key)
                found += [nxt] if nxt is not None else []
            if found:
                keys[uav] = tuple(found)
        return keys

    def _uav_keys_inline(self, uav_ids: tuple[int, ...]) -> dict[int, tuple[bytes, ...]]:
        value = self.t.data["uav_keys_hex"]
        expected = 'a table of UAV id -> key, e.g. { "1" = "<64 hex digits>" }'
        if not isinstance(value, dict):
            self.t.error("uav_keys_hex", expected, value)
            return {}
        keys: dict[int, tuple[bytes, ...]] = {}
        for name, text in value.items():
            if not name.isdigit() or int(name) not in uav_ids:
                self.t.error("uav_keys_hex", f"ids of [queue] uav_ids {list(uav_ids)}", name)
                continue
            key = self._parse_hex("uav_keys_hex", text)
            if key is not None:
                keys[int(name)] = (key,)
        for uav in uav_ids:
            if uav not in keys:
                self.t.error("uav_keys_hex", f"a key for every UAV of [queue]: none for {uav}")
        return keys

    def public_keys(
        self, files_key: str = _UAV_KEYS[0], hex_key: str = _UAV_KEYS[1]
    ) -> tuple[Ed25519PublicKey, ...]:
        has_files, has_hex = files_key in self.t.data, hex_key in self.t.data
        self.t.used.update((files_key, hex_key))
        if has_files == has_hex:
            self.t.error(files_key, f'exactly one of "{files_key}" or "{hex_key}"')
            return ()
        name = hex_key if has_hex else files_key
        value = self.t.data[name]
        values = [value] if isinstance(value, str) else value
        if (
            not isinstance(values, list)
            or not 1 <= len(values) <= MAX_TRUSTED_ROVER_KEYS
            or not all(isinstance(v, str) and v for v in values)
        ):
            what = "file names" if has_files else "keys of 64 hex digits"
            self.t.error(name, f"1 or {MAX_TRUSTED_ROVER_KEYS} {what} (two while rotating)", value)
            return ()
        keys: list[Ed25519PublicKey] = []
        for text in values:
            if has_hex and self._inline(name):
                raw = self._parse_hex(name, text)
                key = None if raw is None else Ed25519PublicKey.from_public_bytes(raw)
            else:
                path = Path(text) if Path(text).is_absolute() else self.config_dir / text
                key = self._file(name, path, read_public_key)
            if key is not None:
                keys.append(key)
        return tuple(keys)


def link_keys(
    t: ConfigTable, config_dir: Path, transport: str, own_id: int, uav_ids: tuple[int, ...]
) -> LinkKeys:
    """The keys this end holds, by its role (``own_id`` 0: the rover)."""
    reader = _KeyReader(t, config_dir, transport)
    if own_id == ROVER_ID:
        seed = reader.secret("key_file", "key_hex", "the rover's signing key, rover.key")
        return LinkKeys(
            own_id=ROVER_ID,
            signing_key=None if seed is None else signing_key(seed),
            uav_keys=reader.uav_keys(uav_ids),
        )
    own = reader.secret("key_file", "key_hex", f"this UAV's key, uav-{own_id}.key")
    return LinkKeys(
        own_id=own_id,
        rover_public_keys=reader.public_keys(),
        uav_keys={} if own is None else {own_id: (own,)},
    )


def feed_public_keys(t: ConfigTable, config_dir: Path) -> tuple[Ed25519PublicKey, ...]:
    """The emulator's rover-state feed: its signer's public key (``public_key_file`` or,
    on loopback, ``public_key_hex``)."""
    return _KeyReader(t, config_dir, "udp").public_keys("public_key_file", "public_key_hex")


def link_settings(
    t: ConfigTable, config_dir: Path, own_id: int, uav_ids: tuple[int, ...] = ()
) -> LinkSettings:
    """The link table of the rover (``own_id`` 0, its ``uav_ids``) or of UAV ``own_id``."""
    transport = t.text("transport", None, LINK_TRANSPORTS)
    max_age_s = t.number("max_age_s", 0.5, 0.0, low_open=True, high=MAX_LINK_AGE_S)
    counter = counter_file(t, config_dir)
    keys = link_keys(t, config_dir, transport, own_id, uav_ids) if transport else LinkKeys(own_id)
    settings: CanSettings | UdpSettings | SerialSettings
    if transport == "can":
        settings = CanSettings(
            keys=keys,
            interface=t.text("interface", "socketcan"),
            channel=t.text("channel", "can0"),
            bitrate=t.integer("bitrate", 500_000, 10_000, 1_000_000),
            counter_file=counter,
        )
    elif transport == "serial":
        settings = SerialSettings(
            port=t.text("port", None),
            baud=t.integer("baud", 57_600, 1_200, 4_000_000),
            keys=keys,
            counter_file=counter,
        )
    else:
        settings = UdpSettings(
            bind=t.address("bind") or ("", 0),
            peers=_peers(t),
            keys=keys,
            allow_broadcast=t.flag("allow_broadcast", False),
            counter_file=counter,
        )
    role_keys = _ROVER_KEYS if own_id == ROVER_ID else _UAV_KEYS
    others = [k for keys_ in _TRANSPORT_KEYS.values() for k in keys_]
    t.close((*_COMMON, *role_keys, *(others if not transport else ())))
    return LinkSettings(transport=transport, max_age_s=max_age_s, settings=settings)


def _peers(t: ConfigTable) -> tuple[Address, ...]:
    value = t.get("peers", True)
    if value is None:
        return ()
    peers = [parse_address(v) for v in value] if isinstance(value, list) else [None]
    if not peers or len(peers) > MAX_UAV_ID or any(p is None or p[1] == 0 for p in peers):
        t.error("peers", 'a non-empty list of "host:port" addresses', value)
        return ()
    return tuple(p for p in peers if p is not None)
