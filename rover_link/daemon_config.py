"""The rover daemon's TOML config, validated once at the edge into typed settings.

Every problem is reported, not only the first, each as one line naming the
file, the dotted key and what was expected (``rover.toml: key 'link.bind':
expected "host:port", got 'localhost'``), so ``check-config`` in systemd's
ExecStartPre shows an operator everything to fix at once. Nothing past this
module reads the file, the environment or the key file.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rover_link.codec import MAX_QUEUE_IDS, MAX_UAV_ID
from rover_link.landing_policy import SafetyThresholds
from rover_link.transports.can_transport import CanSettings
from rover_link.transports.radio_framing import MIN_KEY_BYTES
from rover_link.transports.serial_radio import SerialSettings
from rover_link.transports.udp_radio import Address, UdpSettings

FILE_KEY = "<file>"
ROVER_SOURCES = ("mavlink", "udp-state")
LINK_TRANSPORTS = ("can", "udp", "serial")
LANDING_POLICIES = ("always", "straight-only")
ROVER_SENDER_ID = 0
MAX_SOCKET_PATH = 107


class ConfigError(ValueError):
    """The config was refused; ``errors`` holds one line per problem."""

    def __init__(self, errors: list[str]) -> None:
        self.errors = errors
        super().__init__("\n".join(errors))


@dataclass(frozen=True)
class MavlinkSourceSettings:
    url: str
    baud: int
    system_id: int | None
    pad_offset_m: tuple[float, float, float]
    accel_tau_s: float


@dataclass(frozen=True)
class UdpStateSourceSettings:
    link: UdpSettings


@dataclass(frozen=True)
class RoverSettings:
    source: str
    max_age_s: float
    mavlink: MavlinkSourceSettings | None = None
    udp_state: UdpStateSourceSettings | None = None


@dataclass(frozen=True)
class QueueSettings:
    uav_ids: tuple[int, ...]
    landing_timeout_s: float
    state_file: Path | None = None
    """Where the schedule survives a restart (the unit's StateDirectory); None: not kept."""


@dataclass(frozen=True)
class ControlSettings:
    """``[control]``: the operator's local socket (``rover-link engage``); None: no socket."""

    socket: Path | None = None


@dataclass(frozen=True)
class LinkSettings:
    transport: str
    max_age_s: float
    settings: CanSettings | UdpSettings | SerialSettings


@dataclass(frozen=True)
class DaemonConfig:
    rover: RoverSettings
    landing: SafetyThresholds
    queue: QueueSettings
    link: LinkSettings
    rate_hz: float
    source_path: str
    control: ControlSettings = ControlSettings()


class ConfigTable:
    """One TOML table: typed reads that record errors instead of raising, and unknown keys."""

    def __init__(self, data: Mapping[str, Any], prefix: str, errors: list[str], path: str) -> None:
        self.data = data
        self.prefix = prefix
        self.errors = errors
        self.path = path
        self.used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, expected: str, got: Any = None) -> None:
        tail = f"expected {expected}" if got is None else f"expected {expected}, got {_brief(got)}"
        self.errors.append(f"{self.path}: key '{self.key(name)}': {tail}")

    def _get(self, name: str, required: bool) -> Any:
        self.used.add(name)
        if name not in self.data and required:
            self.error(name, "this key (it is required)")
        return self.data.get(name)

    def table(self, name: str, required: bool = True) -> ConfigTable:
        value = self._get(name, required)
        if value is not None and not isinstance(value, dict):
            self.error(name, "a table", value)
            value = None
        return ConfigTable(value or {}, self.key(name), self.errors, self.path)

    def number(
        self,
        name: str,
        default: float | None,
        low: float | None = None,
        low_open: bool = False,
        high: float | None = None,
    ) -> float:
        value = self._get(name, default is None)
        if value is None:
            return math.nan if default is None else default
        numeric = isinstance(value, int | float) and not isinstance(value, bool)
        if not numeric or not math.isfinite(value):
            self.error(name, "a finite number", value)
            return math.nan
        if low is not None and (value <= low if low_open else value < low):
            self.error(name, f"a number {'>' if low_open else '>='} {low}", value)
        if high is not None and value > high:
            self.error(name, f"a number <= {high}", value)
        return float(value)

    def integer(self, name: str, default: int | None, low: int, high: int) -> int:
        value = self._get(name, default is None)
        if value is None:
            return -1 if default is None else default
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            self.error(name, f"an integer in {low}..{high}", value)
            return -1
        return value

    def optional_integer(self, name: str, low: int, high: int) -> int | None:
        return self.integer(name, None, low, high) if name in self.data else None

    def text(self, name: str, default: str | None, choices: tuple[str, ...] | None = None) -> str:
        value = self._get(name, default is None)
        if value is None:
            return "" if default is None else default
        if not isinstance(value, str) or not value:
            self.error(name, "a non-empty string", value)
            return ""
        if choices is not None and value not in choices:
            self.error(name, "one of " + ", ".join(f'"{c}"' for c in choices), value)
            return ""
        return value

    def flag(self, name: str, default: bool) -> bool:
        value = self._get(name, False)
        if value is None:
            return default
        if not isinstance(value, bool):
            self.error(name, "true or false", value)
            return default
        return value

    def numbers(self, name: str, length: int | None) -> tuple[float, ...] | None:
        value = self._get(name, False)
        if value is None:
            return None
        ok = isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
        if not ok or (length is not None and len(value) != length):
            what = f"a list of {length} numbers" if length else "a list of numbers"
            self.error(name, what, value)
            return None
        return tuple(float(v) for v in value)

    def address(self, name: str, required: bool = True) -> Address | None:
        value = self._get(name, required)
        if value is None:
            return None
        parsed = _parse_address(value)
        if parsed is None:
            self.error(name, '"host:port" with a port in 1..65535 (0 only to bind)', value)
        return parsed

    def close(self, known: tuple[str, ...] = ()) -> None:
        """Refuse keys nobody read: a misspelt key must not silently fall back to a default.

        The keys the table takes are those read from it plus ``known`` (keys of
        other variants, e.g. another transport's), so the message lists them all.
        """
        takes = sorted(self.used | set(known))
        listed = ", ".join(takes) if takes else "none: this table takes no keys"
        for name in sorted(set(self.data) - set(takes)):
            self.error(name, f"no such key (known: {listed})", self.data[name])


