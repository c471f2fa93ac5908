"""One sequence, end to end: asset folder -> kinematics -> cameras -> renders + GT -> files.

Everything is written into a temporary sibling folder that is renamed into place only when
complete (meta.json is written last), so an interrupted build never looks finished.
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from dynprim_bench.names import SCHEMA_VERSION, frame_name, mesh_name
from dynprim_bench.metrics import emf
from dynprim_bench.metrics.tracking import points_on_mesh, sample_surface
from dynprim_bench.seeding import stage_rng, stage_seed

from . import __version__, camera_path
from .asset import MotionScript
from .objects import build_asset
from .partnet import ArticulatedObject, default_motion, load_articulated
from .urdf import write_partnet_folder
from .writers import (DEPTH_SCALE, write_depth, write_gif, write_json, write_mesh, write_npz,
                      write_points, write_rgba, write_transforms)


@dataclass
class BuildConfig:
    frames: int = 200  # training timestamps (one monocular view each)
    resolution: int = 800  # square images, as D-NeRF's
    test_views: int = 20  # held-out views at a subset of timestamps
    val_views: int = 5
    seed: int = 0
    n_points3d: int = 10_000  # random points inside the motion range (points3d.ply)
    camera: camera_path.CameraPathConfig = field(default_factory=camera_path.CameraPathConfig)

    def signature(self) -> dict:
        """The settings that decide a sequence's content (compared before skipping a build)."""
        return {"frames": self.frames, "resolution": self.resolution, "test_views": self.test_views,
                "val_views": self.val_views, "seed": self.seed, "camera_path": self.camera.regime}


def subset_indices(n_frames: int, n_views: int, offset: float = 0.0) -> np.ndarray:
    """n_views timestamps spread evenly over the sequence (offset in units of the spacing)."""
    if n_views <= 0:
        return np.zeros(0, dtype=np.int64)
    spacing = n_frames / n_views
    return np.clip(np.floor((np.arange(n_views) + 0.5 + offset) * spacing).astype(np.int64), 0, n_frames - 1)


def existing_signature(folder: Path) -> dict | None:
    meta = Path(folder) / "meta.json"
    if not meta.is_file():
        return None
    return json.loads(meta.read_text()).get("build")


