"""The method interface every method implements, and the registry that finds methods by name.

A method is a class with `fit()` and up to three answers; anything it cannot answer it leaves to
the default, which raises `NotApplicable`, and the harness reports that metric as n/a (never 0).
Third-party packages register methods through the entry-point group `dynprim_bench.methods`:

    [project.entry-points."dynprim_bench.methods"]
    mymethod = "mypkg.adapter:MyMethod"
"""
from __future__ import annotations

import difflib
import importlib
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BenchmarkError, NotApplicable, UnknownMethodError
from .sequence import Sequence

ENTRY_POINT_GROUP = "dynprim_bench.methods"


@dataclass
class TrackQuery:
    """Canonical query points for tracking: surface samples of the GT mesh at `canonical_time`.

    points [N, 3] is what a method should use. face_index [N] / barycentric [N, 3] define the
    samples on the GT mesh (the GT tracks); only GT-reading baselines (oracle) may use them.
    """

    points: np.ndarray
    canonical_time: float
    face_index: np.ndarray
    barycentric: np.ndarray
    seed: int


class Method:
    """Base class of a method adapter. Options come from the `method.*` config as keyword args."""

    name = "method"

    def __init__(self, **options: Any):
        self.options = options

    def fit(self, sequence: Sequence, workdir: Path) -> None:
        """Train on the sequence's train split (or load cached outputs from `workdir`)."""

    def track(self, query: TrackQuery, times: np.ndarray) -> np.ndarray:
        """Positions [T, N, 3] of the canonical query points at each time in `times` [T]."""
        raise NotApplicable(f"{self.name} does not track points")

    def meshes(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A consistent mesh sequence: vertices [T, V, 3] and shared faces [F, 3]."""
        raise NotApplicable(f"{self.name} gives no mesh sequence")

    def render(self, c2w: np.ndarray, intrinsics: np.ndarray, width: int, height: int, time: float) -> np.ndarray:
        """RGB [H, W, 3] in [0, 1] on a white background for an OpenGL c2w [4, 4] and pinhole
        intrinsics [3, 3] (pixels)."""
        raise NotApplicable(f"{self.name} does not render images")

    def joints(self, query: TrackQuery, times: np.ndarray) -> list:
        """The articulation: a list of dynprim_bench.articulation.Joint, each with `child` a boolean
        [N] mask of the query points that move with it, values over `times` from the canonical time."""
        raise NotApplicable(f"{self.name} gives no joints")

    def info(self) -> dict:
        """Anything worth recording in metrics.json (iterations, wall time, ...)."""
        return {}

    @classmethod
    def config_as_today(cls, config: dict) -> dict:
        """A configuration an older record holds (`info()["config"]`) with the options added since
        set to what the method did before them, so that records of different dates compare setting by
        setting. Default: as written."""
        return config


_REGISTRY: dict[str, Any] = {
    "oracle": "baselines.oracle:Oracle",
    "static": "baselines.static:Static",
    "rigid": "baselines.rigid:Rigid",
    "dprism": "method.adapter:DPrismMethod",
    "mesh_sequence": "baselines.mesh_sequence:MeshSequence",
    "dgmesh": "baselines.dgmesh:DGMesh",
    "tracks": "baselines.tracks:Tracks",
    "shape_of_motion": "baselines.shape_of_motion:ShapeOfMotion",
    "spgs": "baselines.spgs:SPGS",
    "movingparts": "baselines.movingparts:MovingParts",
}


def register_method(name: str, target: Any) -> None:
    """Register a class or a lazy "module:attr" string under `name` (refuses duplicates)."""
    if name in _REGISTRY and _REGISTRY[name] != target:
        raise ValueError(f"method {name!r} is already registered as {_REGISTRY[name]!r}")
    _REGISTRY[name] = target


def _entry_points() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_methods() -> list[str]:
    return sorted(set(_REGISTRY) | set(_entry_points()))


def method_class(name: str) -> type[Method]:
    target = _REGISTRY.get(name)
    if target is None:
        ep = _entry_points().get(name)
        if ep is None:
            close = difflib.get_close_matches(name, available_methods(), n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise UnknownMethodError(f"unknown method {name!r}{hint} (available: {', '.join(available_methods())})")
        target = ep.load()
    if isinstance(target, str):
        module, attr = target.split(":")
        try:
            target = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise BenchmarkError(f"method {name!r}: cannot load {module}:{attr} ({exc})") from None
    return target


def make_method(name: str, **options: Any) -> Method:
    cls = method_class(name)
    try:
        return cls(**options)
    except TypeError as exc:
        raise BenchmarkError(f"method {name!r}: bad options {sorted(options)} ({exc})") from None
