import json
from pathlib import Path

import numpy as np
import pytest
import torch

from method.config import apply_overrides, preset
from method.control import AdaptiveControl, merge_groups, overlap_matrix, volume_jump_prune
from method.data import TrainingData
from method.train import Trainer


def _trainer(seq_root, run_dir, K=6, iters=(2, 6, 0), control_every=0, **control):
    from dynprim_bench.sequence import load_sequence
    cfg = apply_overrides(preset("cpu", "door"), {
        "model": {"n_gs": 20, "n_primitives": K},
        "train": {"resolution": 32, "warmup_iters": iters[0], "main_iters": iters[1], "refine_iters": iters[2],
                  "ckpt_every": 1000, "control_every": control_every},
        "control": control})
    data = TrainingData.from_sequence(load_sequence(seq_root), cfg.train.resolution, crop=cfg.train.crop)
    ctrl = AdaptiveControl(cfg.control, float(np.ptp(data.motion_range, axis=0).max()), Path(run_dir) / "control_log.jsonl")
    tr = Trainer(cfg, data, run_dir, controller=ctrl, progress=False)
    tr.iteration = cfg.train.warmup_iters  # main stage
    tr.build_optimizer()
    return tr


def _step_once(tr):
    tr.step()  # populates Adam moments for every trained parameter


def _check_optimizer_matches(tr):
    for group in tr.optimizer.param_groups:
        for p in group["params"]:
            st = tr.optimizer.state.get(p)
            if st:
                assert st["exp_avg"].shape == p.shape and st["exp_avg_sq"].shape == p.shape, group["name"]
    g, K = tr.model.gaussians, tr.model.prims.n_primitives
    assert int(g.primitive.max()) == K - 1 and len(g.face) == len(g.sh) == len(g.bary_logits) == len(g)
    assert (g.primitive[g.neighbours] == g.primitive[:, None]).all()  # neighbours stay on their primitive


def test_merge_groups_follow_the_rules():
    O = np.array([[0, 0.9, 0.1, 0], [0.8, 0, 0.2, 0], [0.1, 0.75, 0, 0], [0, 0, 0, 0]])
    groups = merge_groups(O, 0.7)
    assert [g.tolist() for g in groups] == [[0, 1, 2]]  # 0->1, 1->0, 2->1; 3 isolated
    assert merge_groups(O, 0.95) == []


def test_volume_jump_prune_removes_below_the_highest_gap():
    np.testing.assert_array_equal(volume_jump_prune(np.array([100.0, 1.0, 150.0, 2.0]), 10), [False, True, False, True])
    assert not volume_jump_prune(np.array([1.0, 5.0, 20.0]), 10).any()


def test_overlap_of_identical_and_disjoint_primitives():
    T = torch.tensor([[0.0, 0, 0], [0.0, 0, 0], [5.0, 0, 0]])
    R = torch.eye(3).expand(3, 3, 3)
    e, s = torch.ones(3, 2), torch.full((3, 3), 0.5)
    O = overlap_matrix(T, R, e, s, 200, torch.Generator().manual_seed(0))
    assert O[0, 1] == pytest.approx(1.0) and O[1, 0] == pytest.approx(1.0)
    assert O[0, 2] == 0 and O[2, 0] == 0 and O[0, 0] == 0


def test_clone_adds_a_primitive_with_its_own_gaussians(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path)
    _step_once(tr)
    ctrl, K, N = tr.controller, tr.model.prims.n_primitives, len(tr.model.gaussians)
    before = {n: getattr(tr.model.prims, n).data[2].clone() for n in ("T", "log_scale", "rot6d")}
    ctrl.clone(tr.model, tr.optimizer, [2], [False])
    assert tr.model.prims.n_primitives == K + 1 and len(tr.model.gaussians) == N + 20
    for n, v in before.items():
        torch.testing.assert_close(getattr(tr.model.prims, n).data[K], v)  # identical, in place
    assert (tr.model.gaussians.primitive == K).sum() == 20
    st = tr.optimizer.state[tr.model.prims.T]
    assert st["exp_avg"][K].abs().sum() == 0 and st["exp_avg"][:K].abs().sum() > 0  # new row starts at zero
    _check_optimizer_matches(tr)
    _step_once(tr)  # and training goes on


