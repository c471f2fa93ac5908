"""Per-stage random generators derived from one top-level seed.

Each stage (camera path, test views, point sampling, training ...) gets its own stream, keyed by
its name, so changing how one stage samples leaves every other stage's samples unchanged.
"""
from __future__ import annotations

import zlib

import numpy as np


def stage_seed(seed: int, stage: str) -> list[int]:
    return [int(seed), zlib.crc32(stage.encode())]


def stage_rng(seed: int, stage: str) -> np.random.Generator:
    """numpy Generator for `stage`, a pure function of (seed, stage)."""
    return np.random.default_rng(np.random.SeedSequence(stage_seed(seed, stage)))
