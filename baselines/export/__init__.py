"""Export scripts that bridge published methods to the `tracks` adapter.

Each runs inside that method's own environment (its repository on sys.path, its checkpoint, its
GPU), asks its own model where the points of `python -m dynprim_bench.export_queries` go, and
writes `times [T]` + `points [T, N, 3]`, scored with `method=tracks method.path=<file>`:

    python baselines/export/som.py       --repo shape-of-motion --ckpt <work>/checkpoints/last.ckpt --queries queries/door.npz --out som_door.npz
    python baselines/export/dgmesh.py    --repo DG-Mesh/dgmesh --model <output>/<run> --queries queries/door.npz --out dgmesh_door.npz
    python baselines/export/movingparts.py --repo MovingParts --ckpt <log>/<exp>.th --queries queries/door.npz --out mp_door.npz

Only numpy is needed from here (`common.py`, tested in tests/test_export.py); the peer's own
modules are imported inside `main()`. These scripts cannot run on a machine without the peers'
CUDA builds, so only their pure parts are tested here.
"""
