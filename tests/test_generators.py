import hashlib
import json
import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import trimesh

from conftest import build_tiny
from dynprim_bench.names import SCHEMA_VERSION
from generators.build import main as build_main
from generators.objects import OBJECTS, build_asset
from generators.partnet import load_articulated


@pytest.mark.parametrize("name", OBJECTS)
def test_every_object_builds_tiny(tmp_path, name):
    root = build_tiny(tmp_path, name, frames=4, resolution=32, test_views=1, val_views=1)
    meta = json.loads((root / "meta.json").read_text())
    assert meta["object"] == name and meta["schema_version"] == SCHEMA_VERSION == "1.1"
    assert meta["camera_path"]["regime"] == "hemisphere" and meta["emf"]["omega_deg_per_frame"] > 20
    assert meta["frames"] == {"train": 4, "test": 1, "val": 1}
    assert meta["render"]["platform"] in ("egl", "osmesa")
    for f in ("asset/mobility.urdf", "asset/semantics.txt", "asset/bounding_box.json", "asset/meta.json",
              "points3d.ply", "preview.gif", "gt/parts.npz", "gt/mesh_003.ply", "train/r_003.png", "test/r_000.png"):
        assert (root / f).is_file(), f
    lo, hi = np.array(meta["motion_range"]["min"]), np.array(meta["motion_range"]["max"])
    rest = build_asset(name)
    ext = np.ptp(np.vstack([l.mesh.vertices for l in rest.links if l.mesh is not None]), axis=0)
    assert ext.max() == pytest.approx(1.0)  # unit-size objects
    assert np.all(hi > lo)
    alpha = iio.imread(root / "train" / "r_000.png")[..., 3]
    assert 0.01 < (alpha > 0).mean() < 0.9  # the object is in view and not filling the frame


def test_door_leaf_follows_script_and_frame_stays(tiny_door):
    parts = np.load(tiny_door / "gt" / "parts.npz")
    names = list(parts["part_names"])
    poses, times = parts["part_poses"], parts["times"]
    expected = build_asset("door").motion.qpos(["door_hinge"], times)[:, 0]
    leaf = poses[:, names.index("leaf")]
    angle = np.arctan2(leaf[:, 1, 0], leaf[:, 0, 0])
    np.testing.assert_allclose(angle, expected, atol=1e-5)
    assert expected.max() > 1.5  # the door really swings
    np.testing.assert_allclose(leaf[:, :3, 2], np.tile([0, 0, 1.0], (len(times), 1)), atol=1e-6)  # about z
    hinge = build_asset("door").joints[0].origin
    np.testing.assert_allclose(leaf[:, :3, 3], np.tile(hinge, (len(times), 1)), atol=1e-5)  # pivot fixed
    frame = poses[:, names.index("frame")]
    np.testing.assert_allclose(frame, np.tile(np.eye(4), (len(times), 1, 1)), atol=1e-6)


def test_rubiks_top_layer_turns_full_circle(tmp_path):
    root = build_tiny(tmp_path, "rubiks_cube", frames=9, resolution=32, test_views=1, val_views=1)
    parts = np.load(root / "gt" / "parts.npz")
    top = parts["part_poses"][:, list(parts["part_names"]).index("top_layer")]
    angle = np.unwrap(np.arctan2(top[:, 1, 0], top[:, 0, 0]))
    assert angle[0] == pytest.approx(0, abs=1e-5) and angle[-1] == pytest.approx(2 * np.pi, abs=1e-4)
    assert np.all(np.diff(angle) > 0)


def test_gt_meshes_share_faces_and_labels(tiny_door):
    meshes = [trimesh.load(p, process=False) for p in sorted((tiny_door / "gt").glob("mesh_*.ply"))]
    assert len(meshes) == 8
    for m in meshes[1:]:
        np.testing.assert_array_equal(m.faces, meshes[0].faces)
    labels = np.load(tiny_door / "gt" / "parts.npz")["part_labels"]
    assert labels.shape == (len(meshes[0].vertices),)
    frame_vertices = labels == 0
    np.testing.assert_allclose(meshes[0].vertices[frame_vertices], meshes[-1].vertices[frame_vertices], atol=1e-6)
    assert np.abs(meshes[0].vertices[~frame_vertices] - meshes[4].vertices[~frame_vertices]).max() > 0.1


