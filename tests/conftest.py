from pathlib import Path

import pytest

from generators.pipeline import BuildConfig, build_sequence

TINY = dict(frames=8, resolution=64, test_views=2, val_views=1, seed=0)


def build_tiny(root: Path, name: str, **overrides) -> Path:
    cfg = BuildConfig(**{**TINY, **overrides})
    return build_sequence(root / name, cfg, object_name=name, progress=False)


@pytest.fixture(scope="session")
def tiny_door(tmp_path_factory) -> Path:
    """An 8-frame 64x64 door sequence, built once per test session."""
    return build_tiny(tmp_path_factory.mktemp("data"), "door")


@pytest.fixture(scope="session")
def door_128(tmp_path_factory) -> Path:
    """A door sequence at 128x128 for the mask test (edge pixels matter less)."""
    return build_tiny(tmp_path_factory.mktemp("data128"), "door", resolution=128, frames=6)
