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