def _load_blender(basedir: Path):
    """D-NeRF's load_blender conventions (load_blender.py), restated: images by file_path + '.png',
    poses from transform_matrix, times from frame['time'], focal from camera_angle_x."""
    out = {}
    for s in ("train", "val", "test"):
        meta = json.loads((basedir / f"transforms_{s}.json").read_text())
        imgs, poses, times = [], [], []
        for t, frame in enumerate(meta["frames"]):
            imgs.append(iio.imread(os.path.join(basedir, frame["file_path"] + ".png")))
            poses.append(np.array(frame["transform_matrix"]))
            times.append(frame["time"] if "time" in frame else float(t) / (len(meta["frames"]) - 1))
        assert times[0] == 0 or s != "train", "Time must start at 0"
        imgs = (np.array(imgs) / 255.0).astype(np.float32)
        H, W = imgs[0].shape[:2]
        focal = 0.5 * W / np.tan(0.5 * float(meta["camera_angle_x"]))
        out[s] = (imgs, np.array(poses).astype(np.float32), np.array(times), H, W, focal)
    return out


def _project(points, c2w, focal, H, W):
    w2c = np.linalg.inv(c2w)
    cam = points @ w2c[:3, :3].T + w2c[:3, 3]
    return np.c_[W / 2 + focal * cam[:, 0] / -cam[:, 2], H / 2 - focal * cam[:, 1] / -cam[:, 2]], -cam[:, 2]


def test_dnerf_reader_loads_output(tiny_door):
    data = _load_blender(tiny_door)
    imgs, poses, times, H, W, focal = data["train"]
    assert imgs.shape == (8, 64, 64, 4) and poses.shape == (8, 4, 4)
    np.testing.assert_allclose(times, np.arange(8) / 7)
    assert data["test"][0].shape[0] == 2 and data["val"][0].shape[0] == 1
    verts = trimesh.load(tiny_door / "gt" / "mesh_000.ply", process=False).vertices
    uv, depth = _project(verts.mean(0, keepdims=True), poses[0].astype(np.float64), focal, H, W)
    u, v = np.round(uv[0]).astype(int)
    assert depth[0] > 0 and imgs[0][v, u, 3] == 1.0  # the object's centre lands on the mask


def test_cameras_above_base_and_looking_at_object(tiny_door):
    meta = json.loads((tiny_door / "meta.json").read_text())
    base_z = meta["motion_range"]["min"][2]
    centre = (np.array(meta["motion_range"]["min"]) + meta["motion_range"]["max"]) / 2
    for split in ("train", "val", "test"):
        for frame in json.loads((tiny_door / f"transforms_{split}.json").read_text())["frames"]:
            c2w = np.array(frame["transform_matrix"])
            eye, forward = c2w[:3, 3], -c2w[:3, 2]
            assert eye[2] > base_z + 0.5
            to_object = (centre - eye) / np.linalg.norm(centre - eye)
            assert np.degrees(np.arccos(np.clip(forward @ to_object, -1, 1))) < 8.0
            np.testing.assert_allclose(c2w[:3, :3].T @ c2w[:3, :3], np.eye(3), atol=1e-9)


