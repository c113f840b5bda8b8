"""Reading TOML values and tables so that every refusal is one line naming the file and the key.

Kept apart from the scenario's schema (``emulator.scenario_loader``) because
none of it knows what a scenario is: the ``[realism]`` table
(``emulator.realism.loader``) reads through the same ``Table``, so its errors
name the file and the dotted key like every other key's, and a reader of the
schema sees only which keys exist and what each accepts.
"""

from __future__ import annotations

import datetime
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import MISSING, dataclass, fields
from typing import Any, TypeVar

FILE_KEY = "<file>"
"""The key of an error about the file as a whole (missing, unreadable, not TOML)."""

REQUIRED: Any = object()
"""Default marking a key that must be present."""

_T = TypeVar("_T")
_Pair = tuple[float, float]


class ScenarioError(ValueError):
    """A scenario refused at the edge; the CLI prints ``str()`` and exits with status 2.

    ``path`` is the file (or the ``source`` given to ``parse_scenario``), ``key``
    the dotted key ("rover.path.amplitude_m", "uav[1].offset_m", or ``FILE_KEY``),
    ``expected`` what would have been accepted and ``got`` what was found.
    """

    def __init__(self, path: str, key: str, expected: str, got: str | None = None) -> None:
        self.path = path
        self.key = key
        self.expected = expected
        self.got = got
        super().__init__(_one_line(path, key, expected, got))

    def __reduce__(self) -> tuple[type[ScenarioError], tuple[str, str, str, str | None]]:
        # Campaign workers send errors across processes; keep the fields intact.
        return type(self), (self.path, self.key, self.expected, self.got)


def _one_line(path: str, key: str, expected: str, got: str | None) -> str:
    where = [path] if key in ("", FILE_KEY) else [path, f"key '{key}'"]
    tail = f"expected {expected}" if got is None else f"expected {expected}, got {got}"
    return ": ".join([*where, tail])


