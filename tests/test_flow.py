"""L_flow (ours): OpenCV flow between training views, its consistency mask, the loss, the extra
rendered channels and a short training run with it."""
import numpy as np
import pytest
import torch

from method import losses
from method.config import apply_overrides, preset
from method.data import TrainingData
from method.flow import consistent, dis_flow, pair_flows
from method.train import Trainer


def _texture(h=96, w=96, seed=0):
    """A smooth random texture (grey, uint8) that DIS can follow."""
    import cv2
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2.0)
    noise = (noise - noise.min()) / (noise.max() - noise.min())
    return np.round(noise * 255).astype(np.uint8)


def _shift(img, dx, dy):
    return np.roll(np.roll(img, dy, axis=0), dx, axis=1)


def test_dis_flow_recovers_a_known_shift_and_the_check_keeps_it():
    a = _texture()
    b = _shift(a, 3, -2)  # content moves 3 px right, 2 px up
    f, back = dis_flow(a, b), dis_flow(b, a)
    inner = (slice(16, -16), slice(16, -16))
    np.testing.assert_allclose(np.median(f[inner].reshape(-1, 2), 0), [3.0, -2.0], atol=0.1)
    ones = np.ones(a.shape, np.float32)
    ok = consistent(f, back, ones, ones)
    assert ok[inner].mean() > 0.95
    mask_b = ones.copy()
    mask_b[:, 48:] = 0  # where a's right half lands, b has no object
    assert consistent(f, back, ones, mask_b)[20:-20, 50:80].mean() == 0.0
    assert consistent(f, back, ones, mask_b)[20:-20, 20:40].mean() > 0.95


def test_pair_flows_follow_time_order_and_scale_to_the_training_resolution():
    base = _texture(128, 128)
    times = np.array([0.5, 0.0, 1.0])  # frames stored out of time order: 1 -> 0 -> 2
    frames = [_shift(base, 4 * k, 0) for k in (1, 0, 2)]  # +4 px per time step
    images = torch.tensor(np.stack([np.repeat(f[..., None], 3, -1) for f in frames]) / 255.0, dtype=torch.float32)
    masks = torch.ones(3, 128, 128)
    pf = pair_flows(images, masks, times, [-1, 1], (64, 64))
    assert pf.partner[1].tolist() == [2, 0, -1] and pf.partner[-1].tolist() == [1, -1, 0]
    valid = pf.valid[1][1].bool()
    assert valid[16:-16, 16:-16].float().mean() > 0.9
    np.testing.assert_allclose(pf.flow[1][1][valid].median(0).values.numpy(), [2.0, 0.0], atol=0.1)  # 4 px at 128 = 2 at 64
    np.testing.assert_allclose(pf.flow[-1][2][pf.valid[-1][2].bool()].median(0).values.numpy(), [-2.0, 0.0], atol=0.1)
    assert pf.valid[1][2].sum() == 0  # the last frame has no later partner


def test_loss_flow_on_hand_made_cases():
    alpha = torch.tensor([[1.0, 0.5], [0.0, 1.0]])
    flow = torch.tensor([[[0.1, 0.0], [0.2, 0.2]], [[0.3, 0.0], [0.0, -0.1]]])
    valid = torch.tensor([[1.0, 1.0], [0.0, 1.0]])
    rendered = alpha[..., None] * flow
    assert float(losses.loss_flow(rendered, alpha, flow, valid)) == 0.0
    off = rendered + torch.tensor([0.02, -0.01])
    assert float(losses.loss_flow(off, alpha, flow, valid)) == pytest.approx(0.03)
    off[1, 0] += 5.0  # an invalid pixel does not count
    assert float(losses.loss_flow(off, alpha, flow, valid)) == pytest.approx(0.03)
    assert float(losses.loss_flow(off, alpha, flow, torch.zeros(2, 2))) == 0.0


def _tiny(seq_root, tmp_path, flow):
    from dynprim_bench.sequence import load_sequence
    from method.flow import training_flows
    cfg = apply_overrides(preset("cpu", "door"), {"model": {"n_gs": 30, "K": 6}, "loss": {"flow": flow, "flow_gap": 1},
                                                  "train": {"resolution": 32, "warmup_iters": 2, "main_iters": 6,
                                                            "refine_iters": 0, "control_every": 0}})
    seq = load_sequence(seq_root)
    data = TrainingData.from_sequence(seq, 32, crop=cfg.train.crop)
    data.flows = training_flows(seq, data, 64, cfg.train.crop, 1, progress=False)
    return Trainer(cfg, data, tmp_path, progress=False)


def test_extra_channels_leave_rgb_unchanged_and_composite_with_alpha(tiny_door, tmp_path):
    tr = _tiny(tiny_door, tmp_path, 1.0)
    m, cam = tr.model, tr.data.cameras[0]
    with torch.no_grad():
        plain = m.render(cam, 0.0, tr.bg, backend=tr.backend)
        both = m.render(cam, 0.0, tr.bg, backend=tr.backend, extra=lambda c: torch.full((c.shape[0], 2), 0.25))
    torch.testing.assert_close(both["rgb"], plain["rgb"])
    torch.testing.assert_close(both["extra"], 0.25 * plain["alpha"][..., None].expand(-1, -1, 2), atol=1e-5, rtol=1e-4)


def test_training_with_flow_adds_the_term_only_after_the_warm_up(tiny_door, tmp_path):
    tr = _tiny(tiny_door, tmp_path, 1.0)
    records = [tr.step() for _ in range(8)]
    assert all("flow" not in r for r in records[:2])
    with_flow = [r["flow"] for r in records[2:] if "flow" in r]
    assert with_flow and all(np.isfinite(with_flow)) and max(with_flow) > 0
