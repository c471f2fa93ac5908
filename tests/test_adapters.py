"""Every file-format adapter on a fixture written in its format: a known motion of a known shape."""
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from baselines.formats import COORDS, from_world
from dynprim_bench.adapters import make_method
from dynprim_bench.errors import PredictionError
from dynprim_bench.export_queries import export_queries
from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
from dynprim_bench.sequence import load_sequence

TRACK = TrackingConfig(n_points=1500, seed=0)
D = np.array([0.006, 0.0, 0.008])  # |D| = 0.01


@pytest.fixture(scope="module")
def seq(tiny_door):
    return load_sequence(tiny_door)


def score(seq, name, metrics=("tracking",), **options):
    m = make_method(name, **options)
    m.fit(seq, None)
    return evaluate(seq, m, list(metrics), TRACK, MeshConfig(cd_samples=1000, emd_samples=128, n_jobs=1),
                    RenderConfig(lpips=[]), progress=False)


def gt_tracks(seq):
    from dynprim_bench.metrics.tracking import points_on_mesh, sample_surface
    fi, bary = sample_surface(seq.gt_vertices[0], seq.gt_faces, TRACK.n_points, TRACK.seed)
    return points_on_mesh(seq.gt_vertices, seq.gt_faces, fi, bary)


def test_tracks_file_with_offset(seq, tmp_path):
    path = tmp_path / "tracks.npz"
    np.savez(path, times=seq.times, points=gt_tracks(seq) + D)
    res = score(seq, "tracks", path=str(path))
    assert res.metrics["EPE"] == pytest.approx(0.01, abs=1e-9)
    assert res.metrics["delta_0.05"] == 1.0


def test_export_queries_round_trip(seq, tmp_path):
    out = export_queries(seq, tmp_path / "door.npz", TRACK)
    q = np.load(out)
    np.testing.assert_allclose(q["points"], gt_tracks(seq)[0])
    np.savez(tmp_path / "answer.npz", times=q["times"], points=np.broadcast_to(q["points"], (len(q["times"]),) + q["points"].shape))
    static = score(seq, "static")
    assert score(seq, "tracks", path=str(tmp_path / "answer.npz")).metrics["EPE"] == pytest.approx(static.metrics["EPE"])


def test_tracks_malformed_files_are_named(seq, tmp_path):
    bad = tmp_path / "bad.npz"
    np.savez(bad, times=seq.times)
    with pytest.raises(PredictionError, match=r"bad.npz: missing key\(s\) \['points'\]"):
        score(seq, "tracks", path=str(bad))
    pts = gt_tracks(seq)
    pts[2, 5, 0] = np.nan
    np.savez(bad, times=seq.times, points=pts)
    with pytest.raises(PredictionError, match="points holds NaN"):
        score(seq, "tracks", path=str(bad))
    np.savez(bad, times=seq.times, points=gt_tracks(seq)[:, :10])
    with pytest.raises(PredictionError, match="10 tracks for 1500 query points"):
        score(seq, "tracks", path=str(bad))


def test_shape_of_motion_point_major_tracks(seq, tmp_path):
    path = tmp_path / "keypoints.npz"
    np.savez(path, times=seq.times, tracks=np.transpose(gt_tracks(seq) + D, (1, 0, 2)))
    assert score(seq, "shape_of_motion", path=str(path)).metrics["EPE"] == pytest.approx(0.01, abs=1e-9)


def _write_frames(folder: Path, verts, faces, name="mesh_{i}.ply"):
    folder.mkdir(parents=True, exist_ok=True)
    for i, v in enumerate(verts):
        trimesh.Trimesh(v, faces, process=False).export(folder / name.format(i=i))


def test_mesh_sequence_consistent_offset(seq, tmp_path):
    _write_frames(tmp_path / "exact", seq.gt_vertices, seq.gt_faces)
    exact = score(seq, "mesh_sequence", ("tracking", "mesh"), path=str(tmp_path / "exact"))
    assert exact.metrics["EPE"] == pytest.approx(0.0, abs=1e-6)  # PLY stores float32
    assert exact.metrics["CD_d_1e-3"] == pytest.approx(0.0, abs=1e-9)
    d = D / 10  # |d| = 0.001: well below the gap between the door's frame and leaf
    _write_frames(tmp_path / "m", seq.gt_vertices + d, seq.gt_faces)
    res = score(seq, "mesh_sequence", ("tracking", "mesh"), path=str(tmp_path / "m"))
    assert res.metrics["EMD_d"] == pytest.approx(0.001, abs=1e-6)  # a translated copy matches point for point
    # a point bound to the shifted surface at t = 0 moves with its part's motion (A_t, b_t):
    # pred_t - gt_t = d - A_t d, so its error is |d - A_t d| (0 on the static frame)
    A, _ = _part_motion(seq)
    pts0 = gt_tracks(seq)[0]
    labels = seq.part_labels[seq.gt_faces[trimesh.proximity.closest_point(seq.gt_mesh0, pts0)[2], 0]]
    expected = np.linalg.norm(d - np.einsum("tpij,j->tpi", A, d), axis=-1)[:, labels].mean()
    assert expected > 1e-4
    assert res.metrics["EPE"] == pytest.approx(expected, abs=1e-6)