# --- values -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Range:
    """An interval of accepted numbers that can also say itself in the error message."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x: float) -> bool:
        if not math.isfinite(x):
            return False
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    def describe(self, noun: str) -> str:
        has_lo, has_hi = math.isfinite(self.lo), math.isfinite(self.hi)
        if has_lo and has_hi:
            left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
            return f"{noun} in {left}{self.lo:g}, {self.hi:g}{right}"
        if has_lo:
            return f"{noun} {'>' if self.lo_open else '>='} {self.lo:g}"
        if has_hi:
            return f"{noun} {'<' if self.hi_open else '<='} {self.hi:g}"
        return noun


ANY = Range()
AT_LEAST_0 = Range(lo=0.0)
ABOVE_0 = Range(lo=0.0, lo_open=True)

_TYPE_NAMES: dict[type, str] = {
    bool: "a boolean",
    str: "a string",
    list: "an array",
    datetime.datetime: "a date-time",
    datetime.date: "a date",
    datetime.time: "a time",
}


def show(value: Any) -> str:
    """Quote what the file held, briefly, so the user can find it."""
    if isinstance(value, Mapping):
        return "a table"
    text = json.dumps(value, default=str)
    if len(text) > 60:
        text = text[:57] + "..."
    kind = _TYPE_NAMES.get(type(value))
    return f"{text} ({kind})" if kind else text


def _as_number(value: Any, key: str, source: str, rng: Range) -> float:
    """Ints count as floats (TOML writes ``2`` for 2.0); booleans do not."""
    if isinstance(value, bool) or not isinstance(value, int | float) or float(value) not in rng:
        raise ScenarioError(source, key, rng.describe("a number"), show(value))
    return float(value)


def _as_integer(value: Any, key: str, source: str, rng: Range) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value not in rng:
        raise ScenarioError(source, key, rng.describe("an integer"), show(value))
    return value


def _as_numbers(
    value: Any, key: str, source: str, ranges: Sequence[Range], min_count: int = 0
) -> tuple[float, ...]:
    """An array of numbers; a fixed length when ``ranges`` lists one range per element."""
    fixed = len(ranges) > 1
    expected = _numbers_expected(ranges, min_count)
    if (
        not isinstance(value, list)
        or len(value) < min_count
        or (fixed and len(value) != len(ranges))
    ):
        raise ScenarioError(source, key, expected, show(value))
    per_item = ranges if fixed else [ranges[0]] * len(value)
    return tuple(
        _as_number(v, f"{key}[{i}]", source, r)
        for i, (v, r) in enumerate(zip(value, per_item, strict=True))
    )


def _numbers_expected(ranges: Sequence[Range], min_count: int) -> str:
    if len(ranges) > 1:
        return f"an array of {len(ranges)} numbers"
    return f"an array of at least {min_count} number{'' if min_count == 1 else 's'}"


def _pairs_expected(min_count: int) -> str:
    return f"an array of at least {min_count} [a, b] pair{'' if min_count == 1 else 's'}"


def _as_pairs(value: Any, key: str, source: str, min_count: int) -> tuple[_Pair, ...]:
    """An array of ``[a, b]`` number pairs: path points, speed-profile knots."""
    if not isinstance(value, list) or len(value) < min_count:
        raise ScenarioError(source, key, _pairs_expected(min_count), show(value))
    pairs = (_as_numbers(v, f"{key}[{i}]", source, (ANY, ANY)) for i, v in enumerate(value))
    return tuple((a, b) for a, b in pairs)


# --- tables -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Table:
    """One TOML table and its dotted place in the file, so every error can name the key."""

    data: Mapping[str, Any]
    where: str
    source: str

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def error(self, name: str, expected: str, got: str | None) -> ScenarioError:
        return ScenarioError(self.source, self.key(name), expected, got)

    def allow_only(self, allowed: Sequence[str]) -> None:
        for name in self.data:
            if name not in allowed:
                raise self.error(name, f"one of the keys {', '.join(allowed)}", "an unknown key")

    def _absent(self, name: str, default: Any, expected: str) -> Any:
        if default is REQUIRED:
            raise self.error(name, expected, "nothing (the key is required)")
        return default

    def table(self, name: str, *, required: bool = False, expected: str = "a table") -> Table:
        if name not in self.data:
            # An absent optional table reads as empty, so every key takes its default.
            return Table(
                self._absent(name, REQUIRED if required else {}, expected),
                self.key(name),
                self.source,
            )
        value = self.data[name]
        if not isinstance(value, Mapping):
            raise self.error(name, expected, show(value))
        return Table(value, self.key(name), self.source)

    def number(self, name: str, default: Any, rng: Range = ANY) -> Any:
        if name not in self.data:
            return self._absent(name, default, rng.describe("a number"))
        return _as_number(self.data[name], self.key(name), self.source, rng)

    def integer(self, name: str, default: Any, rng: Range = ANY) -> Any:
        if name not in self.data:
            return self._absent(name, default, rng.describe("an integer"))
        return _as_integer(self.data[name], self.key(name), self.source, rng)

    def numbers(self, name: str, default: Any, ranges: Sequence[Range], min_count: int = 0) -> Any:
        if name not in self.data:
            return self._absent(name, default, _numbers_expected(ranges, min_count))
        return _as_numbers(self.data[name], self.key(name), self.source, ranges, min_count)

    def pairs(self, name: str, default: Any, min_count: int) -> Any:
        if name not in self.data:
            return self._absent(name, default, _pairs_expected(min_count))
        return _as_pairs(self.data[name], self.key(name), self.source, min_count)

    def text(self, name: str, default: Any, *, non_empty: bool = False) -> Any:
        expected = "a non-empty string" if non_empty else "a string"
        if name not in self.data:
            return self._absent(name, default, expected)
        value = self.data[name]
        if not isinstance(value, str) or (non_empty and not value.strip()):
            raise self.error(name, expected, show(value))
        return value

    def choice(self, name: str, default: Any, options: Sequence[str]) -> Any:
        expected = "one of " + ", ".join(f'"{o}"' for o in options)
        if name not in self.data:
            return self._absent(name, default, expected)
        value = self.data[name]
        if not isinstance(value, str) or value not in options:
            raise self.error(name, expected, show(value))
        return value

    def flag(self, name: str, default: Any) -> Any:
        if name not in self.data:
            return self._absent(name, default, "true or false")
        value = self.data[name]
        if not isinstance(value, bool):
            raise self.error(name, "true or false", show(value))
        return value


def bounded_count(t: Table, name: str, values: Any, most: int, each: Range | None = None) -> Any:
    """``values`` (a tuple, or a default) with at most ``most`` entries, pairs within ``each``."""
    if isinstance(values, tuple) and len(values) > most:
        raise t.error(name, f"at most {most} entries", f"{len(values)}")
    if each is not None and isinstance(values, tuple):
        for i, pair in enumerate(values):
            if any(v not in each for v in pair):
                raise t.error(f"{name}[{i}]", each.describe("coordinates"), show(list(pair)))
    return values


Reader = Callable[[Table, str, Any], Any]
"""Reads one key of a table given its default (or ``REQUIRED``)."""


def num(rng: Range = ANY) -> Reader:
    return lambda t, name, default: t.number(name, default, rng)


def integer(rng: Range = ANY) -> Reader:
    return lambda t, name, default: t.integer(name, default, rng)


def vec(*ranges: Range) -> Reader:
    return lambda t, name, default: t.numbers(name, default, ranges)


def nonzero_num(t: Table, name: str, default: Any) -> Any:
    value = t.number(name, default)
    if value == 0.0:
        raise t.error(name, "a non-zero number", show(t.data[name]))
    return value


def flat(cls: type[_T], t: Table, readers: Mapping[str, Reader], also: Sequence[str] = ()) -> _T:
    """Build a dataclass whose every field is one key; the dataclass fixes keys and defaults.

    ``also`` names keys already consumed by the caller (the path's ``kind``).
    """
    names = [f.name for f in fields(cls)]
    t.allow_only([*also, *names])
    values = {f.name: readers[f.name](t, f.name, default_of(f)) for f in fields(cls)}
    return cls(**values)


def default_of(f: Any) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return REQUIRED
