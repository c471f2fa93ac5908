"""DG-Mesh (Liu et al. 2024, github.com/Isabella98Liu/DG-Mesh) -> our tracks file.

DG-Mesh writes meshes, not tracks; its meshes change topology per frame, so they cannot carry
points either. Its two deformation networks can: `deform_back` maps a deformed point at time t to
canonical space (canonical = x + d_xyz, as `query_color` in dgmesh/utils/renderer.py does) and
`deform` maps canonical points forward (deformed = x + d_xyz, as render_test.py does). Both are
`scene.DeformModelNormal` (dgmesh/scene/deform_model.py) loaded with `load_weights(model_path)`;
`step(xyz, time)` returns (d_xyz, d_rotation, d_scaling, d_normal). Time is the frame's
`time` in transforms_*.json, which is ours. Build the models with the `is_blender` / `is_6dof`
of the run's config (D-NeRF-style synthetic data: is_blender true).

    python baselines/export/dgmesh.py --repo <DG-Mesh>/dgmesh --model <output>/<run> \
        --queries queries/door.npz --out dgmesh_door.npz [--is-6dof]
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import import_peer, load_queries, parse_args, write_tracks  # noqa: E402


def main(argv=None) -> int:
    args = parse_args(__doc__, argv, ("--model", "the run's model_path (holds deform/ and deform_back/)"),
                      "the dgmesh/ folder of a DG-Mesh checkout",
                      (("--is-6dof", "the run used is_6dof"), ("--not-blender", "the run used is_blender false")))
    import numpy as np
    import torch
    DeformModelNormal = import_peer("scene", args.repo).DeformModelNormal

    q = load_queries(args.queries)
    nets = {}
    for name in ("deform", "deform_back"):
        nets[name] = DeformModelNormal(is_blender=not args.not_blender, is_6dof=args.is_6dof, model_name=name)
        nets[name].load_weights(args.model, iteration=-1)
    x = torch.tensor(q["points"], dtype=torch.float32, device="cuda")
    tracks = []
    with torch.no_grad():
        t_c = torch.full((len(x), 1), q["canonical_time"], device="cuda")
        canonical = x + nets["deform_back"].step(x, t_c)[0]
        for t in q["times"]:
            time_input = torch.full((len(x), 1), float(t), device="cuda")
            tracks.append((canonical + nets["deform"].step(canonical, time_input)[0]).cpu().numpy())
    write_tracks(args.out, q["times"], np.stack(tracks))
    print(f"wrote {args.out}: {len(x)} points x {len(tracks)} times")
    return 0


if __name__ == "__main__":
    sys.exit(main())
