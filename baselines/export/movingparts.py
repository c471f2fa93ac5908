"""MovingParts (Yang et al. 2024, github.com/SilenKZYoung/MovingParts) -> our tracks file.

MovingParts' own per-slot export computes R, t on an 11-time grid and writes no per-point motion;
its model answers any point: in model.py, `time_nerf.back_deform(xyz, times)[0]` maps a point at
time t to canonical space (Eulerian view) and `time_nerf.forw_deform(xyz_cnc, times)[3]` maps it
forward (Lagrangian view), both in the scene box normalised by `normalize_xyz` /
`denormalize_xyz`. The checkpoint is loaded as its train.py `test()` does:
`ckpt = torch.load(path); model.time_nerf(xyz_min, xyz_max, near_far, num_voxels_feat,
num_voxels_motn, logfile, device, Namespace(**ckpt['kwargs'])).load(ckpt)`. Times are the
transforms' `time`, as ours.

    python baselines/export/movingparts.py --repo <MovingParts> --ckpt <log>/<exp>.th \
        --queries queries/door.npz --out mp_door.npz
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import import_peer, load_queries, parse_args, write_tracks  # noqa: E402


def main(argv=None) -> int:
    args = parse_args(__doc__, argv, ("--ckpt", "<log>/<exp>.th written by its train.py"), "a MovingParts checkout")
    from argparse import Namespace

    import numpy as np
    import torch
    mp = import_peer("model", args.repo)

    q = load_queries(args.queries)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    ckpt = torch.load(args.ckpt, map_location=device)
    kw = ckpt["kwargs"]
    net = mp.time_nerf(kw["xyz_min"], kw["xyz_max"], kw["near_far"], kw["num_voxels_feat"], kw["num_voxels_motn"],
                       str(Path(args.ckpt).with_name("log_export.log")), device, Namespace(**kw)).to(device)
    net.load(ckpt)
    x = net.normalize_xyz(torch.tensor(q["points"], dtype=torch.float32, device=device))
    tracks = []
    with torch.no_grad():
        canonical = net.back_deform(x, torch.full((len(x), 1), q["canonical_time"], device=device))[0]
        for t in q["times"]:
            moved = net.forw_deform(canonical, torch.full((len(x), 1), float(t), device=device), training=False)[3]
            tracks.append(net.denormalize_xyz(moved).cpu().numpy())
    write_tracks(args.out, q["times"], np.stack(tracks))
    print(f"wrote {args.out}: {len(x)} points x {len(tracks)} times")
    return 0


if __name__ == "__main__":
    sys.exit(main())