def test_training_feeds_gaussian_gradients_to_the_clone_rule(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, tau_g=0.0)
    for _ in range(3):
        tr.step()
    ctrl = tr.controller
    assert ctrl.grad_count == 3 and ctrl.grad_accum.shape == (len(tr.model.gaussians),)
    assert ctrl.grad_accum.max() > 0
    assert ctrl.clone_candidates(tr.model) == list(range(tr.model.prims.n_primitives))  # tau_g = 0: every primitive
    ctrl.cfg.tau_g = float("inf")
    assert ctrl.clone_candidates(tr.model) == []


def test_a_fresh_clone_is_not_merged_back_into_its_source_at_the_same_step(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, K=6, tau_g=0.0, merge_tau=0.0, prune=False, clone=True)
    _step_once(tr)
    tr.controller.step(tr.model, tr.optimizer, tr.iteration)
    log = [json.loads(line) for line in (tmp_path / "control_log.jsonl").read_text().splitlines()]
    assert log[0]["op"] == "clone" and log[0]["primitives"] == list(range(6)) and log[0]["K_after"] == 12
    merges = [g for e in log if e["op"] == "merge" for g in e["primitives"]]
    assert all(k < 6 for g in merges for k in g)  # at tau_o = 0 only the six sources group together
    assert tr.model.prims.n_primitives == 12 - sum(len(g) - 1 for g in merges)


def test_with_cloning_off_as_in_the_cpu_preset_no_primitive_is_cloned(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, K=6, tau_g=0.0, merge_tau=1.0, prune=False)  # tau_g = 0: all candidates
    assert tr.cfg.control.clone is False
    _step_once(tr)
    tr.controller.step(tr.model, tr.optimizer, tr.iteration)
    log = tmp_path / "control_log.jsonl"
    ops = [json.loads(line)["op"] for line in log.read_text().splitlines()] if log.is_file() else []
    assert "clone" not in ops
    assert tr.model.prims.n_primitives == 6


def test_merge_takes_volume_weighted_T_and_the_largest_attributes(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, K=3, overlap_points=4000)
    _step_once(tr)
    p = tr.model.prims
    with torch.no_grad():
        # equal spheres r = 0.3 at distance 0.1 share (4r + d)(2r - d)^2 / (16 r^3) = 75% of their volume:
        # linked (> tau_o = 0.7) and both kept (< 80%)
        p.T.data[:] = torch.tensor([[0.0, 0, 0], [0.1, 0, 0], [3.0, 3.0, 3.0]])
        p.log_scale.data[:] = torch.log(torch.tensor([[0.3] * 3, [0.3] * 3, [0.2] * 3]) / p.s_scene)
        p.e_raw.data[:] = 0.0  # e = 1: spheres
        p.rot6d.data[:] = torch.tensor([1.0, 0, 0, 0, 1, 0])
        for net in (tr.model.deform, tr.model.inverse):  # back to "no motion" so the expected T is exact
            for head in (net.d_T, net.d_R):
                head.weight.zero_()
                head.bias.zero_()
    vol = p.volume().detach().numpy()
    expected_T = (vol[0] * np.array([0.0, 0, 0]) + vol[1] * np.array([0.1, 0, 0])) / (vol[0] + vol[1])
    groups = tr.controller.merge(tr.model, tr.optimizer)
    assert groups == [[0, 1]]
    assert tr.model.prims.n_primitives == 2
    # with zero offsets, canonical T = observation T
    np.testing.assert_allclose(tr.model.prims.T.data[0].numpy(), expected_T, atol=1e-6)
    assert expected_T[0] == pytest.approx(0.05)
    np.testing.assert_allclose(tr.model.prims.scale.data[0].numpy(), [0.3] * 3, rtol=1e-5)
    _check_optimizer_matches(tr)
    with torch.no_grad():  # a sphere inside another (overlap ~100% > 80%) is dropped, not averaged in
        tr.model.prims.T.data[:] = torch.tensor([[0.0, 0, 0], [0.02, 0, 0]])
        tr.model.prims.log_scale.data[1] = np.log(0.2 / float(tr.model.prims.s_scene))
    assert tr.controller.merge(tr.model, tr.optimizer) == [[0, 1]]
    np.testing.assert_allclose(tr.model.prims.T.data[0].numpy(), [0, 0, 0], atol=1e-6)


