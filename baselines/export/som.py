"""Shape of Motion (Wang et al. 2024, github.com/vye16/shape-of-motion) -> our tracks file.

SoM's own output for tracking (`keypoints.npz`: 2D keypoints per time pair) cannot carry our query
points, so this asks its model: every foreground Gaussian moves by its blend of SE(3) motion
bases, `SceneModel.compute_transforms(ts)` (flow3d/scene_model.py) -> [G, T, 3, 4]; each query
point rides the foreground Gaussian nearest to it at the canonical frame (`follow_anchors`);
points nearest a background Gaussian stay put. The checkpoint is loaded as SoM's
run_rendering.py / run_video.py do: `SceneModel.init_from_state_dict(torch.load(ckpt)["model"])`.
SoM frame i is our train frame i (train it on our frames in order, with our cameras, so that its
world is ours).

    python baselines/export/som.py --repo <shape-of-motion checkout> --ckpt <work_dir>/checkpoints/last.ckpt \
        --queries queries/door.npz --out som_door.npz
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import follow_anchors, import_peer, load_queries, parse_args, write_tracks  # noqa: E402


def main(argv=None) -> int:
    args = parse_args(__doc__, argv, ("--ckpt", "<work_dir>/checkpoints/last.ckpt"), "a shape-of-motion checkout")
    import numpy as np
    import torch
    SceneModel = import_peer("flow3d.scene_model", args.repo).SceneModel

    q = load_queries(args.queries)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    model = SceneModel.init_from_state_dict(torch.load(args.ckpt, map_location=device)["model"]).to(device)
    T, c = len(q["times"]), q["canonical_index"]
    with torch.no_grad():
        ts = torch.arange(T, device=device)
        fg = model.compute_transforms(ts).cpu().numpy()  # [G, T, 3, 4]
        anchors = model.compute_poses_fg(ts[c:c + 1])[0][:, 0].cpu().numpy()
        if model.has_bg:
            bg_means = model.compute_poses_bg()[0].cpu().numpy()
            still = np.broadcast_to(np.concatenate([np.eye(3), np.zeros((3, 1))], 1), (len(bg_means), T, 3, 4))
            anchors, fg = np.concatenate([anchors, bg_means]), np.concatenate([fg, still])
    write_tracks(args.out, q["times"], follow_anchors(q["points"], anchors, fg, c))
    print(f"wrote {args.out}: {len(q['points'])} points x {T} times")
    return 0


if __name__ == "__main__":
    sys.exit(main())
