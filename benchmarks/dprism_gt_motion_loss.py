"""Is the true motion a minimum of a trained D-Prism model's image loss? A diagnostic that reads GT.

Each primitive whose Gaussians lie (at t = 0, by the nearest point of the GT surface) for more than --share on one
moving part is moved by that part's GT motion from t = 0, the others keep their learned motion.
L_gs + L_mask on every --every-th training frame is printed per fifth of the sequence, with the
part's GT turn there, for three states: as trained, the carriers so moved, and the carriers held
at their t = 0 pose. Even a well-tracked run scores "moved" above "as trained" (its primitives'
learned motions fit their imperfect shapes); the telling comparison is "moved" against "held":
where holding still costs less than the true motion, the image loss favours the static state.

    python benchmarks/dprism_gt_motion_loss.py --data data/rubiks_cube --run runs/dprism/rubiks_cube
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch


def carriers(seq, model, share: float, rel: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """(carrier [K]: the moving part each primitive carries, -1 for none; the moving parts, those
    whose motion from t = 0, rel [T, P, 4, 4], is not the identity). A
    primitive carries a part when more than `share` of its Gaussians (at t = 0) lie nearest that
    part's GT surface: the nearest surface point, not the nearest vertex, since parts meshed more
    finely would win (the door's frame has 28 vertices, its leaf 2,934)."""
    import trimesh
    from scipy.spatial import cKDTree

    with torch.no_grad():
        posed = model.pose(float(seq.times[0]))
        centres = model.gaussians.centres(posed.vertices, model.prims.faces).numpy()
    samples, faces = trimesh.sample.sample_surface(seq.gt_mesh0, 200_000, seed=0)
    part = seq.part_labels[seq.gt_faces[faces, 0]][cKDTree(samples).query(centres)[1]]
    prim = model.gaussians.primitive.numpy()
    moving = [q for q in range(seq.n_parts) if np.abs(rel[:, q] - np.eye(4)).max() > 1e-6]
    carrier = np.full(model.prims.n_primitives, -1)
    for k in range(model.prims.n_primitives):
        shares = np.bincount(part[prim == k], minlength=seq.n_parts) / max((prim == k).sum(), 1)
        if shares.max() > share and int(shares.argmax()) in moving:
            carrier[k] = int(shares.argmax())
    return carrier, moving


def carrier_parser(description: str, every: int) -> argparse.ArgumentParser:
    """The command line of the scripts that follow a trained run's carriers."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--run", type=Path, required=True, help="a run folder with checkpoint.pt")
    p.add_argument("--options", default="{}", help="the run's own D-Prism options, JSON (the checkpoint is refused otherwise)")
    p.add_argument("--share", type=float, default=0.9)
    p.add_argument("--every", type=int, default=every)
    return p


def load_trained(args):
    """(sequence, trainer resumed from args.run); a clear exit where the run or the part poses are missing."""
    if not (args.run / "checkpoint.pt").is_file():
        raise SystemExit(f"{args.run}: no checkpoint.pt")
    from dynprim_bench.sequence import load_sequence
    from method.adapter import DPrismMethod

    seq = load_sequence(args.data)
    if seq.part_poses is None:
        raise SystemExit(f"{args.data}: no gt/parts.npz (part poses)")
    trainer = DPrismMethod(progress=False, **json.loads(args.options)).make_trainer(seq, args.run)
    trainer.try_resume()
    return seq, trainer


def main() -> None:
    args = carrier_parser(__doc__.split("\n\n")[0], every=4).parse_args()
    from method import losses
    from method.model import Posed
    from method.rotation import matrix_to_rotation_6d, rotation_6d_to_matrix

    seq, trainer = load_trained(args)
    weights = trainer.cfg.loss
    model, data = trainer.model.eval(), trainer.data
    rel = seq.part_poses @ np.linalg.inv(seq.part_poses[0])[None]  # [T, P, 4, 4] each part's motion from t = 0
    with torch.no_grad():
        posed = model.pose(float(seq.times[0]))
    carrier, moving = carriers(seq, model, args.share, rel)
    for q in moving:
        print(f"{seq.part_names[q]}: carried by primitives {np.nonzero(carrier == q)[0].tolist()}")
    rows = []
    with torch.no_grad():
        for i in range(0, len(data.times), args.every):
            t = float(data.times[i])
            ti = seq.time_index(t)
            learned = model.pose(t)
            T, r6 = learned.T.clone(), learned.rot6d.clone()
            T_held, r6_held = learned.T.clone(), learned.rot6d.clone()
            for q in moving:
                sel = torch.tensor(carrier == q)
                M = torch.tensor(rel[ti, q], dtype=torch.float32)
                T0, R0 = posed.T[sel], rotation_6d_to_matrix(posed.rot6d[sel])
                T[sel], r6[sel] = T0 @ M[:3, :3].T + M[:3, 3], matrix_to_rotation_6d(M[:3, :3] @ R0)
                T_held[sel], r6_held[sel] = posed.T[sel], posed.rot6d[sel]
            moved = Posed(T, r6, learned.dT, learned.dR, model.prims.world_vertices(T, r6))
            held = Posed(T_held, r6_held, learned.dT, learned.dR, model.prims.world_vertices(T_held, r6_held))
            loss = []
            for state in (learned, moved, held):
                out = model.render(data.cameras[i], t, trainer.bg, backend=trainer.backend, posed=state)
                loss.append(float(losses.loss_gs(out["rgb"], data.images[i], weights.ssim)
                                  + weights.mask * losses.loss_mask(out["mask"], data.masks[i])))
            turn = max(np.degrees(np.arccos(np.clip((np.trace(rel[ti, q, :3, :3]) - 1) / 2, -1, 1))) for q in moving) if moving else 0.0
            rows.append((t, turn, *loss))
    rows = np.array(rows)
    print("t range | largest GT turn (deg) | L_gs + L_mask as trained | carriers moved by GT motion | carriers held at t = 0")
    fifth = np.minimum((rows[:, 0] * 5).astype(int), 4)  # t = 1 joins the last fifth
    for b in np.unique(fifth):
        s = fifth == b
        print(f"[{b / 5:.1f}, {(b + 1) / 5:.1f}) | {rows[s, 1].min():.0f}-{rows[s, 1].max():.0f} | "
              + " | ".join(f"{rows[s, c].mean():.4f}" for c in (2, 3, 4)))
    print("all | - | " + " | ".join(f"{rows[:, c].mean():.4f}" for c in (2, 3, 4)))


if __name__ == "__main__":
    main()
