"""Plan view of a method's mesh sequence over the GT at a few frames, looking along the rotation
axis of the part that turns most (or a named world axis): where a reconstruction puts each part at
each time, which the per-frame numbers do not show.

    python -m dynprim_bench.plan_view --data data/door --meshes runs/dprism/door/meshes \
        --out results/dprism/door/plan_view.png

GT surface samples are grey (static part) or blue (parts that move), the prediction's red.
Meshes are read as <meshes>/mesh_<frame>.ply (any zero padding), the layout D-Prism's run folder and the GT use.
The evaluate CLI writes the same figure as results/<method>/<object>/plan_view.png for every
method that gives meshes.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import trimesh

from .errors import BenchmarkError, SequenceError
from .io import save_figure
from .names import mesh_index, mesh_name
from .sequence import Sequence, load_sequence

AXES = "xyz"
DEFAULT_FRACTIONS = (0.0, 0.05, 0.15, 0.5, 0.75)


def moving_parts(seq: Sequence) -> np.ndarray:
    """Boolean per part: does its pose change over the sequence (more than 1e-4 in any entry)?"""
    poses = seq.part_poses  # [T, P, 4, 4]
    return np.abs(poses - poses[:1]).max(axis=(0, 2, 3)) > 1e-4


def main_rotation_axis(seq: Sequence) -> int:
    """The world axis (0, 1, 2) closest to the rotation axis of the part whose pose turns most over
    the sequence (relative to frame 0); 2 (z, the dataset's up) when no part rotates."""
    if seq.part_poses is None:
        return 2
    R = seq.part_poses[:, :, :3, :3]
    rel = R @ np.swapaxes(R[:1], -1, -2)  # [T, P, 3, 3], rotation since frame 0
    cos = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    t, p = np.unravel_index(np.argmax(np.arccos(cos)), cos.shape)
    if np.arccos(cos[t, p]) < 1e-3:
        return 2
    m = rel[t, p]
    axis = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    if np.linalg.norm(axis) < 1e-6:  # a half turn: the axis is the eigenvector of eigenvalue 1
        w, v = np.linalg.eig(m)
        axis = np.real(v[:, np.argmin(np.abs(w - 1))])
    return int(np.argmax(np.abs(axis)))


def default_frames(seq: Sequence) -> list[int]:
    return [int(round(f * (len(seq.times) - 1))) for f in DEFAULT_FRACTIONS]


def meshes_from_folder(mesh_dir: Path, frames: list[int]) -> dict[int, trimesh.Trimesh]:
    """{frame: mesh} from <mesh_dir>/mesh_<frame>.ply (names.mesh_name; any zero padding); a
    missing file is a named error."""
    by_index = {mesh_index(p.name): p for p in Path(mesh_dir).glob("mesh_*.ply")}
    out = {}
    for f in frames:
        path = by_index.get(f)
        if path is None:
            raise SequenceError(f"{Path(mesh_dir) / mesh_name(f, max(frames) + 1)}: missing (no predicted mesh for frame {f})")
        out[f] = trimesh.load(path, process=False, force="mesh")
    return out


def plan_view(seq: Sequence, predicted: dict[int, trimesh.Trimesh], out: Path, n: int = 4000,
              view_axis: int | None = None, title: str | None = None) -> Path:
    """Writes the figure for the frames in `predicted` ({frame: mesh}) to `out` (PNG); view_axis
    (0, 1, 2) or None for main_rotation_axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = sorted(predicted)
    view_axis = main_rotation_axis(seq) if view_axis is None else view_axis
    axes2d = [a for a in range(3) if a != view_axis]
    moving = moving_parts(seq) if seq.part_labels is not None and seq.part_poses is not None else None
    fig, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames), 3.4), squeeze=False)
    lo, hi = seq.motion_range[0][axes2d], seq.motion_range[1][axes2d]
    pad = 0.1 * (hi - lo).max()
    for ax, f in zip(axes[0], frames):
        if not 0 <= f < len(seq.times):
            raise SequenceError(f"{seq.root}: frame {f} is outside 0..{len(seq.times) - 1}")
        gt = trimesh.Trimesh(seq.gt_vertices[f], seq.gt_faces, process=False)
        g, g_faces = trimesh.sample.sample_surface(gt, n, seed=0)
        p, _ = trimesh.sample.sample_surface(predicted[f], n, seed=0)
        colour = np.full(len(g), "0.6", dtype=object)
        if moving is not None:
            face_part = seq.part_labels[seq.gt_faces[g_faces, 0]]
            colour[moving[face_part]] = "tab:blue"
        ax.scatter(g[:, axes2d[0]], g[:, axes2d[1]], s=1, c=list(colour), linewidths=0)
        ax.scatter(p[:, axes2d[0]], p[:, axes2d[1]], s=1, c="tab:red", alpha=0.3, linewidths=0)
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal")
        ax.set_title(f"frame {f} (t = {seq.times[f]:.2f})", fontsize=9)
        ax.set_xlabel(AXES[axes2d[0]])
    axes[0][0].set_ylabel(AXES[axes2d[1]])
    fig.suptitle(f"{title or seq.name}: view along {AXES[view_axis]}, GT grey (static) / blue (moving), "
                 "prediction red", fontsize=10)
    save_figure(fig, out)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="a sequence folder (holds meta.json)")
    p.add_argument("--meshes", type=Path, required=True, help="folder of mesh_<frame>.ply")
    p.add_argument("--frames", help="comma-separated frame indices (default: at t = 0, 0.05, 0.15, 0.5, 0.75)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--axis", choices=list(AXES), help="world axis to look along (default: the main rotation axis)")
    args = p.parse_args(argv)
    try:
        seq = load_sequence(args.data)
        frames = [int(x) for x in args.frames.split(",")] if args.frames else default_frames(seq)
        if seq.gt_vertices is None:
            raise SequenceError(f"{args.data}: has no GT meshes")
        axis = AXES.index(args.axis) if args.axis else None
        print(plan_view(seq, meshes_from_folder(args.meshes, frames), args.out, view_axis=axis))
    except (BenchmarkError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
