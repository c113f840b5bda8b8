"""Expands a ``CampaignSpec`` into variants and runs, each a complete scenario dict.

Order and identity are fixed by the file alone: sweep cells in grid order (the
last key varies fastest), then random draws, then seeds 0..seeds-1 (SPEC §5.4).
Draw d takes its values from ``SeedSequence([campaign seed, d])``, the same in
every sweep cell (common random numbers make cells comparable). A run's id is
a hash of its full scenario, seed included, so it names the result and nothing
else: a re-run or a resumed campaign finds the same id for the same landing,
and editing the base scenario or a sweep invalidates exactly the runs it changes.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from emulator.campaign.campaign_file import CampaignError, CampaignSpec
from emulator.scenario_loader import ScenarioError, parse_scenario

_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[([0-9]+)\])?")


@dataclass(frozen=True)
class Variant:
    """One scenario of the campaign before seeds: a sweep cell, maybe with a random draw."""

    index: int
    cell: int
    draw: int | None
    params: tuple[tuple[str, Any], ...]
    scenario: Mapping[str, Any]


@dataclass(frozen=True)
class RunSpec:
    """One landing to fly: a variant at one seed; ``run_id`` names its result."""

    run_id: str
    variant: int
    cell: int
    seed: int
    params: tuple[tuple[str, Any], ...]
    scenario: Mapping[str, Any]
    source: str


def expand(spec: CampaignSpec) -> list[Variant]:
    """Every variant, each validated as a scenario so a bad value fails before anything runs."""
    keys = spec.swept_keys
    grid = list(itertools.product(*(values for _, values in spec.sweep)))
    draws: list[tuple[int | None, tuple[tuple[str, Any], ...]]] = [(None, ())]
    if spec.draws:
        draws = [(d, _draw(spec, d)) for d in range(spec.draws)]
    variants = []
    for cell, values in enumerate(grid):
        for draw, drawn in draws:
            params = (*zip(keys, values, strict=True), *drawn)
            data = copy.deepcopy(dict(spec.base_data))
            for key, value in params:
                set_dotted(data, key, copy.deepcopy(value), spec.source, _where(spec, key))
            index = len(variants)
            _validate(spec, data, index, params)
            variants.append(Variant(index, cell, draw, params, data))
    return variants


def runs(spec: CampaignSpec, variants: list[Variant]) -> list[RunSpec]:
    """Every run in campaign order: variants, then seeds 0..seeds-1 within each."""
    out = []
    for variant in variants:
        for seed in range(spec.seeds):
            data = {**variant.scenario, "seed": seed}
            source = f"{spec.source} (variant {variant.index}, seed {seed})"
            out.append(
                RunSpec(
                    run_id(data), variant.index, variant.cell, seed, variant.params, data, source
                )
            )
    return out


def run_id(scenario: Mapping[str, Any]) -> str:
    """A stable name for the landing a scenario dict describes (same dict, same id, anywhere)."""
    text = json.dumps(scenario, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def _draw(spec: CampaignSpec, draw: int) -> tuple[tuple[str, Any], ...]:
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, draw]))
    return tuple((key, dist.draw(rng)) for key, dist in spec.random)


def _where(spec: CampaignSpec, key: str) -> str:
    return f'random."{key}"' if key in dict(spec.random) else f'sweep."{key}"'


def set_dotted(data: dict[str, Any], key: str, value: Any, source: str, where: str) -> None:
    """Set ``rover.speed_mps`` or ``uav[0].offset_m`` in a scenario dict, adding missing tables."""
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts):
        match = _SEGMENT.fullmatch(part)
        if match is None:
            raise CampaignError(source, where, "a dotted scenario key", repr(key))
        name, index = match.group(1), match.group(2)
        last = depth == len(parts) - 1
        if not isinstance(node, dict):
            prefix = ".".join(parts[:depth])
            raise CampaignError(
                source, where, f"a key inside a table, but {prefix} is not one", key
            )
        if index is None:
            if last:
                node[name] = value
                return
            node = node.setdefault(name, {})
            continue
        items = node.get(name)
        i = int(index)
        if not isinstance(items, list) or i >= len(items):
            count = len(items) if isinstance(items, list) else 0
            expected = f"an index below {count} (the base scenario has {count} {name} entries)"
            raise CampaignError(source, where, expected, str(i))
        if last:
            items[i] = value
            return
        node = items[i]


def _validate(
    spec: CampaignSpec, data: Mapping[str, Any], index: int, params: tuple[tuple[str, Any], ...]
) -> None:
    """Refuse a value the scenario loader would refuse, naming the campaign key that set it."""
    try:
        parse_scenario(data, f"{spec.source} (variant {index})")
    except ScenarioError as exc:
        for key, value in params:
            if exc.key == key or exc.key.startswith((f"{key}.", f"{key}[")):
                where = _where(spec, key)
                if where.startswith("sweep"):
                    where += f"[{list(dict(spec.sweep)[key]).index(value)}]"
                expected = f"values valid for {exc.key}: {exc.expected}"
                raise CampaignError(spec.source, where, expected, exc.got) from None
        # The base alone is valid, so the clash is between keys (or a key the base lacks).
        names = ", ".join(key for key, _ in params)
        expected = f"values that together make a valid scenario ({names}): {exc}"
        raise CampaignError(spec.source, "sweep", expected) from None
