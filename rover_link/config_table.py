"""One way to read the services' TOML: typed reads that collect every problem, one line each.

Each problem names the file, the dotted key and what was expected
(``rover.toml: key 'link.bind': expected "host:port", got 'localhost'``), so
``check-config`` in systemd's ExecStartPre shows an operator everything to
fix at once. The rover daemon's config and the companion's share it, so both
services speak one dialect. Reading is bounded: a file larger than
``MAX_CONFIG_BYTES`` is refused unread, and TOML nested past Python's
recursion limit (5,000 brackets) is one line, not a traceback.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

Address = tuple[str, int]
MAX_CONFIG_BYTES = 1 << 20
FILE_KEY = "<file>"


class ConfigError(ValueError):
    """The config was refused; ``errors`` holds one line per problem."""

    def __init__(self, errors: list[str]) -> None:
        self.errors = errors
        super().__init__("\n".join(errors))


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

    def get(self, name: str, required: bool) -> Any:
        self.used.add(name)
        if name not in self.data and required:
            self.error(name, "this key (it is required)")
        return self.data.get(name)

    def table(self, name: str, required: bool = True) -> ConfigTable:
        value = self.get(name, required)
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
        value = self.get(name, default is None)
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
        value = self.get(name, default is None)
        if value is None:
            return -1 if default is None else default
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            self.error(name, f"an integer in {low}..{high}", value)
            return -1
        return value

    def optional_integer(self, name: str, low: int, high: int) -> int | None:
        return self.integer(name, None, low, high) if name in self.data else None

    def text(self, name: str, default: str | None, choices: tuple[str, ...] | None = None) -> str:
        value = self.get(name, default is None)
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
        value = self.get(name, False)
        if value is None:
            return default
        if not isinstance(value, bool):
            self.error(name, "true or false", value)
            return default
        return value

    def numbers(
        self, name: str, length: int | None, magnitude: float = 1e5
    ) -> tuple[float, ...] | None:
        """A list of numbers, each within ±``magnitude`` (``length`` of them if given)."""
        value = self.get(name, False)
        if value is None:
            return None
        ok = isinstance(value, list) and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
        ok = ok and all(abs(v) <= magnitude for v in value)
        if not ok or (length is not None and len(value) != length):
            count = f"{length} numbers" if length else "numbers"
            self.error(name, f"a list of {count} within ±{magnitude:g}", value)
            return None
        return tuple(float(v) for v in value)

    def address(self, name: str, required: bool = True) -> Address | None:
        value = self.get(name, required)
        if value is None:
            return None
        parsed = parse_address(value)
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


def parse_address(value: Any) -> Address | None:
    if not isinstance(value, str) or ":" not in value:
        return None
    host, _, port = value.rpartition(":")
    host = host.strip("[]")
    if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        return None
    return (host, int(port))


class TooLargeError(OSError):
    """A file far larger than any config or scenario: not read (``/dev/zero``, a disk image)."""


def read_bounded(path: str | Path, limit: int = MAX_CONFIG_BYTES) -> bytes:
    """The file's bytes, read to at most ``limit``; TooLargeError beyond (never read whole)."""
    with Path(path).open("rb") as handle:
        raw = handle.read(limit + 1)
    if len(raw) > limit:
        raise TooLargeError(f"larger than {limit} bytes")
    return raw


def read_toml(path: str | Path) -> dict[str, Any]:
    """A service config file's TOML; ConfigError naming the file if it cannot be read."""
    source = str(path)
    try:
        raw = read_bounded(path)
    except FileNotFoundError:
        raise ConfigError([f"{source}: no such file"]) from None
    except OSError as exc:
        raise ConfigError([f"{source}: cannot read: {exc.strerror or exc}"]) from None
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError([f"{source}: not UTF-8 text: {exc.reason} at byte {exc.start}"]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError([f"{source}: not valid TOML: {exc}"]) from None
    except RecursionError:
        raise ConfigError([f"{source}: not valid TOML: nested too deeply"]) from None