def _brief(value: Any) -> str:
    """A value as the one-line message shows it: a table or a long list is not printed whole."""
    if isinstance(value, dict):
        return "a table"
    try:
        text = repr(value)
    except RecursionError:  # an array nested thousands deep
        text = "a deeply nested array"
    return text if len(text) <= 60 else text[:57] + "..."


def _parse_address(value: Any) -> Address | None:
    if not isinstance(value, str) or ":" not in value:
        return None
    host, _, port = value.rpartition(":")
    host = host.strip("[]")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        return None
    return (host, int(port))


def _key(table: ConfigTable, config_dir: Path) -> bytes:
    """The pre-shared radio key from ``key_hex`` or ``key_file`` (hex text), exactly one."""
    has_hex, has_file = "key_hex" in table.data, "key_file" in table.data
    if has_hex == has_file:
        table.error("key_hex", 'exactly one of "key_hex" or "key_file" for a radio link')
        table.used.update(("key_hex", "key_file"))
        return b""
    name = "key_hex" if has_hex else "key_file"
    text = table.text(name, None)
    if not text:
        return b""
    if has_file:
        path = Path(text) if Path(text).is_absolute() else config_dir / text
        try:
            text = path.read_text().strip()
        except OSError as exc:
            table.error(name, "a readable file holding the key as hex", f"{path}: {exc.strerror}")
            return b""
    try:
        key = bytes.fromhex(text)
    except ValueError:
        table.error(name, "the key as hexadecimal digits", "not hex")
        return b""
    if len(key) < MIN_KEY_BYTES:
        table.error(name, f"a key of at least {MIN_KEY_BYTES} bytes", f"{len(key)} bytes")
    return key