def test_mesh_sequence_inconsistent_is_not_applicable(seq, tmp_path):
    folder = tmp_path / "m"
    _write_frames(folder, seq.gt_vertices, seq.gt_faces)
    trimesh.creation.box().export(folder / "mesh_3.ply")
    res = score(seq, "mesh_sequence", ("tracking", "mesh"), path=str(folder))
    assert res.metrics["CD_d_1e-3"] is None and "consistent" in res.not_applicable["CD_d_1e-3"]
    assert res.metrics["EPE"] is None


def test_dgmesh_meshes_in_the_transforms_world_score_zero_by_default(seq, tmp_path):
    # DG-Mesh writes dynamic_mesh/frame_{i}.ply in the world of transforms_*.json (Z-up here), so
    # the GT written that way scores 0 with no axis option (times given exactly: DG-Mesh's own
    # frame i is at i/N, ours at i/(n-1)).
    import json
    _write_frames(tmp_path / "model" / "dynamic_mesh", seq.gt_vertices, seq.gt_faces, name="frame_{i}.ply")
    times = tmp_path / "times.json"
    times.write_text(json.dumps({f"frame_{i}.ply": float(t) for i, t in enumerate(seq.times)}))
    res = score(seq, "dgmesh", ("mesh",), path=str(tmp_path / "model"), times=str(times))
    assert res.metrics["CD_d_1e-3"] == pytest.approx(0.0, abs=1e-12) and res.metrics["EMD_d"] == pytest.approx(0.0, abs=1e-12)
    yup = score(seq, "dgmesh", ("mesh",), path=str(tmp_path / "model"), times=str(times), coords="yup")
    assert yup.metrics["CD_d_1e-3"] > 10  # the old default rotated these meshes away


def test_dgmesh_yup_frames_paired_by_index(seq, tmp_path):
    # coords=yup undoes DG-Mesh's evaluation-time rotation (x, y, z) -> (x, z, -y).
    # Write the canonical mesh at every frame: the answer must equal the `static` baseline's.
    assert np.allclose(from_world(np.array([[1.0, 2.0, 3.0]]), "yup"), [[1.0, 3.0, -2.0]])
    n = 12  # frame_10 sorts before frame_2: the adapter pairs by index and warns
    v = from_world(np.broadcast_to(seq.gt_vertices[0], (n,) + seq.gt_vertices.shape[1:]), "yup")
    _write_frames(tmp_path / "model" / "dynamic_mesh", v, seq.gt_faces, name="frame_{i}.ply")
    with pytest.warns(UserWarning, match="lexicographic"):
        res = score(seq, "dgmesh", path=str(tmp_path / "model"), coords="yup")
    assert res.metrics["EPE"] == pytest.approx(score(seq, "static").metrics["EPE"], abs=1e-9)


def _part_motion(seq):
    """Per-part rigid transforms from the canonical frame to each time: A_t, b_t with x_t = A_t x_0 + b_t."""
    P = seq.part_poses
    A = P[:, :, :3, :3] @ np.linalg.inv(P[0])[None, :, :3, :3]
    b = P[:, :, :3, 3] - np.einsum("tpij,pj->tpi", A, P[0][:, :3, 3])
    return A, b


