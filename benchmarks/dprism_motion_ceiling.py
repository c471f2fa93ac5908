"""What D-Prism's representation can reach with the right motion: take a finished run, assign each
primitive to the GT part it lies on at a reference frame, fit the deformation network directly to
that part's GT rigid motion (shapes, canonical state and Gaussians unchanged), and score tracking;
optionally continue image-only training from there and score again.

    python benchmarks/dprism_motion_ceiling.py --data data/door --run runs/dprism/door [--continue-iters 600]

The run must have been made with the default configuration (the one `method=dprism` uses), or
with the D-Prism options given as JSON: `--options '{"model": {"gs_neighbours": "shape"}}'`.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from dynprim_bench.adapters import make_method
from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
from dynprim_bench.metrics import geometry
from dynprim_bench.sequence import load_sequence
from method.rotation import rotation_6d_to_matrix

FRAMES_SHOWN = (0.0, 0.075, 0.15, 0.5, 1.0)


def part_motion_targets(seq, model, ref: int) -> torch.Tensor:
    """Target primitive poses [T, K, 4, 4]: each primitive keeps its pose relative to the GT part
    nearest to its centre at frame `ref` (G_p(t) G_p(ref)^-1 P_k(ref))."""
    with torch.no_grad():
        P_ref = model.primitive_poses(float(seq.times[ref])).numpy().astype(np.float64)
    verts = seq.gt_vertices[ref]
    parts = [int(np.argmin([np.linalg.norm(verts[seq.part_labels == p] - P[:3, 3], axis=1).min()
                            for p in range(seq.n_parts)])) for P in P_ref]
    G = seq.part_poses
    return torch.tensor(np.stack([G[:, p] @ np.linalg.inv(G[ref, p]) @ P for p, P in zip(parts, P_ref)], 1),
                        dtype=torch.float32)


def fit_network(model, times, target: torch.Tensor, steps: int, seed: int = 0) -> None:
    """L1 on posed centres and rotation matrices, one random time per step (Adam 1e-3, 1e-4 for the last quarter)."""
    opt = torch.optim.Adam(model.deform.parameters(), lr=1e-3, eps=1e-15)
    rng = np.random.default_rng(seed)
    for it in range(steps):
        if it == 3 * steps // 4:
            for group in opt.param_groups:
                group["lr"] = 1e-4
        i = int(rng.integers(len(times)))
        T, rot6d, _, _ = model.pose_params(float(times[i]))
        loss = (T - target[i, :, :3, 3]).abs().mean() + (rotation_6d_to_matrix(rot6d) - target[i, :, :3, :3]).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()


def report(tag: str, seq, method) -> None:
    method.refresh_alive()
    frames = [int(round(t * (len(seq.times) - 1))) for t in FRAMES_SHOWN]
    verts, faces = method.meshes(seq.times[frames])  # what the harness scores
    cds = [1e3 * geometry.chamfer_distance(geometry.surface_points(v, faces, 5000, 0),
                                           geometry.surface_points(seq.gt_vertices[f], seq.gt_faces, 5000, 0))
           for v, f in zip(verts, frames)]
    res = evaluate(seq, method, ["tracking"], TrackingConfig(), MeshConfig(), RenderConfig(lpips=[]), progress=False)
    shown = ", ".join(f"t={seq.times[f]:.2f}: {c:.2f}" for f, c in zip(frames, cds))
    print(f"{tag:28s} EPE {res.metrics['EPE']:.4f}  delta_0.05 {res.metrics['delta_0.05']:.4f}  "
          f"delta_0.10 {res.metrics['delta_0.10']:.4f}  CD_d 1e-3 ({shown})")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--run", type=Path, required=True, help="work folder of a finished default dprism run")
    p.add_argument("--ref-time", type=float, default=0.5, help="frame whose primitive-to-part assignment is used")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--continue-iters", type=int, default=0, help="image-only main-stage iterations afterwards")
    p.add_argument("--options", type=json.loads, default={}, help="D-Prism options the run was made with (JSON)")
    args = p.parse_args()
    seq = load_sequence(args.data)
    method = make_method("dprism", progress=False, seed=0, **args.options)
    method.fit(seq, args.run)  # loads the finished run
    report("trained", seq, method)
    model = method.trainer.model
    ref = int(round(args.ref_time * (len(seq.times) - 1)))
    fit_network(model, seq.times, part_motion_targets(seq, model, ref), args.steps)
    report("on the GT part motion", seq, method)
    if args.continue_iters:
        tr = method.trainer
        tr.iteration = tr.cfg.train.warmup_iters + tr.cfg.train.main_iters // 2  # past L_trans
        tr.build_optimizer()  # a fresh Adam for the main stage
        for _ in range(args.continue_iters):
            tr.step()
        report(f"+{args.continue_iters} image iterations", seq, method)


if __name__ == "__main__":
    main()
