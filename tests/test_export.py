"""The export scripts' pure parts (baselines/export/common.py): the query file they read, the
rigid ride on a peer's anchors, and the tracks file they write, read back by the tracks adapter."""
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dynprim_bench.adapters import make_method
from dynprim_bench.export_queries import export_queries
from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
from dynprim_bench.metrics.tracking import points_on_mesh
from dynprim_bench.sequence import load_sequence

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "baselines" / "export"))
import common  # noqa: E402

TRACK = TrackingConfig(n_points=1200, seed=0)


def test_queries_to_tracks_round_trip_scores_zero(tiny_door, tmp_path):
    seq = load_sequence(tiny_door)
    q = common.load_queries(export_queries(seq, tmp_path / "door.npz", TRACK))
    assert q["points"].shape == (1200, 3) and q["canonical_index"] == 0 and len(q["times"]) == len(seq.times)
    with np.load(tmp_path / "door.npz") as data:  # a peer answering with the GT motion of the same points
        tracks = points_on_mesh(seq.gt_vertices, seq.gt_faces, data["face_index"], data["barycentric"])
    out = common.write_tracks(tmp_path / "answer.npz", q["times"], tracks)
    assert not list(tmp_path.glob(".*.tmp"))
    method = make_method("tracks", path=str(out))
    method.fit(seq, None)
    res = evaluate(seq, method, ["tracking"], TRACK, MeshConfig(), RenderConfig(lpips=[]), progress=False)
    assert res.metrics["EPE"] == pytest.approx(0.0, abs=1e-12) and res.metrics["delta_0.05"] == 1.0


def test_follow_anchors_rides_the_nearest_anchor_rigidly():
    T = 5
    still = np.broadcast_to(np.concatenate([np.eye(3), np.zeros((3, 1))], 1), (T, 3, 4))
    hinge = np.zeros((T, 3, 4))  # rotation about z through the pivot (1, 0, 0), angle 0.3 t, from the rest pose
    for t in range(T):
        R = Rotation.from_rotvec([0, 0, 0.3 * t]).as_matrix()
        hinge[t] = np.concatenate([R, (np.array([1.0, 0, 0]) - R @ [1.0, 0, 0])[:, None]], 1)
    anchors_rest = np.array([[0.0, 0, 0], [2.0, 0, 0]])
    transforms = np.stack([still, hinge])
    c = 2  # canonical frame: the anchors and points are given where they are at frame 2
    anchors = np.stack([anchors_rest[0], hinge[c, :, :3] @ anchors_rest[1] + hinge[c, :, 3]])
    points = np.array([[0.1, 0.0, 0.0], anchors[1] + [0.0, 0.0, 0.2]])
    moved = common.follow_anchors(points, anchors, transforms, c)
    assert np.allclose(moved[:, 0], points[0])  # the still anchor's point never moves
    for t in range(T):
        R = Rotation.from_rotvec([0, 0, 0.3 * (t - c)]).as_matrix()
        assert np.allclose(moved[t, 1], R @ (points[1] - [1.0, 0, 0]) + [1.0, 0, 0])


def test_bad_query_files_and_answers_are_named(tmp_path):
    with pytest.raises(SystemExit, match="no query file"):
        common.load_queries(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", points=np.zeros((3, 3)))
    with pytest.raises(SystemExit, match="missing canonical_time, canonical_index, times"):
        common.load_queries(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="NaN"):
        common.write_tracks(tmp_path / "a.npz", [0.0], np.full((1, 2, 3), np.nan))
    with pytest.raises(ValueError, match=r"\[T, N, 3\]"):
        common.write_tracks(tmp_path / "a.npz", [0.0, 1.0], np.zeros((1, 2, 3)))
    assert not (tmp_path / "a.npz").exists()


@pytest.mark.parametrize("script", ["som", "dgmesh", "movingparts"])
def test_scripts_outside_the_peers_environment_say_so(script, tmp_path):
    import subprocess
    model_flag = "--model" if script == "dgmesh" else "--ckpt"
    run = subprocess.run([sys.executable, f"baselines/export/{script}.py", "--repo", str(tmp_path), model_flag, "x",
                          "--queries", "q.npz", "--out", str(tmp_path / "o.npz")],
                         capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert run.returncode != 0 and "cannot import" in run.stderr and "Traceback" not in run.stderr
    assert not (tmp_path / "o.npz").exists()