def test_spgs_superpoints_from_part_motion(seq, tmp_path):
    pts0 = gt_tracks(seq)[0]  # SP-GS canonical Gaussians: exactly the query points
    labels = seq.part_labels[seq.gt_faces[__import__("trimesh").proximity.closest_point(seq.gt_mesh0, pts0)[2], 0]]
    A, b = _part_motion(seq)
    dr = Rotation.from_matrix(A.reshape(-1, 3, 3)).as_rotvec().reshape(A.shape[:2] + (3,))
    it = tmp_path / "model"
    (it / "point_cloud" / "iteration_7").mkdir(parents=True)
    (it / "deform" / "iteration_7").mkdir(parents=True)
    trimesh.PointCloud(pts0).export(it / "point_cloud" / "iteration_7" / "point_cloud.ply")
    shifted = b.copy()
    shifted[1:] += D  # every frame but the canonical one is off by D
    torch.save([{}, {"p2sp": torch.tensor(labels), "sp_delta_r": torch.tensor(dr), "sp_delta_t": torch.tensor(shifted)}],
               it / "deform" / "iteration_7" / "deform.pth")
    res = score(seq, "spgs", path=str(it))
    # each query point binds to its own Gaussian at t_c, then is off by |D| at every other time
    expected = 0.01 * (len(seq.times) - 1) / len(seq.times)
    assert res.metrics["EPE"] == pytest.approx(expected, abs=1e-6)
    torch.save([{}, {"p2sp": torch.tensor(labels)}], it / "deform" / "iteration_7" / "deform.pth")
    with pytest.raises(PredictionError, match="lacks"):
        score(seq, "spgs", path=str(it))


def test_spgs_reads_the_training_times_it_saved(seq, tmp_path):
    pts0 = gt_tracks(seq)[0]
    labels = seq.part_labels[seq.gt_faces[trimesh.proximity.closest_point(seq.gt_mesh0, pts0)[2], 0]]
    A, b = _part_motion(seq)
    keep = np.arange(0, len(seq.times), 2)  # trained on every other frame: times 0, 2/7, 4/7, 6/7, not i/(F-1)
    dr = Rotation.from_matrix(A[keep].reshape(-1, 3, 3)).as_rotvec().reshape((len(keep),) + A.shape[1:2] + (3,))
    it = tmp_path / "model"
    (it / "point_cloud" / "iteration_1").mkdir(parents=True)
    (it / "deform" / "iteration_1").mkdir(parents=True)
    trimesh.PointCloud(pts0).export(it / "point_cloud" / "iteration_1" / "point_cloud.ply")
    state = {"p2sp": torch.tensor(labels), "sp_delta_r": torch.tensor(dr), "sp_delta_t": torch.tensor(b[keep]),
             "train_times": torch.tensor(seq.times[keep])}
    torch.save([{}, state], it / "deform" / "iteration_1" / "deform.pth")
    res = score(seq, "spgs", path=str(it))
    np.testing.assert_allclose(res.per_frame["EPE"][keep], 0.0, atol=1e-6)  # exact at the trained times
    torch.save([{}, {**state, "train_times": torch.tensor(seq.times[keep][:-1])}], it / "deform" / "iteration_1" / "deform.pth")
    with pytest.raises(PredictionError, match="train_times has 3 values"):
        score(seq, "spgs", path=str(it))


def test_movingparts_normalised_part_slots(seq, tmp_path):
    pts0 = gt_tracks(seq)[0]
    labels = seq.part_labels[seq.gt_faces[trimesh.proximity.closest_point(seq.gt_mesh0, pts0)[2], 0]]
    centre, half = seq.motion_range.mean(0), np.ptp(seq.motion_range, axis=0).max() / 2 + 0.1
    lo, hi = centre - half, centre + half  # a cubic scene box keeps the normalisation a similarity
    s = 1 / half  # normalised x_n = s (x - lo) - 1
    A, b = _part_motion(seq)
    # world x_t = A x_0 + b  =>  normalised n_t = A n_0 + A (s lo + 1) + s b - (s lo + 1) = R_f^T n_0 + t_f
    canon_n = s * (pts0 - lo) - 1
    R_f = np.transpose(A, (0, 1, 3, 2))
    t_f = np.einsum("tpij,j->tpi", A, s * lo + 1) + s * b - (s * lo + 1)
    t_f[1:] += s * D  # every frame but the canonical one is off by D (in world units)
    np.savez(tmp_path / "parts.npz", times=seq.times, R=R_f, t=t_f, scene_min=lo, scene_max=hi,
             canonical_points=canon_n, canonical_labels=labels)
    res = score(seq, "movingparts", path=str(tmp_path / "parts.npz"))
    assert res.metrics["EPE"] == pytest.approx(0.01 * (len(seq.times) - 1) / len(seq.times), abs=1e-6)


def test_unknown_coords_is_named(seq, tmp_path):
    path = tmp_path / "tracks.npz"
    np.savez(path, times=seq.times, points=gt_tracks(seq))
    with pytest.raises(PredictionError, match="unknown coords='xup'"):
        score(seq, "tracks", path=str(path), coords="xup")
    assert set(COORDS) >= {"zup", "yup"}