def _rasterise(uv: np.ndarray, faces: np.ndarray, H: int, W: int) -> np.ndarray:
    """Independent coverage mask: a pixel is covered when its centre lies inside a projected face."""
    mask = np.zeros((H, W), bool)
    for tri in uv[faces]:
        x0, y0 = np.maximum(np.floor(tri.min(0)).astype(int), 0)
        x1, y1 = np.minimum(np.ceil(tri.max(0)).astype(int), [W, H])
        if x1 <= x0 or y1 <= y0:
            continue
        py, px = np.mgrid[y0:y1, x0:x1] + 0.5
        a, b, c = tri
        edge = [(q[0] - p[0]) * (py - p[1]) - (q[1] - p[1]) * (px - p[0]) for p, q in ((b, c), (c, a), (a, b))]
        inside = ((edge[0] >= 0) & (edge[1] >= 0) & (edge[2] >= 0)) | ((edge[0] <= 0) & (edge[1] <= 0) & (edge[2] <= 0))
        mask[y0:y1, x0:x1] |= inside
    return mask


def test_alpha_mask_matches_projected_gt_mesh(door_128):
    data = _load_blender(door_128)
    imgs, poses, times, H, W, focal = data["train"]
    faces = trimesh.load(door_128 / "gt" / "mesh_000.ply", process=False).faces
    for i in range(len(times)):
        verts = trimesh.load(door_128 / "gt" / f"mesh_{i:03d}.ply", process=False).vertices
        uv, _ = _project(verts, poses[i].astype(np.float64), focal, H, W)
        projected = _rasterise(uv, faces, H, W)
        rendered = imgs[i][..., 3] > 0.5
        iou = (projected & rendered).sum() / (projected | rendered).sum()
        assert iou >= 0.98, f"frame {i}: IoU {iou:.3f}"


def _digest(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_builds_are_byte_identical(tmp_path):
    a = build_tiny(tmp_path / "a", "pliers", frames=5, resolution=48, test_views=1, val_views=1)
    b = build_tiny(tmp_path / "b", "pliers", frames=5, resolution=48, test_views=1, val_views=1)
    c = build_tiny(tmp_path / "c", "pliers", frames=5, resolution=48, test_views=1, val_views=1, seed=1)
    da, db, dc = _digest(a), _digest(b), _digest(c)
    assert len(da) > 20 and da == db
    assert da["transforms_train.json"] != dc["transforms_train.json"]


def test_cli_skips_complete_refuses_mismatch_and_forces(tmp_path, capsys):
    args = ["--object", "door", "--out", str(tmp_path), "--frames", "3", "--resolution", "16",
            "--test-views", "1", "--val-views", "0", "--quiet"]
    assert build_main(args) == 0
    stamp = (tmp_path / "door" / "meta.json").stat().st_mtime_ns
    assert build_main(args) == 0 and "skipped" in capsys.readouterr().out
    assert (tmp_path / "door" / "meta.json").stat().st_mtime_ns == stamp
    assert build_main(args[:-1] + ["--seed", "3"]) == 2 and "--force" in capsys.readouterr().err
    assert build_main(args + ["--force"]) == 0
    assert (tmp_path / "door" / "meta.json").stat().st_mtime_ns != stamp
    assert [p.name for p in tmp_path.iterdir()] == ["door"]  # no partial or old folders left


def test_interrupted_build_leaves_nothing_that_looks_complete(tmp_path, monkeypatch):
    import generators.pipeline as pipeline

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(pipeline, "write_gif", boom)
    with pytest.raises(KeyboardInterrupt):
        build_tiny(tmp_path, "door", frames=3, resolution=16)
    assert list(tmp_path.iterdir()) == []


def test_partnet_folder_builds_with_default_motion(tiny_door, tmp_path):
    assert build_main(["--partnet-dir", str(tiny_door / "asset"), "--out", str(tmp_path), "--frames", "5",
                       "--resolution", "32", "--test-views", "1", "--val-views", "1", "--quiet"]) == 0
    root = tmp_path / "partnet_asset"
    meta = json.loads((root / "meta.json").read_text())
    assert meta["source"] == "partnet-mobility"
    parts = np.load(root / "gt" / "parts.npz")
    q = parts["qpos"][:, 0]
    assert q[0] == pytest.approx(0) and q[2] == pytest.approx(1.9)  # lower -> upper limit at t = 0.5
    obj = load_articulated(tiny_door / "asset")
    assert obj.part_links == ["frame", "leaf"]