def test_prune_removes_transparent_primitives(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, K=4)
    _step_once(tr)
    with torch.no_grad():
        tr.model.prims.opacity_raw.data[1] = -5.0  # opacity 0.007
        tr.model.prims.log_scale.data[:] = np.log(0.2)
    assert tr.controller.prune(tr.model, tr.optimizer) == [1]
    assert tr.model.prims.n_primitives == 3
    _check_optimizer_matches(tr)


def test_control_run_with_too_many_primitives_ends_with_fewer(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, K=12, iters=(2, 8, 0), control_every=4, merge_tau=0.3, clone=False)
    tr.iteration = 0
    tr._stage = None
    info = tr.run()
    assert info["K_final"] < 12
    log = [json.loads(line) for line in (tmp_path / "control_log.jsonl").read_text().splitlines()]
    assert log and all(e["op"] in ("merge", "prune") for e in log)
    assert log[-1]["K_after"] == info["K_final"]

    # The finished run loads again with the same configuration (control changed K, not the config).
    again = _trainer(tiny_door, tmp_path, K=12, iters=(2, 8, 0), control_every=4, merge_tau=0.3, clone=False)
    again_info = again.run()
    assert again_info["resumed"] and again_info["K_final"] == info["K_final"]
    assert torch.equal(again.model.prims.T, tr.model.prims.T)


def test_adam_moments_and_step_counts_survive_a_control_change(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, K=4)
    for _ in range(3):
        tr.step()
    opt, m = tr.optimizer, tr.model
    net = next(m.deform.parameters())
    before_net = {k: v.clone() if torch.is_tensor(v) else v for k, v in opt.state[net].items()}
    before_T = {k: v.clone() for k, v in opt.state[m.prims.T].items()}
    before_sh = opt.state[m.gaussians.sh]["exp_avg"].clone()
    kept_gauss = torch.nonzero(m.gaussians.primitive != 1).flatten()
    tr.controller.clone(m, opt, [3], [False])
    with torch.no_grad():
        m.prims.opacity_raw.data[1] = -5.0
    assert tr.controller.prune(m, opt) == [1]
    assert tr.optimizer is opt  # the same optimizer, its groups hold the same Parameters
    assert int(opt.state[net]["step"]) == int(before_net["step"]) == 3
    torch.testing.assert_close(opt.state[net]["exp_avg"], before_net["exp_avg"])  # untouched parameters keep theirs
    st = opt.state[m.prims.T]
    assert int(st["step"]) == 3
    # rows after clone(3) then prune(1): old 0, 2, 3 and the clone of 3 (zero moments)
    torch.testing.assert_close(st["exp_avg"][:3], before_T["exp_avg"][[0, 2, 3]])
    assert st["exp_avg"][3].abs().sum() == 0 and st["exp_avg_sq"][3].abs().sum() == 0
    torch.testing.assert_close(opt.state[m.gaussians.sh]["exp_avg"][: len(kept_gauss)], before_sh[kept_gauss])
    _check_optimizer_matches(tr)
    tr.step()  # Adam goes on from step 3
    assert int(opt.state[net]["step"]) == 4


def test_a_control_step_inside_training_keeps_the_optimizer(tiny_door, tmp_path):
    tr = _trainer(tiny_door, tmp_path, K=6, control_every=2, merge_tau=0.0, clone=False)
    opt = tr.optimizer
    net = next(tr.model.deform.parameters())
    for _ in range(3):  # the control step runs after the second main iteration
        tr.step()
    log = [json.loads(line) for line in (tmp_path / "control_log.jsonl").read_text().splitlines()]
    assert log and tr.model.prims.n_primitives < 6
    assert tr.optimizer is opt and int(opt.state[net]["step"]) == 3
