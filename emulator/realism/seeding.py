"""One generator per model and per vehicle, each a named child of the scenario's seed.

``numpy.random.SeedSequence.spawn`` numbers children in the order they are
asked for, so a model added later would shift every draw after it. Here a
child's spawn key is fixed by its name (and the vehicle's index) instead:
``model_rng(seed, "camera-latency", 0)`` is the same stream whatever else
the run draws, and a new model leaves the others' streams alone.
"""

from __future__ import annotations

import zlib

import numpy as np

REALISM_KEY = 0x7EA1  # first element of every realism spawn key: clear of fast mode's own


def model_seed(seed: int, model: str, index: int = 0) -> np.random.SeedSequence:
    """The SeedSequence of ``model`` for vehicle ``index`` under the scenario's ``seed``."""
    return np.random.SeedSequence(
        entropy=seed, spawn_key=(REALISM_KEY, zlib.crc32(model.encode()), index)
    )


def model_rng(seed: int, model: str, index: int = 0) -> np.random.Generator:
    """A generator of its own for ``model`` (see ``model_seed``)."""
    return np.random.default_rng(model_seed(seed, model, index))