def _state_path(table: ConfigTable, name: str, config_dir: Path) -> Path | None:
    """An optional path the service writes (its directory may not exist yet at check time:
    systemd creates StateDirectory= and RuntimeDirectory= only when it starts the unit)."""
    if name not in table.data:
        table.used.add(name)
        return None
    text = table.text(name, None)
    if not text:
        return None
    return Path(text) if Path(text).is_absolute() else config_dir / text


def _counter_file(table: ConfigTable, config_dir: Path) -> Path | None:
    return _state_path(table, "counter_file", config_dir)


_LINK_KEYS = {
    "can": ("interface", "channel", "bitrate"),
    "udp": ("bind", "peers", "allow_broadcast", "key_hex", "key_file", "counter_file"),
    "serial": ("port", "baud", "key_hex", "key_file", "counter_file"),
}


def link_settings(t: ConfigTable, config_dir: Path) -> LinkSettings:
    transport = t.text("transport", None, LINK_TRANSPORTS)
    max_age_s = t.number("max_age_s", 0.5, 0.0, low_open=True)
    sender_id = t.integer("sender_id", ROVER_SENDER_ID, 0, MAX_UAV_ID)
    settings: CanSettings | UdpSettings | SerialSettings
    if transport == "can":
        settings = CanSettings(
            interface=t.text("interface", "socketcan"),
            channel=t.text("channel", "can0"),
            bitrate=t.integer("bitrate", 500_000, 10_000, 1_000_000),
        )
    elif transport == "serial":
        settings = SerialSettings(
            port=t.text("port", None),
            baud=t.integer("baud", 57_600, 1_200, 4_000_000),
            key=_key(t, config_dir),
            sender_id=sender_id,
            counter_file=_counter_file(t, config_dir),
        )
    else:
        settings = UdpSettings(
            bind=t.address("bind") or ("", 0),
            peers=_peers(t),
            key=_key(t, config_dir),
            sender_id=sender_id,
            allow_broadcast=t.flag("allow_broadcast", False),
            counter_file=_counter_file(t, config_dir),
        )
    t.close(("transport", "max_age_s", "sender_id", *_LINK_KEYS.get(transport, ())))
    return LinkSettings(transport=transport, max_age_s=max_age_s, settings=settings)


def _peers(t: ConfigTable) -> tuple[Address, ...]:
    value = t._get("peers", True)
    if value is None:
        return ()
    peers = [_parse_address(v) for v in value] if isinstance(value, list) else [None]
    if not peers or any(p is None or p[1] == 0 for p in peers):
        t.error("peers", 'a non-empty list of "host:port" addresses', value)
        return ()
    return tuple(p for p in peers if p is not None)


def _rover(t: ConfigTable, link_key: bytes, config_dir: Path) -> RoverSettings:
    source = t.text("source", None, ROVER_SOURCES)
    max_age_s = t.number("max_age_s", 0.5, 0.0, low_open=True)
    if source == "mavlink":
        offset = t.numbers("pad_offset_m", 3) or (0.0, 0.0, 0.0)
        mavlink = MavlinkSourceSettings(
            url=t.text("mavlink_url", None),
            baud=t.integer("mavlink_baud", 57_600, 1_200, 4_000_000),
            system_id=t.optional_integer("system_id", 1, 255),
            pad_offset_m=(offset[0], offset[1], offset[2]),
            accel_tau_s=t.number("accel_tau_s", 0.3, 0.0),
        )
        t.close(
            (
                "source",
                "max_age_s",
                "mavlink_url",
                "mavlink_baud",
                "system_id",
                "pad_offset_m",
                "accel_tau_s",
            )
        )
        return RoverSettings(source=source, max_age_s=max_age_s, mavlink=mavlink)
    if source == "udp-state":
        # The emulator seals rover states like any radio packet; by default with the link's key.
        own_key = "key_hex" in t.data or "key_file" in t.data
        key = link_key if link_key and not own_key else _key(t, config_dir)
        udp = UdpSettings(
            bind=t.address("bind") or ("", 0),
            peers=(),
            key=key,
            sender_id=ROVER_SENDER_ID,
        )
        t.close(("source", "max_age_s", "bind", "key_hex", "key_file"))
        udp_state = UdpStateSourceSettings(udp)
        return RoverSettings(source=source, max_age_s=max_age_s, udp_state=udp_state)
    t.close(("source", "max_age_s"))
    return RoverSettings(source=source, max_age_s=max_age_s)


