import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dynprim_bench import articulation as art
from dynprim_bench.adapters import make_method
from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
from dynprim_bench.sequence import load_sequence

TIMES = np.linspace(0, 1, 40)


def _pose(R=np.eye(3), t=np.zeros(3)):
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R, t
    return M


def _hinge_sequence(axis, point, angles, base):
    """Member 0: the base (fixed at `base`); members 1, 2: one rigid lid turning about the line."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    poses = np.zeros((len(angles), 3, 4, 4))
    for i, a in enumerate(angles):
        R = Rotation.from_rotvec(a * axis).as_matrix()
        H = _pose(R, point - R @ point)
        poses[i] = [base, H @ base @ _pose(t=[0.2, 0, 0]), H @ base @ _pose(Rotation.from_euler("z", 0.4).as_matrix(), [0, 0.3, 0.1])]
    return poses


def test_a_hinge_is_recovered_to_1e_6():
    axis, point = np.array([0.3, -0.5, 0.8]), np.array([0.2, 0.1, -0.3])
    angles = 2.5 * np.sin(2.0 * TIMES)  # up to 143 degrees, back again
    poses = _hinge_sequence(axis, point, angles, _pose(Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix(), [1, 2, 3]))
    labels, base, joints = art.articulate(poses, poses[0, :, :3, 3])
    assert labels[1] == labels[2] != labels[0] and base == labels[0] and len(joints) == 1
    j = joints[0]
    assert j.type == "revolute" and sorted(j.child) == [1, 2]
    assert art.axis_angle_error_deg(j.axis, axis) < 1e-6 and art.line_distance(j.origin, j.axis, point, axis) < 1e-6
    np.testing.assert_allclose(j.values, angles, atol=1e-6)
    assert j.limits == pytest.approx((angles.min(), angles.max()))


def test_a_full_turn_reads_two_pi():
    angles = 2 * np.pi * TIMES
    poses = _hinge_sequence([0, 0, 1.0], np.array([0.1, 0.1, 0.0]), angles, np.eye(4))
    j = art.articulate(poses, poses[0, :, :3, 3])[2][0]
    np.testing.assert_allclose(j.values, angles, atol=1e-6)


def test_a_slider_is_recovered_to_1e_6_and_a_still_part_is_fixed():
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    travel = 0.4 * TIMES ** 2
    poses = np.zeros((len(TIMES), 3, 4, 4))
    for i, d in enumerate(travel):
        poses[i] = [np.eye(4), _pose(t=d * axis) @ _pose(t=[0.5, 0, 0]), _pose(t=[0, 0.01 * np.sin(TIMES[i] * 0), 1.0])]
    labels, base, joints = art.articulate(poses, poses[0, :, :3, 3], tol=0.005)
    slider = [j for j in joints if j.type == "prismatic"]
    assert len(slider) == 1 and art.axis_angle_error_deg(slider[0].axis, axis) < 1e-6
    np.testing.assert_allclose(slider[0].values, travel, atol=1e-9)
    assert labels[0] == labels[2]  # the still member is part of the base


def test_metric_helpers_on_hand_made_lines():
    assert art.axis_angle_error_deg(np.array([0, 0, 1.0]), np.array([0, 0, -2.0])) == 0.0
    assert art.axis_angle_error_deg(np.array([1.0, 0, 0]), np.array([1.0, 1.0, 0])) == pytest.approx(45.0)
    assert art.line_distance(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 2.0]), np.array([0, 1.0, 0])) == pytest.approx(2.0)
    assert art.line_distance(np.zeros(3), np.array([0, 0, 1.0]), np.array([3.0, 4.0, 7.0]), np.array([0, 0, -1.0])) == pytest.approx(5.0)
    gt = art.Joint("revolute", np.array([0, 0, 1.0]), np.zeros(3), np.array([0.0, 0.5, 1.0]))
    flipped = art.Joint("revolute", np.array([0, 0, -1.0]), np.zeros(3), np.array([0.0, -0.5, -0.9]))
    assert art.joint_state_error(flipped, gt) == pytest.approx(np.degrees(0.1 / 3))


def test_oracle_scores_zero_and_rigid_has_no_joints(tiny_door):
    seq = load_sequence(tiny_door)
    cfgs = dict(tracking_cfg=TrackingConfig(n_points=3000), mesh_cfg=MeshConfig(), render_cfg=RenderConfig(lpips=[]))
    oracle = make_method("oracle")
    oracle.fit(seq, None)
    res = evaluate(seq, oracle, ["articulation"], progress=False, **cfgs)
    assert res.metrics["joint_axis_err_deg"] == pytest.approx(0, abs=1e-6) and res.metrics["joint_pos_err"] == pytest.approx(0, abs=1e-9)
    assert res.metrics["joint_type_acc"] == 1.0 and res.metrics["joint_state_err_deg"] == pytest.approx(0, abs=1e-6)
    joint = res.extra["articulation"]["joints"][0]
    assert joint["child_parts"] == ["leaf"] and joint["iou"] == 1.0
    assert art.axis_angle_error_deg(joint["gt_axis"], np.array([0, 0, 1.0])) < 1e-4  # SAPIEN poses are float32; the door's vertical hinge
    assert "prismatic" in res.not_applicable["joint_state_err"] or res.metrics.get("joint_state_err") is None
    rigid = make_method("rigid")
    rigid.fit(seq, None)
    res = evaluate(seq, rigid, ["articulation"], progress=False, **cfgs)
    assert res.metrics["joint_axis_err_deg"] is None and "gives no joints" in res.not_applicable["joint_axis_err_deg"]


def test_match_joint_by_hand():
    gt_child = np.array([0, 0, 1, 1, 1], bool)  # points 2-4 move; 0-1 are the GT base
    direct = np.array([0, 0, 1, 1, 0], bool)
    assert art.match_joint(gt_child, [gt_child], [direct]) == (0, 2 / 3, False)
    flipped = np.array([1, 1, 0, 0, 0], bool)  # moves the GT base; its own base is points 2-4
    assert art.match_joint(gt_child, [gt_child], [flipped]) == (0, 1.0, True)
    # a second predicted joint takes point 4 out of the prediction's base: min(2/3, 1)
    assert art.match_joint(gt_child, [gt_child], [flipped, np.array([0, 0, 0, 0, 1], bool)]) == (0, 2 / 3, True)
    assert art.match_joint(gt_child, [gt_child], []) is None


def test_a_prediction_with_the_sides_swapped_is_matched_with_negated_values(tiny_door):
    """The oracle's joints with child and base exchanged (the leaf held still, the frame moving the
    other way): the same hinge, so every error stays 0 (a child-IoU match finds no overlap here)."""
    from dynprim_bench.adapters import Method

    seq = load_sequence(tiny_door)
    oracle = make_method("oracle")
    oracle.fit(seq, None)

    class Swapped(Method):
        name = "swapped"

        def joints(self, query, times):
            out = oracle.joints(query, times)
            for j in out:
                j.child, j.values = ~j.child, -j.values
            return out

    res = evaluate(seq, Swapped(), ["articulation"], progress=False, tracking_cfg=TrackingConfig(n_points=3000),
                   mesh_cfg=MeshConfig(), render_cfg=RenderConfig(lpips=[]))
    joint = res.extra["articulation"]["joints"][0]
    assert joint["swapped"] and joint["iou"] == 1.0
    assert res.metrics["joint_axis_err_deg"] == pytest.approx(0, abs=1e-6) and res.metrics["joint_pos_err"] == pytest.approx(0, abs=1e-9)
    assert res.metrics["joint_state_err_deg"] == pytest.approx(0, abs=1e-6)


def _fake_run(seq, folder):
    """A D-Prism-style run folder whose 'primitives' are small spheres riding the GT parts: three on
    the door frame, three on the leaf (primitives.json + meshes/, as method/export.py writes them)."""
    import trimesh

    from dynprim_bench.io import write_json
    from generators.writers import write_mesh
    from dynprim_bench.names import mesh_name
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.05)
    picks = []
    for part in range(seq.n_parts):
        idx = np.nonzero(seq.part_labels == part)[0]
        picks += [(part, int(i)) for i in idx[np.linspace(0, len(idx) - 1, 3).astype(int)]]
    frames, meshes = [], []
    for t in range(len(seq.times)):
        R, T = [], []
        for part, vi in picks:
            P = seq.part_poses[t, part] @ np.linalg.inv(seq.part_poses[0, part])
            R.append(P[:3, :3])
            T.append(P[:3, :3] @ seq.gt_vertices[0, vi] + P[:3, 3])
        frames.append({"time": float(seq.times[t]), "R": np.array(R), "T": np.array(T)})
        write_mesh(np.concatenate([ball.vertices @ r.T + c for r, c in zip(R, T)]),
                   np.concatenate([ball.faces + k * len(ball.vertices) for k in range(len(picks))]),
                   folder / "meshes" / mesh_name(t, len(seq.times)))
    write_json({"schema_version": "1.0", "n_primitives": len(picks), "frames": frames,
                "scale": np.full((len(picks), 3), 0.05), "shape_e1_e2": np.ones((len(picks), 2))}, folder / "primitives.json")
    return folder


def test_reconstruction_exports_an_asset_sapien_loads_and_edits_round_trip(tiny_door, tmp_path):
    from generators.kinematics import Kinematics, simulate_joint
    from method import edit
    from method.articulate import Reconstruction, write_asset
    seq = load_sequence(tiny_door)
    run = _fake_run(seq, tmp_path / "run")
    rec = Reconstruction.from_run(run)
    assert len(rec.joints) == 1 and sorted(rec.joints[0].child) == [3, 4, 5]
    hinge = rec.joints[0]
    assert hinge.type == "revolute" and art.axis_angle_error_deg(hinge.axis, [0, 0, 1.0]) < 1e-3
    urdf = write_asset(rec, tmp_path / "asset", "door_rec")
    kin = Kinematics(urdf)
    assert [j.type for j in kin.joints] == ["revolute"] and kin.joints[0].upper == pytest.approx(hinge.values.max(), abs=1e-6)
    # the asset turns about the fitted axis: the child link's rotation at q is about z
    poses = kin.link_poses(np.array([[0.7]]))
    child = poses[0, kin.link_names.index("part_0")]
    assert art.axis_angle_error_deg(Rotation.from_matrix(child[:3, :3]).as_rotvec(), [0, 0, 1.0]) < 1e-3
    # a transfer of the joint's own motion onto itself reproduces the input sequence
    same = edit.drive(rec, 0, hinge.values)
    np.testing.assert_allclose(same[:, :, :3, 3], rec.primitives.poses[:, :, :3, 3], atol=1e-5)
    reversed_ = edit.main(["--run", str(run), "--out", str(tmp_path / "rev"), "--reverse", "--no-preview"])
    assert reversed_ == 0 and (tmp_path / "rev" / "primitives.glb").is_file()
    out = Reconstruction.from_run(tmp_path / "rev")
    np.testing.assert_allclose(out.joints[0].values, hinge.values[::-1] - hinge.values[-1], atol=1e-3)
    # physics: an impulse against joint damping decays monotonically
    times, q = simulate_joint(urdf, "joint_0", 2.0, damping=0.5, velocity=2.0, frames=50)
    speed = np.abs(np.diff(q))
    assert q[-1] > 0.1 and np.all(np.diff(speed) <= 1e-9) and speed[-1] < 0.2 * speed[0]


def test_edit_cli_names_a_missing_joint(tiny_door, tmp_path, capsys):
    from method import edit
    run = _fake_run(load_sequence(tiny_door), tmp_path / "run")
    assert edit.main(["--run", str(run), "--out", str(tmp_path / "x"), "--joint", "3"]) == 2
    assert "has 1 joints (0-0), no joint 3" in capsys.readouterr().err


def test_distance_change_by_hand():
    # point 1 moves 0.3 away from point 0 at the second of two frames; point 2 stays 1.0 from both
    tracks = np.array([[[0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]], [[0, 0, 0], [1.3, 0, 0], [0, 1.0, 0]]])
    change = art.distance_change(tracks)
    assert change[0, 1] == pytest.approx(0.15) and change[0, 2] == 0.0  # |0.3| / 2 frames, rigid pair
    assert change[1, 2] == pytest.approx((np.hypot(1.3, 1.0) - np.sqrt(2)) / 2)
    np.testing.assert_allclose(change, change.T)


def _noisy_door(seed=0):
    """A frame of 8 primitives and a leaf of 8 turning 100 degrees about a z hinge through
    (-0.25, 0, 0); every primitive's orientation jitters by ~6 degrees and its centre by 3 mm, as
    learned primitives do."""
    rng = np.random.default_rng(seed)
    angles = np.radians(100) * np.sin(np.pi * TIMES)
    frame = np.c_[rng.uniform(-0.31, 0.31, 8), rng.uniform(-0.05, 0.05, 8), rng.choice([-0.5, 0.5], 8)]
    leaf = np.c_[rng.uniform(-0.2, 0.25, 8), rng.uniform(-0.02, 0.02, 8), rng.uniform(-0.45, 0.45, 8)]
    hinge = np.array([-0.25, 0.0, 0.0])
    poses = np.zeros((len(TIMES), 16, 4, 4))
    for i, a in enumerate(angles):
        H = Rotation.from_rotvec([0, 0, a]).as_matrix()
        for k, c in enumerate(np.r_[frame, leaf]):
            centre = c if k < 8 else H @ (c - hinge) + hinge
            jitter = Rotation.from_rotvec(rng.normal(0, 0.1, 3)).as_matrix()
            poses[i, k] = _pose((H if k >= 8 else np.eye(3)) @ jitter, centre + rng.normal(0, 0.003, 3))
    return poses, angles, hinge


def test_learned_primitives_with_jittering_orientations_give_one_door_joint():
    poses, angles, hinge = _noisy_door()
    labels, base, joints = art.articulate(poses, poses[0, :, :3, 3], 0, use_rotations=False)
    assert (labels[:8] == base).all() and len(joints) == 1 and sorted(joints[0].child) == list(range(8, 16))
    j = joints[0]
    assert j.type == "revolute" and art.axis_angle_error_deg(j.axis, np.array([0, 0, 1.0])) < 2.0
    assert art.line_distance(j.origin, j.axis, hinge, np.array([0, 0, 1.0])) < 0.01
    assert art.joint_state_error(j, art.Joint("revolute", np.array([0, 0, 1.0]), hinge, angles)) < 1.0  # degrees


def test_collinear_members_take_their_joint_from_the_centre_arcs():
    """Three primitives on a line (a thin temple, centres jittering by 3 mm) folding 90 degrees
    about a z axis through the origin: the per-frame rigid fit of near-collinear centres turns
    about their line with the jitter; the averaged arcs give the fold."""
    rng = np.random.default_rng(0)
    angles = np.radians(90) * TIMES
    line = np.array([[0.3, 0, 0.0], [0.5, 0, 0.0], [0.7, 0, 0.0]])
    base = np.array([[0, 0.1, 0.2], [0, -0.1, 0.2], [0, 0.0, -0.2]])
    poses = np.zeros((len(TIMES), 6, 4, 4))
    for i, a in enumerate(angles):
        R = Rotation.from_rotvec([0, 0, a]).as_matrix()
        poses[i] = [_pose(t=c) for c in base] + [_pose(R, R @ c + rng.normal(0, 0.003, 3)) for c in line]
    labels, b, joints = art.articulate(poses, poses[0, :, :3, 3], 0, use_rotations=False)
    assert len(joints) == 1 and sorted(joints[0].child) == [3, 4, 5]
    assert art.axis_angle_error_deg(joints[0].axis, np.array([0, 0, 1.0])) < 2.0
    np.testing.assert_allclose(joints[0].values, angles, atol=np.radians(2))