def build_sequence(out_dir: Path, cfg: BuildConfig, object_name: str | None = None,
                   partnet_dir: Path | None = None, progress: bool = True) -> Path:
    """Build one sequence into `out_dir` (which must not exist yet); returns out_dir."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    try:
        _build_into(tmp, cfg, object_name, partnet_dir, progress)
        if out_dir.exists():  # --force: swap in the new sequence, then drop the old one
            old = out_dir.with_name(f".{out_dir.name}.old-{os.getpid()}")
            os.replace(out_dir, old)
            os.replace(tmp, out_dir)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return out_dir


def _build_into(root: Path, cfg: BuildConfig, object_name, partnet_dir, progress: bool) -> None:
    asset_dir = root / "asset"
    if partnet_dir is not None:
        shutil.copytree(partnet_dir, asset_dir)
        name = object_name or Path(partnet_dir).name
        motion: MotionScript | None = None
    else:
        asset = build_asset(object_name)
        write_partnet_folder(asset, asset_dir)
        name, motion = object_name, asset.motion
    obj = load_articulated(asset_dir)
    if motion is None:
        motion = default_motion(obj.kinematics.joints)

    n = cfg.frames
    times = np.arange(n) / max(n - 1, 1)
    qpos = motion.qpos(obj.kinematics.joint_names, times)
    poses = obj.part_poses(qpos)  # [T, P, 4, 4]
    if partnet_dir is not None:
        poses = _normalise_poses(obj, poses)
    verts = obj.posed_vertices(poses)  # [T, V, 3]
    motion_range = np.stack([verts.reshape(-1, 3).min(0), verts.reshape(-1, 3).max(0)])

    cam = cfg.camera
    train_c2w = camera_path.train_path(times, cam, stage_rng(cfg.seed, "camera_path"))
    splits = {"train": (np.arange(n), train_c2w)}
    for split, count, offset in (("test", cfg.test_views, 0.0), ("val", cfg.val_views, 0.37)):
        idx = subset_indices(n, count, offset)
        splits[split] = (idx, camera_path.held_out_views(train_c2w[idx], len(idx), cam, stage_rng(cfg.seed, f"{split}_views")))

    from .render import Renderer, select_platform  # pyrender only when rendering
    platform = select_platform()
    res = cfg.resolution
    previews = []
    with Renderer(obj.render_meshes, res, res, yfov=cam.camera_angle_x) as renderer:
        total = sum(len(idx) for idx, _ in splits.values())
        bar = tqdm(total=total, desc=f"render {name}", unit="img", disable=not progress, leave=False)
        for split, (idx, c2ws) in splits.items():
            paths = []
            for k, (i, c2w) in enumerate(zip(idx, c2ws)):
                fname = frame_name(k, len(idx))
                rgba, depth = renderer.render(poses[i], c2w)
                write_rgba(rgba, root / split / f"{fname}.png")
                write_depth(depth, root / "depth" / split / f"{fname}.png")
                paths.append(f"./{split}/{fname}")
                if split == "train" and k % max(1, n // 40) == 0:
                    previews.append(_preview_frame(rgba))
                bar.update()
            write_transforms(root / f"transforms_{split}.json", cam.camera_angle_x, paths, times[idx], c2ws)
        bar.close()

    gt = root / "gt"
    for i in range(n):
        write_mesh(verts[i], obj.gt_faces, gt / mesh_name(i, n))
    write_npz(gt / "parts.npz", part_labels=obj.gt_labels, part_poses=poses.astype(np.float64),
              part_names=np.array(obj.part_links), times=times, qpos=qpos,
              joint_names=np.array(obj.kinematics.joint_names))
    rng = stage_rng(cfg.seed, "points3d")
    pts = rng.uniform(motion_range[0], motion_range[1], size=(cfg.n_points3d, 3))
    write_points(pts, rng.integers(0, 256, size=(cfg.n_points3d, 3), dtype=np.uint8), root / "points3d.ply")
    write_gif(previews, root / "preview.gif")
    emf = multiview_factors(train_c2w, verts, obj.gt_faces)

    meta = {
        "schema_version": SCHEMA_VERSION,
        "generator": "dynprim-bench", "generator_version": __version__,
        "object": name, "source": "partnet-mobility" if partnet_dir is not None else "procedural",
        "seed": cfg.seed, "stage_seeds": {s: stage_seed(cfg.seed, s) for s in ("camera_path", "test_views", "val_views", "points3d")},
        "build": cfg.signature(),
        "frames": {split: int(len(idx)) for split, (idx, _) in splits.items()},
        "image_size": [res, res], "camera_angle_x": cam.camera_angle_x, "near": 2.0, "far": 6.0,
        "camera_path": asdict(cam),
        "emf": emf,
        "motion_range": {"min": motion_range[0], "max": motion_range[1]},
        "units": "scene units: the object's largest rest extent is 1",
        "coordinates": {"world": "Z-up, right-handed", "camera": "OpenGL c2w (x right, y up, looks along -z)"},
        "render": {"renderer": "pyrender", "platform": platform, "alpha": "exact object mask (depth > 0)",
                   "depth": f"depth/<split>/r_*.png, uint16 = z-depth * {DEPTH_SCALE:g}, 0 = background"},
        "gt": {"meshes": "gt/mesh_*.ply (one per train timestamp, shared faces)", "parts": "gt/parts.npz",
               "n_vertices": int(len(obj.gt_vertices)), "n_faces": int(len(obj.gt_faces))},
        "parts": [{"index": p, "link": l, "semantic": s} for p, (l, s) in enumerate(zip(obj.part_links, obj.part_semantics))],
        "joints": [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in asdict(j).items()}
                   for j in obj.kinematics.joints],
    }
    write_json(meta, root / "meta.json")


EMF_POINTS = 10_000


def multiview_factors(train_c2w: np.ndarray, verts: np.ndarray, faces: np.ndarray) -> dict:
    """DyCheck's effective multi-view factors of the train cameras (metrics.emf), Omega from GT
    surface samples (fixed seed), for meta.json."""
    fi, bary = sample_surface(verts[0], faces, EMF_POINTS, seed=0)
    points = points_on_mesh(verts, faces, fi, bary)  # [T, N, 3]
    ratios = emf.full_emf_per_pair(train_c2w, points)
    moving = np.linalg.norm(points - points[:1], axis=-1).max(0) > emf.MIN_MOTION
    return {"omega_deg_per_frame": emf.angular_emf(train_c2w),
            "Omega": emf.full_emf(train_c2w, points),
            "Omega_moving_parts": emf.full_emf(train_c2w, points[:, moving]) if moving.any() else None,
            "Omega_statistic": f"median over the {int(np.isfinite(ratios).sum())} of {len(ratios)} consecutive "
                               f"train-frame pairs whose mean surface-point displacement exceeds {emf.MIN_MOTION:g} "
                               f"({EMF_POINTS} area-weighted GT samples; Omega_moving_parts: only the samples that move)",
            "reference": "DyCheck (Gao et al., NeurIPS 2022) dycheck/processors/emf.py; omega per frame, not per second"}


def _preview_frame(rgba: np.ndarray, size: int = 160) -> np.ndarray:
    img = Image.fromarray(rgba, "RGBA")
    img.thumbnail((size, size))
    white = Image.new("RGBA", img.size, (255, 255, 255, 255))
    return np.asarray(Image.alpha_composite(white, img).convert("RGB"))


def _normalise_poses(obj: ArticulatedObject, poses: np.ndarray) -> np.ndarray:
    """Scale a real asset to unit rest extent, centred: local vertices scale by s, poses become
    [R, s t + c] so that they stay rigid (T' = translate(c) scale(s) T scale(1/s))."""
    rest = obj.posed_vertices(poses[:1])[0]
    lo, hi = rest.min(0), rest.max(0)
    s = 1.0 / float((hi - lo).max())
    c = -(lo + hi) / 2 * s
    obj.gt_vertices = obj.gt_vertices * s
    for meshes in obj.render_meshes:
        for m in meshes:
            m.apply_scale(s)
    out = poses.copy()
    out[..., :3, 3] = poses[..., :3, 3] * s + c
    return out
