"""Reads a campaign file (SPEC §5.4) into a ``CampaignSpec``, refusing bad input at the edge.

A campaign is a base scenario, a grid (``[sweep]``), optional random draws
(``[random]``) and a number of seeds per variant. Errors are ``CampaignError``,
a ``ScenarioError``, so the CLI reports them exactly like a bad scenario file:
one line naming the file, the key and what was expected, exit status 2.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from emulator.scenario_loader import FILE_KEY, ScenarioError, parse_scenario
from rover_link.config_table import read_bounded

DISTRIBUTIONS = ("uniform", "normal", "choice")

_TOP_KEYS = ("name", "base", "seeds", "seed", "sweep", "random")
_SEGMENT = r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?"
_DOTTED = re.compile(rf"{_SEGMENT}(\.{_SEGMENT})*")
_OWNED_BY_CAMPAIGN = ("seed",)
"""Scenario keys a campaign may not set: the run's seed comes from ``seeds``."""


class CampaignError(ScenarioError):
    """A campaign file refused at the edge (same one-line form as a scenario error)."""


@dataclass(frozen=True)
class Distribution:
    """One ``[random]`` entry: how to draw a value for a scenario key.

    ``uniform = [lo, hi]``, ``normal = [mean, std]`` or ``choice = [v1, v2, ...]``.
    """

    kind: str
    args: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        """One value as plain Python (TOML-like), so it hashes and serialises like file values."""
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "normal":
            return float(rng.normal(self.args[0], self.args[1]))
        return self.args[int(rng.integers(len(self.args)))]


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign: everything ``variants.expand`` needs, nothing read later."""

    source: str
    name: str
    base_source: str
    base_data: Mapping[str, Any]
    seeds: int
    seed: int
    sweep: tuple[tuple[str, tuple[Any, ...]], ...]
    draws: int
    random: tuple[tuple[str, Distribution], ...]

    @property
    def swept_keys(self) -> tuple[str, ...]:
        return tuple(key for key, _ in self.sweep)


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign file and its base scenario; problems raise ``CampaignError``."""
    source = str(path)
    data = _read_toml(Path(path), source, "campaign file")
    for key in data:
        if key not in _TOP_KEYS:
            raise CampaignError(
                source, key, f"one of the keys {', '.join(_TOP_KEYS)}", "an unknown key"
            )
    base_rel = data.get("base")
    if not isinstance(base_rel, str) or not base_rel.strip():
        got = "nothing (the key is required)" if base_rel is None else repr(base_rel)
        raise CampaignError(source, "base", "a path to a scenario file, relative to this file", got)
    base_path = Path(path).parent / base_rel
    base_source = str(base_path)
    base_data = _read_toml(base_path, base_source, "scenario file")
    parse_scenario(base_data, base_source)  # a broken base is the base file's error, not ours
    seeds = _integer(data, "seeds", 1, 1, source)
    seed = _integer(data, "seed", 0, 0, source)
    name = data.get("name", Path(path).stem)
    if not isinstance(name, str) or not name.strip():
        raise CampaignError(source, "name", "a non-empty string", repr(name))
    sweep = _sweep(data.get("sweep", {}), source)
    draws, random = _random(data.get("random", {}), source)
    both = set(dict(sweep)) & set(dict(random))
    if both:
        key = sorted(both)[0]
        raise CampaignError(source, f'random."{key}"', "a key not also in [sweep]", "both")
    return CampaignSpec(source, name, base_source, base_data, seeds, seed, sweep, draws, random)


def _read_toml(path: Path, source: str, what: str) -> dict[str, Any]:
    try:
        return tomllib.loads(read_bounded(path).decode("utf-8"))
    except FileNotFoundError:
        raise CampaignError(source, FILE_KEY, f"an existing {what}", "no such file") from None
    except UnicodeDecodeError as exc:
        raise CampaignError(source, FILE_KEY, "a UTF-8 text file", str(exc)) from None
    except OSError as exc:
        raise CampaignError(source, FILE_KEY, "a readable file", exc.strerror or str(exc)) from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError(source, FILE_KEY, "valid TOML", str(exc)) from None
    except RecursionError:
        raise CampaignError(source, FILE_KEY, "valid TOML", "arrays nested too deeply") from None


def _integer(data: Mapping[str, Any], key: str, default: int, least: int, source: str) -> int:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise CampaignError(source, key, f"an integer >= {least}", repr(value))
    return value


def _check_dotted(key: str, where: str, source: str) -> None:
    if not _DOTTED.fullmatch(key):
        expected = 'a dotted scenario key such as "rover.speed_mps" or "uav[0].offset_m"'
        raise CampaignError(source, where, expected, repr(key))
    if key in _OWNED_BY_CAMPAIGN:
        raise CampaignError(source, where, "a scenario key other than seed (set by `seeds`)", key)


def _sweep(table: Any, source: str) -> tuple[tuple[str, tuple[Any, ...]], ...]:
    if not isinstance(table, Mapping):
        raise CampaignError(
            source, "sweep", "a table of dotted keys to arrays of values", "not a table"
        )
    sweep = []
    for key, values in table.items():
        where = f'sweep."{key}"'
        _check_dotted(key, where, source)
        if not isinstance(values, list) or not values:
            raise CampaignError(source, where, "a non-empty array of values", repr(values))
        sweep.append((key, tuple(values)))
    return tuple(sweep)


def _random(table: Any, source: str) -> tuple[int, tuple[tuple[str, Distribution], ...]]:
    if not isinstance(table, Mapping):
        raise CampaignError(source, "random", "a table with draws and distributions", "not a table")
    entries = {k: v for k, v in table.items() if k != "draws"}
    if not entries:
        if "draws" in table:
            raise CampaignError(source, "random", "at least one distribution beside draws", "none")
        return 0, ()
    draws = _integer(table, "draws", 0, 1, source) if "draws" in table else None
    if draws is None:
        raise CampaignError(
            source, "random.draws", "an integer >= 1", "nothing (the key is required)"
        )
    return draws, tuple((key, _distribution(key, spec, source)) for key, spec in entries.items())


def _distribution(key: str, spec: Any, source: str) -> Distribution:
    where = f'random."{key}"'
    _check_dotted(key, where, source)
    expected = "an inline table with one of " + ", ".join(DISTRIBUTIONS)
    if not isinstance(spec, Mapping) or len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise CampaignError(source, where, expected, repr(spec))
    kind, args = next(iter(spec.items()))
    where = f"{where}.{kind}"
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise CampaignError(source, where, "a non-empty array of values", repr(args))
        return Distribution(kind, tuple(args))
    pair = "[lo, hi] with lo <= hi" if kind == "uniform" else "[mean, std] with std >= 0"
    if not _numbers(args, 2):
        raise CampaignError(source, where, f"an array of two numbers {pair}", repr(args))
    a, b = float(args[0]), float(args[1])
    if (kind == "uniform" and a > b) or (kind == "normal" and b < 0.0):
        raise CampaignError(source, where, f"an array of two numbers {pair}", repr(args))
    return Distribution(kind, (a, b))


def _numbers(value: Any, count: int) -> bool:
    return (
        isinstance(value, Sequence)
        and not isinstance(value, str)
        and len(value) == count
        and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
    )
