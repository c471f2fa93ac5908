"""The tracking stage (method/track.py): its terms on hand-computed cases, recovery of a known
motion from the model's own renders, the network fit, and the trainer's stage."""
import math

import numpy as np
import torch

from method.rotation import axis_angle_to_matrix, rotation_6d_to_matrix
from method.track import fit_network, neighbour_pairs, rigidity_loss, track_poses
from conftest import tiny_trainer


def test_axis_angle_is_a_rotation_by_its_length_about_its_direction():
    R = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    torch.testing.assert_close(R @ torch.tensor([1.0, 0.0, 0.0]), torch.tensor([0.0, 1.0, 0.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(axis_angle_to_matrix(torch.zeros(2, 3)), torch.eye(3).expand(2, 3, 3))


def test_neighbour_pairs_are_the_nearest_others_weighted_by_distance():
    T = torch.tensor([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]])
    a, b, w = neighbour_pairs(T, 1)
    assert a.tolist() == [0, 1, 2] and b.tolist() == [1, 0, 1]
    m = 1.0  # median of the distances 1, 1, 2
    torch.testing.assert_close(w, torch.exp(-torch.tensor([1.0, 1.0, 4.0]) / (2 * m ** 2)))


def test_rigidity_is_zero_for_a_rigid_motion_and_the_moved_distance_for_one_moved_primitive():
    g = torch.Generator().manual_seed(0)
    T = torch.randn(5, 3, generator=g)
    R = rotation_6d_to_matrix(torch.randn(5, 6, generator=g))
    pairs = neighbour_pairs(T, 2)
    G = axis_angle_to_matrix(torch.tensor([0.3, -0.2, 0.5]))
    moved_T, moved_R = T @ G.T + torch.tensor([0.1, 0.2, -0.3]), G @ R
    assert float(rigidity_loss(moved_T, moved_R, T, R, pairs)) < 1e-5
    two = torch.tensor([[0.0, 0, 0], [1.0, 0, 0]])
    eye = torch.eye(3).expand(2, 3, 3)
    shifted = two + torch.tensor([[0.0, 0, 0], [0.1, 0, 0]])  # b = 1 moves 0.1 away from a = 0, no turn
    assert abs(float(rigidity_loss(shifted, eye, two, eye, neighbour_pairs(two, 1))) - 0.1) < 1e-6


def test_tracking_recovers_a_translation_from_the_models_own_renders(tiny_door, tmp_path):
    # Primitives of the paper's door size (s_scene 0.2), for which the tolerances below were set; the
    # preset's thinner ones (0.1) fill fewer of the 32 px pixels: rotation error 0.11 there
    tr = tiny_trainer(tiny_door, tmp_path / "run", (0, 0, 0), model={"s_scene": 0.2}, track_iters=40, track_lr=5e-3,
                      track_window=0, track_rigid=0.0)
    model, data = tr.model, tr.data
    shift = torch.tensor([0.06, 0.0, -0.04])
    with torch.no_grad():
        for i, t in enumerate(data.times):
            posed = model.pose(float(t))
            posed.T = posed.T + float(t) * shift
            posed.vertices = model.prims.world_vertices(posed.T, posed.rot6d)
            out = model.render(data.cameras[i], float(t), tr.bg, posed=posed)
            data.images[i], data.masks[i] = out["rgb"], out["mask"]
    T, R = track_poses(model, data, tr.cfg, tr.bg, tr.backend)
    last = int(np.argmax(data.times))
    err = (T[last] - model.prims.T.detach() - shift).norm(dim=-1)
    assert float(err.mean()) < 0.02, err  # against 0.072 if it did not move
    assert float(rotation_6d_to_matrix(model.prims.rot6d.detach()).sub(R[last]).abs().max()) < 0.1


def test_the_network_fit_reproduces_tracked_poses(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (0, 0, 0))
    model, times = tr.model, np.linspace(0, 1, 5)
    K = model.prims.n_primitives
    with torch.no_grad():
        T = model.prims.T[None] + torch.tensor(times, dtype=torch.float32)[:, None, None] * torch.tensor([0.2, 0.0, 0.1])
        turn = axis_angle_to_matrix(torch.tensor(times, dtype=torch.float32)[:, None] * torch.tensor([0.0, 0.5, 0.0]))
        R = turn[:, None] @ rotation_6d_to_matrix(model.prims.rot6d)[None]
    err = fit_network(model, times, T, R.expand(5, K, 3, 3), iters=300, lr=1e-3)
    assert err < 0.01
    with torch.no_grad():
        T_net, r6, _, _ = model.pose_params(1.0)
        torch.testing.assert_close(T_net, T[-1], atol=0.03, rtol=0)
        torch.testing.assert_close(rotation_6d_to_matrix(r6), R[-1], atol=0.05, rtol=0)


def test_the_trainer_tracks_once_after_a_warmup_on_the_still_frames_and_resumes_past_it(tiny_door, tmp_path):
    opts = dict(track_iters=2, track_still=0.3, track_fit_iters=5)
    tr = tiny_trainer(tiny_door, tmp_path / "run", (6, 2, 0), **opts)
    seen = []
    sample = tr.sample_frame
    tr.sample_frame = lambda: seen.append((tr.stage(), sample())) or seen[-1][1]
    info = tr.run()
    warm = {i for stage, i in seen if stage == "warmup"}
    assert warm and all(tr.data.times[i] <= 0.3 for i in warm)
    assert {"track_s", "fit_s", "fit_mean_dT_error"} <= set(info)
    z = np.load(tmp_path / "run" / "tracked_poses.npz")
    assert z["T"].shape == (len(tr.data.times), tr.model.prims.n_primitives, 3)
    resumed = tiny_trainer(tiny_door, tmp_path / "run", (6, 2, 0), **opts)
    resumed.track = lambda: (_ for _ in ()).throw(AssertionError("tracked again"))
    assert resumed.run()["resumed"]
    untracked = tiny_trainer(tiny_door, tmp_path / "plain", (2, 2, 0))
    untracked.run()
    assert not (tmp_path / "plain" / "tracked_poses.npz").exists()


def test_after_tracking_the_main_stage_has_no_l_trans_pulling_the_motion_back(tiny_door, tmp_path):
    # L_trans at the paper's weight (the cpu preset has it off)
    tracked = tiny_trainer(tiny_door, tmp_path / "a", (0, 10, 0), loss={"trans": 0.5}, track_iters=1)
    plain = tiny_trainer(tiny_door, tmp_path / "b", (0, 10, 0), loss={"trans": 0.5})
    assert "trans" not in tracked.losses(0) and "trans" in plain.losses(0)
    assert "trans" not in tiny_trainer(tiny_door, tmp_path / "c", (0, 10, 0)).losses(0)  # a zero weight skips the term


def test_after_tracking_the_main_stage_keeps_the_canonical_poses_the_network_was_fitted_to(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (3, 4, 0), track_iters=1, track_fit_iters=2)
    T_before, r_before = [], []
    track = tr.track

    def track_and_record():
        info = track()
        T_before.append(tr.model.prims.T.detach().clone())
        r_before.append(tr.model.prims.rot6d.detach().clone())
        return info

    tr.track = track_and_record
    tr.run()
    assert "pose" not in {g["name"] for g in tr.optimizer.param_groups}
    torch.testing.assert_close(tr.model.prims.T.detach(), T_before[0], atol=0, rtol=0)
    torch.testing.assert_close(tr.model.prims.rot6d.detach(), r_before[0], atol=0, rtol=0)
    plain = tiny_trainer(tiny_door, tmp_path / "plain", (3, 4, 0))
    plain.run()
    assert "pose" in {g["name"] for g in plain.optimizer.param_groups}


def test_a_growing_window_warms_up_on_the_start_and_widens_to_every_frame_over_its_share_of_the_main_stage(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (4, 10, 0), grow_window=0.5, track_still=0.2)
    times = np.asarray(tr.data.times)
    bounds = {}
    for it in (0, 3, 4, 6, 9, 14):
        tr.iteration = it
        bounds[it] = tr.time_bound()
        assert all(times[tr.sample_frame()] <= bounds[it] + 1e-9 for _ in range(50))
    assert bounds[0] == bounds[3] == bounds[4] == 0.2  # the warm-up and the main stage's start: the start only
    assert abs(bounds[6] - (0.2 + 0.8 * 2 / 5)) < 1e-9  # 2 of the window's 5 iterations
    assert bounds[9] == bounds[14] == 1.0
    tr.iteration = 9
    assert {tr.sample_frame() for _ in range(200)} == set(range(len(times)))
    every_frame = tiny_trainer(tiny_door, tmp_path / "plain", (4, 10, 0), track_still=0.2, grow_window=0.0)
    assert every_frame.time_bound() == 1.0
