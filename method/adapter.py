"""D-Prism behind the benchmark's method interface (`method=dprism`).

    python -m dynprim_bench.evaluate method=dprism object=door [method.preset=cpu|paper]
        [method.train.main_iters=...] [method.model.n_primitives=...]

fit() trains (resuming from the work folder's checkpoint, or loading a finished run with the same
configuration), then writes the run outputs. Tracking binds each canonical query point to a
primitive (`method.binding=silhouette`, the default: the nearest among those whose motion keeps the
point inside (nearly) the most training masks; `nearest`: the paper's nearest primitive) and moves it with the
rigid motion of that primitive's part (`method.motion=part`, the default: primitives whose centres keep
their mutual distances form one part, dynprim_bench.articulation.articulate_centres) or of the primitive
itself (`motion=primitive`, the paper's); meshes are the union of the primitive meshes; renders are the
Gaussians.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from dynprim_bench.adapters import Method, TrackQuery
from dynprim_bench.articulation import CENTRE_TOL
from dynprim_bench.errors import BenchmarkError

from . import binding, export
from .config import (ControlConfig, DPrismConfig, LossConfig, ModelConfig, TrainConfig, apply_overrides,
                     default_preset, preset)
from .control import AdaptiveControl, NoControl, operation_counts
from .data import TrainingData
from .primitives import inside_outside
from .render import Camera
from .rotation import rotation_6d_to_matrix
from .train import Trainer, with_new_defaults

ALIVE_OPACITY = 0.3  # primitives below the pruning threshold do not take part in the answers
BINDING_VIEWS = 200  # training views the silhouette binding checks (every n // 200-th: all of a 200-frame build)
SURFACE_SAMPLES = 4000  # per primitive, for surface distances (median error ~3e-4 scene units)
# A part whose fitted motion stays under this (RMS, scene units) is held still: the grouping's own
# noise level. The cube's still layers drifted 0.006, the sunglasses' front 0.001
# (docs/2026-12-21b-still-parts.md)
STILL_TOL = CENTRE_TOL


def _section_defaults(cls) -> dict:
    return {f: None for f in cls.__dataclass_fields__}


def rigid_parts(tracks: np.ndarray, points: np.ndarray, part: np.ndarray, still_tol: float = 0.0) -> np.ndarray:
    """Tracks [T, N, 3] made rigid per part: the points [N, 3] of part p (part [N]) moved, at every
    frame, by the rigid transform that best maps them onto their tracks (least squares, Kabsch).
    Parts of fewer than three points keep their tracks. A part whose fitted motion moves its points
    less than `still_tol` (scene units; RMS over its points, mean over frames) is held still: a
    motion that small is the primitives' jitter, not the part's."""
    from dynprim_bench.articulation import kabsch

    out = tracks.copy()
    for p in np.unique(part):
        idx = np.nonzero(part == p)[0]
        if len(idx) < 3:
            continue
        for t in range(len(tracks)):
            M = kabsch(points[idx], tracks[t, idx])
            out[t, idx] = points[idx] @ M[:3, :3].T + M[:3, 3]
        rms = np.sqrt((np.linalg.norm(out[:, idx] - points[idx], axis=-1) ** 2).mean(1))  # [T]
        if rms.mean() < still_tol:
            out[:, idx] = points[idx]
    return out


class DPrismMethod(Method):
    name = "dprism"
    default_options = {"preset": "auto", "progress": True, "binding": "silhouette", "binding_tolerance": binding.DEFAULT_TOLERANCE,
                       "motion": "part",
                       "model": _section_defaults(ModelConfig), "loss": _section_defaults(LossConfig),
                       "train": _section_defaults(TrainConfig), "control": _section_defaults(ControlConfig)}
    SECTIONS = ("model", "loss", "train", "control")

    def config_for(self, object_name: str) -> DPrismConfig:
        name = self.options.get("preset") or "auto"
        overrides = {s: {k: v for k, v in (self.options.get(s) or {}).items() if v is not None}
                     for s in self.SECTIONS}
        if "seed" in self.options and not overrides["train"].get("seed"):
            overrides["train"]["seed"] = self.options["seed"]
        try:
            cfg = preset(default_preset() if name == "auto" else name, object_name)
            return apply_overrides(cfg, {k: v for k, v in overrides.items() if v})
        except ValueError as exc:
            raise BenchmarkError(f"method 'dprism': {exc}") from None

    def _tracking_options(self) -> tuple[str, float, str]:
        """(binding, binding_tolerance, motion), checked: a bad one is named before any training."""
        mode = self.options.get("binding") or "silhouette"
        if mode not in ("silhouette", "nearest"):
            raise BenchmarkError(f"method 'dprism': unknown binding {mode!r} (silhouette or nearest)")
        tolerance = float(self.options.get("binding_tolerance", binding.DEFAULT_TOLERANCE))
        if not 0.0 <= tolerance < 1.0:
            raise BenchmarkError(f"method 'dprism': binding_tolerance must be in [0, 1), got {tolerance}")
        motion = self.options.get("motion") or "part"
        if motion not in ("part", "primitive"):
            raise BenchmarkError(f"method 'dprism': unknown motion {motion!r} (part or primitive)")
        return mode, tolerance, motion

    def fit(self, sequence, workdir):
        self._tracking_options()
        workdir = Path(workdir or "runs/dprism")
        self.seq = sequence
        self.trainer = self.make_trainer(sequence, workdir)
        self.pixel_scale = self.trainer.data.pixel_scale
        try:
            self.train_info = self.trainer.run()
        except (ValueError, FloatingPointError) as exc:  # a checkpoint of another version or configuration; divergence
            raise BenchmarkError(f"method 'dprism': {exc}") from None
        self.model = self.trainer.model.eval()
        self.workdir = workdir
        self.refresh_alive()
        self._export(sequence)

    def make_trainer(self, sequence, workdir: Path) -> Trainer:
        """The Trainer fit() runs: this object's configuration for the sequence, its training images
        and adaptive control (sets self.cfg)."""
        self.cfg = self.config_for(sequence.meta.get("object", sequence.name))
        data = TrainingData.from_sequence(sequence, self.cfg.train.resolution, crop=self.cfg.train.crop)
        extent = float(np.ptp(np.asarray(data.motion_range), axis=0).max())
        controller = (AdaptiveControl(self.cfg.control, extent, Path(workdir) / "control_log.jsonl")
                      if self.cfg.control.enabled else NoControl())
        return Trainer(self.cfg, data, workdir, controller=controller, progress=bool(self.options.get("progress", True)))

    def refresh_alive(self) -> None:
        """Which primitives answer (opacity above the pruning threshold; all if none is), read
        again from the model: call after changing the model outside fit()."""
        self.alive = (self.model.prims.opacity > ALIVE_OPACITY).detach().numpy()
        if not self.alive.any():
            self.alive[:] = True

    @torch.no_grad()
    def _export(self, seq) -> None:
        times, alive, out = seq.times, self.alive, self.workdir
        export.write_params(self.model, times, alive, out / "primitives.json")
        verts, faces = export.mesh_sequence(self.model, times, alive)
        export.write_mesh_sequence(verts, faces, out / "meshes")
        export.write_gltf(self.model, times, alive, out / "primitives.glb")
        export.plot_curves(self.trainer.history, out / "training_curves.png")
        from dynprim_bench.io import write_json
        write_json({"config": self.cfg.to_dict(), "train": self.train_info}, out / "run.json")
        if "test" in seq.splits:
            from generators.writers import write_rgba
            sp = seq.splits["test"]
            for i in range(len(sp)):
                rgb = self.render_at(sp.c2w[i], sp.intrinsics, sp.width, sp.height, float(sp.times[i]), native=True)
                rgba = np.concatenate([np.round(rgb * 255), np.full(rgb.shape[:2] + (1,), 255)], -1).astype(np.uint8)
                write_rgba(rgba, out / "renders" / f"test_{i:03d}.png")

    # ----- answers --------------------------------------------------------------------------
    @torch.no_grad()
    def _poses(self, times) -> np.ndarray:
        return np.stack([self.model.primitive_poses(float(t)).numpy() for t in times]).astype(np.float64)  # [T, K, 4, 4]

    @torch.no_grad()
    def signed_distance(self, points: np.ndarray, t: float) -> np.ndarray:
        """Signed distance [K, N] of points [N, 3] to each primitive's surface at time t, negative
        inside (inf for primitives that do not answer). The sign is the superquadric's exact
        inside-outside test; the magnitude the distance to SURFACE_SAMPLES area-weighted samples of
        its posed mesh (the radial approximation is poor for flat primitives: on a door run it bound
        0.871 of the points within 0.10 against 0.918 with surface distances)."""
        from scipy.spatial import cKDTree
        import trimesh

        posed = self.model.pose(float(t))
        R = rotation_6d_to_matrix(posed.rot6d)
        x = torch.tensor(points, dtype=torch.float32)
        local = torch.einsum("kji,knj->kni", R, x[None] - posed.T[:, None])
        inside = (inside_outside(local, self.model.prims.e, self.model.prims.scale) < 1).numpy()  # [K, N]
        verts, faces = posed.vertices.numpy(), self.model.prims.faces.numpy()
        out = np.full(inside.shape, np.inf)
        for k in np.nonzero(self.alive)[0]:
            samples, _ = trimesh.sample.sample_surface(trimesh.Trimesh(verts[k], faces, process=False), SURFACE_SAMPLES, seed=k)
            dist, _ = cKDTree(samples).query(points)
            out[k] = np.where(inside[k], -dist, dist)
        return out

    def bind(self, points: np.ndarray, t: float) -> np.ndarray:
        """The primitive [N] that carries each point [N, 3] given at time t. `binding=nearest`: the
        paper's rule, the nearest alive primitive (signed surface distance: inside wins).
        `binding=silhouette` (default): the same among the primitives whose motion keeps the point
        inside nearly the most training masks (within `binding_tolerance` of the best count,
        method/binding.py)."""
        mode, tolerance = self._tracking_options()[:2]
        sdf = self.signed_distance(points, t)
        if mode == "nearest":
            return sdf.argmin(0)
        sp = self.seq.splits["train"]
        views = np.arange(0, len(sp), max(1, len(sp) // BINDING_VIEWS))
        poses = self._poses(np.concatenate([[t], sp.times[views]]))
        rel = poses[1:] @ np.linalg.inv(poses[0])[None]  # [V, K, 4, 4] motion from t to each view's time
        masks = [sp.rgba(int(i))[..., 3] > 0.5 for i in views]
        counts = binding.silhouette_counts(points, rel, masks, np.linalg.inv(sp.c2w[views]), sp.intrinsics, self.alive)
        return binding.bind_with_silhouettes(sdf, counts, self.alive, tolerance)

    def _owner(self, query: TrackQuery) -> np.ndarray:
        """bind() of the query's points, computed once per query (tracking and joints share it)."""
        import hashlib

        key = (hashlib.sha1(np.ascontiguousarray(query.points).tobytes()).hexdigest(), float(query.canonical_time),
               self.options.get("binding"), self.options.get("binding_tolerance"))
        if getattr(self, "_owner_key", None) != key:
            self._owner_key, self._owner_value = key, self.bind(query.points, query.canonical_time)
        return self._owner_value

    @torch.no_grad()
    def _parts(self, times, canonical_time: float):
        """Primitives grouped by rigid relative motion of their centres, the group that moves least
        as the base, a joint fitted per other group (articulation.articulate_centres), computed once
        per time grid.
        Returns (labels [K] with -1 for primitives that do not answer, joints with `child` =
        primitive indices)."""
        from dynprim_bench import articulation

        times = np.asarray(times, dtype=np.float64)
        key = (times.tobytes(), float(canonical_time))
        if getattr(self, "_parts_key", None) != key:
            alive = np.nonzero(self.alive)[0]
            poses = self._poses(times)[:, alive]
            c = int(np.argmin(np.abs(times - canonical_time)))
            volumes = self.model.prims.volume().numpy()[alive]
            # a learned primitive's orientation is loosely pinned by its images, its centre well:
            # parts and joints come from centre tracks (use_rotations=False)
            labels, _, joints = articulation.articulate(poses, poses[c, :, :3, 3], c, volumes, use_rotations=False)
            full = np.full(len(self.alive), -1)
            full[alive] = labels
            for j in joints:
                j.child = alive[j.child]
            self._parts_key, self._parts_value = key, (full, joints)
        return self._parts_value

    def joints(self, query: TrackQuery, times):
        """The fitted joints of _parts(); a joint's points are the query points bound to its primitives."""
        import copy

        owner = self._owner(query)
        joints = copy.deepcopy(self._parts(times, query.canonical_time)[1])
        for j in joints:
            j.child = np.isin(owner, j.child)
        return joints

    def track(self, query: TrackQuery, times):
        """Each point moved with its primitive's rigid motion (`motion=primitive`), or (`motion=part`,
        the default) with its part's: per frame, the rigid fit (Kabsch) of the part's points as their
        primitives move them, parts as in _parts(). A part's primitives move only roughly as one
        body; the fit gives the part one motion, as the object has, and a part that moves less than
        STILL_TOL none."""
        motion = self._tracking_options()[2]
        owner = self._owner(query)
        poses = self._poses(times)
        canon = self._poses([query.canonical_time])[0]
        out = np.empty((len(poses),) + query.points.shape)
        for k in np.unique(owner):  # per primitive, not a [T, N, 4, 4] stack (1.3 GB at 50k points)
            rel = poses[:, k] @ np.linalg.inv(canon[k])  # [T, 4, 4] its motion from the canonical time
            idx = np.nonzero(owner == k)[0]
            out[:, idx] = np.einsum("tij,nj->tni", rel[:, :3, :3], query.points[idx]) + rel[:, None, :3, 3]
        if motion == "part":
            out = rigid_parts(out, query.points, self._parts(times, query.canonical_time)[0][owner], STILL_TOL)
        return out

    def meshes(self, times):
        return export.mesh_sequence(self.model, times, self.alive)

    @torch.no_grad()
    def render_at(self, c2w, intrinsics, width, height, time, native=False) -> np.ndarray:
        scale = self.pixel_scale * self.seq.splits["train"].width / width
        cam = Camera.from_gl(c2w, intrinsics, width, height, scale)
        bg = torch.full((3,), float(self.cfg.train.background))
        out = self.model.render(cam, time, bg, refine=True, backend=self.trainer.backend, with_mask=False)
        img = out["rgb"].clamp(0, 1)
        if not native and (cam.height, cam.width) != (height, width):
            img = F.interpolate(img.permute(2, 0, 1)[None], size=(height, width), mode="bilinear",
                                align_corners=False, antialias=True)[0].permute(1, 2, 0)
        return img.numpy().astype(np.float64)

    def render(self, c2w, intrinsics, width, height, time):
        return self.render_at(c2w, intrinsics, width, height, time)

    @classmethod
    def config_as_today(cls, config: dict) -> dict:
        return with_new_defaults(config)

    def info(self) -> dict:
        log = getattr(self.trainer.controller, "log", [])
        return {"preset": self.cfg.preset, "config": self.cfg.to_dict(), "train": self.train_info,
                "n_primitives": int(self.alive.sum()), "control": operation_counts(log),
                "render_scale": round(self.pixel_scale, 4), "backend": self.trainer.backend, "run_dir": str(self.workdir)}
