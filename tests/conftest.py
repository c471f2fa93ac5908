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


def tiny_trainer(seq_root, run_dir, iters=(5, 15, 0), model: dict | None = None, loss: dict | None = None, **train):
    """A Trainer of the cpu preset on a tiny sequence at 32 px: 6 primitives of 30 Gaussians, no
    adaptive control; iters = (warm-up, main, refinement); model, loss: more model / loss options; **train: more train options."""
    from dynprim_bench.sequence import load_sequence
    from method.config import apply_overrides, preset
    from method.data import TrainingData
    from method.train import Trainer

    cfg = apply_overrides(preset("cpu", "door"), {"model": {"n_gs": 30, "n_primitives": 6, **(model or {})}, "loss": loss or {}, "train": {
        "resolution": 32, "warmup_iters": iters[0], "main_iters": iters[1], "refine_iters": iters[2],
        "ckpt_every": 5, "control_every": 0, **train}})
    data = TrainingData.from_sequence(load_sequence(seq_root), cfg.train.resolution, crop=cfg.train.crop)
    return Trainer(cfg, data, run_dir, progress=False)