def _landing(t: ConfigTable) -> SafetyThresholds:
    defaults = SafetyThresholds()
    headings = t.numbers("headings_deg", None)
    thresholds = SafetyThresholds(
        policy=t.text("policy", defaults.policy, LANDING_POLICIES),
        max_yaw_rate_dps=t.number("max_yaw_rate_dps", defaults.max_yaw_rate_dps, 0.0),
        max_accel_mps2=t.number("max_accel_mps2", defaults.max_accel_mps2, 0.0),
        settle_s=t.number("settle_s", defaults.settle_s, 0.0),
        headings_deg=headings,
        heading_tolerance_deg=t.number(
            "heading_tolerance_deg", defaults.heading_tolerance_deg, 0.0, high=180.0
        ),
    )
    t.close(())
    return thresholds


def _queue(t: ConfigTable, config_dir: Path) -> QueueSettings:
    value = t._get("uav_ids", True)
    ids: tuple[int, ...] = ()
    if value is not None:
        ok = (
            isinstance(value, list)
            and 0 < len(value) <= MAX_QUEUE_IDS
            and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
            and all(1 <= v <= MAX_UAV_ID for v in value)
            and len(set(value)) == len(value)
        )
        if ok:
            ids = tuple(value)
        else:
            t.error("uav_ids", f"1 to {MAX_QUEUE_IDS} distinct UAV ids in 1..{MAX_UAV_ID}", value)
    timeout = t.number("landing_timeout_s", None, 0.0, low_open=True)
    state_file = _state_path(t, "state_file", config_dir)
    t.close(())
    return QueueSettings(uav_ids=ids, landing_timeout_s=timeout, state_file=state_file)


def parse_config(data: Mapping[str, Any], source: str, config_dir: Path) -> DaemonConfig:
    """Validate parsed TOML; raises ConfigError with every problem found."""
    errors: list[str] = []
    top = ConfigTable(data, "", errors, source)
    link = link_settings(top.table("link"), config_dir)
    link_key = link.settings.key if isinstance(link.settings, UdpSettings | SerialSettings) else b""
    rover = _rover(top.table("rover"), link_key, config_dir)
    landing = _landing(top.table("landing", required=False))
    queue = _queue(top.table("queue"), config_dir)
    broadcast = top.table("broadcast", required=False)
    rate_hz = broadcast.number("rate_hz", 10.0, 0.0, low_open=True, high=100.0)
    broadcast.close(())
    control_table = top.table("control", required=False)
    control = ControlSettings(socket=_state_path(control_table, "socket", config_dir))
    control_table.close(())
    if control.socket is not None and len(str(control.socket).encode()) > MAX_SOCKET_PATH:
        control_table.error("socket", f"a path of at most {MAX_SOCKET_PATH} bytes (AF_UNIX)")
    top.close(())
    if (
        link.transport == "udp"
        and rover.udp_state is not None
        and isinstance(link.settings, UdpSettings)
        and rover.udp_state.link.bind == link.settings.bind
        and link.settings.bind[1] != 0  # port 0: the kernel picks two different ports
    ):
        top.error("rover.bind", "an address other than link.bind", f"{link.settings.bind}")
    if errors:
        raise ConfigError(errors)
    return DaemonConfig(rover, landing, queue, link, rate_hz, source, control)


def read_toml(path: str | Path) -> dict[str, Any]:
    """A service config file's TOML; ConfigError naming the file if it cannot be read."""
    source = str(path)
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError([f"{source}: no such file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError([f"{source}: cannot read: {exc}"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{source}: not valid TOML: {exc}"]) from None


def load_config(path: str | Path) -> DaemonConfig:
    """Read and validate a config file; raises ConfigError naming the file and the keys."""
    return parse_config(read_toml(path), str(path), Path(path).resolve().parent)


def check_config(path: str | Path) -> list[str]:
    """Every problem in the config file, one line each; empty when it is good."""
    try:
        load_config(path)
    except ConfigError as exc:
        return exc.errors
    return []
