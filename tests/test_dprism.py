import math

import numpy as np
import pytest
import torch
import trimesh

from dynprim_bench.adapters import TrackQuery
from dynprim_bench.errors import BenchmarkError
from generators.camera_path import intrinsics, look_at
from method import losses
from method.config import apply_overrides, preset
from method.data import TrainingData, crop_boxes
from method.deformation import DeformNetwork, live_unit_masks, recycle_dead_units
from method.gaussians import BoundGaussians, gaussian_frames
from method.primitives import Primitives, icosphere, inside_outside, sphere_angles, superquadric_points, superquadric_volume
from method.render import cpu_ext, front_facing
from method.render.camera import Camera
from method.render.silhouette_torch import soft_silhouette, soft_silhouette_brute_force
from method.render.splat_torch import project_gaussians, rasterize_brute_force, rasterize_tiles
from method.rotation import matrix_to_rotation_6d, rotation_6d_to_matrix, so3_angle
from method.train import Trainer

from conftest import tiny_trainer


def _sq(e1, e2, s=(1.0, 1.0, 1.0), level=3):
    v, _ = icosphere(level)
    eta, omega = sphere_angles(v)
    return superquadric_points(eta, omega, torch.tensor([[e1, e2]]), torch.tensor([s]))[0]


def test_superquadric_is_a_sphere_at_e_1_and_box_like_at_small_e():
    sphere = _sq(1.0, 1.0)
    np.testing.assert_allclose(sphere.norm(dim=-1).numpy(), 1.0, atol=1e-5)
    box = _sq(0.1, 0.1)
    linf = box.abs().amax(-1)
    assert linf.min() > 0.85 and linf.max() <= 1.0 + 1e-5  # every vertex near the cube's surface
    assert (box.abs() > 0.8).all(-1).sum() > 20  # and the corners are filled
    scaled = _sq(1.0, 1.0, (2.0, 0.5, 1.0))
    np.testing.assert_allclose(scaled.abs().amax(0).numpy(), [2.0, 0.5, 1.0], atol=1e-3)


@pytest.mark.parametrize("e", [(1.0, 1.0), (0.3, 1.2), (1.6, 0.5)])
def test_volume_formula_matches_monte_carlo(e):
    s = torch.tensor([[0.7, 1.1, 0.5]])
    et = torch.tensor([e])
    exact = float(superquadric_volume(et, s))
    rng = np.random.default_rng(0)
    n = 400_000
    pts = torch.tensor(rng.uniform(-1, 1, size=(n, 3)) * s.numpy(), dtype=torch.float32)
    inside = (inside_outside(pts[None], et, s)[0] <= 1).float().mean().item()
    mc = inside * 8 * float(s.prod())
    assert mc == pytest.approx(exact, rel=0.02)
    if e == (1.0, 1.0):
        assert exact == pytest.approx(4 / 3 * math.pi * float(s.prod()), rel=1e-5)


def test_rotation_6d_round_trip():
    from scipy.spatial.transform import Rotation
    R = torch.tensor(Rotation.random(50, random_state=1).as_matrix(), dtype=torch.float32)
    torch.testing.assert_close(rotation_6d_to_matrix(matrix_to_rotation_6d(R)), R, atol=1e-5, rtol=0)
    M = rotation_6d_to_matrix(torch.randn(50, 6))
    torch.testing.assert_close(M @ M.transpose(1, 2), torch.eye(3).expand(50, 3, 3), atol=1e-5, rtol=0)
    assert torch.allclose(torch.linalg.det(M), torch.ones(50), atol=1e-5)
    angle = so3_angle(torch.tensor(Rotation.from_rotvec([0, 0, 0.3]).as_matrix(), dtype=torch.float32))
    assert float(angle) == pytest.approx(0.3, abs=1e-5)


def test_gaussian_frames_orthonormal_with_r1_along_normal():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-1, 1, (30, 2)), np.zeros(30)]  # points on the z = 0 plane ...
    R = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
    centres = torch.tensor(pts @ R.T, dtype=torch.float32)  # ... rotated
    from scipy.spatial import cKDTree
    _, idx = cKDTree(centres.numpy()).query(centres.numpy(), k=4)
    frames, dmax = gaussian_frames(centres, torch.tensor(idx[:, 1:]))
    eye = torch.eye(3).expand(30, 3, 3)
    torch.testing.assert_close(frames.transpose(1, 2) @ frames, eye, atol=1e-4, rtol=0)
    normal = torch.tensor(R[:, 2], dtype=torch.float32)
    np.testing.assert_allclose((frames[:, :, 0] @ normal).abs().numpy(), 1.0, atol=1e-4)
    expected = np.linalg.norm(centres.numpy()[idx[:, 1:]] - centres.numpy()[:, None], axis=-1).max(1)
    np.testing.assert_allclose(dmax.numpy(), expected, rtol=1e-5)


def test_gaussian_neighbours_found_again_on_a_box_like_primitive():
    """On the unit icosphere the three nearest centres are close; once the primitive turns into a
    flat box the sphere's neighbours are stretched apart, and refresh_neighbours takes the nearest
    ones on the current shape (checked against brute force) with much smaller discs."""
    verts, faces = icosphere(1)
    g = BoundGaussians(faces, 200, 2, 0, np.random.default_rng(0), verts)
    eta, omega = sphere_angles(verts)
    shaped = superquadric_points(eta, omega, torch.tensor([[0.1, 0.1], [1.0, 1.0]]),
                                 torch.tensor([[1.0, 0.5, 0.05], [0.3, 0.3, 0.3]]))  # a slab and a sphere
    centres = g.centres(shaped, faces).detach()
    _, dmax_sphere = gaussian_frames(centres, g.neighbours)
    g.refresh_neighbours(shaped, faces)
    _, dmax_shape = gaussian_frames(centres, g.neighbours)
    c = centres.numpy()
    for k in range(2):
        sel = np.nonzero(g.primitive.numpy() == k)[0]
        d = np.linalg.norm(c[sel, None] - c[None, sel], axis=-1) + np.eye(len(sel)) * 1e9
        brute = np.sort(d, 1)[:, :3]
        got = np.sort(np.linalg.norm(c[g.neighbours.numpy()[sel]] - c[sel, None], axis=-1), 1)
        np.testing.assert_allclose(got, brute, rtol=1e-5, atol=1e-7)
        assert set(g.neighbours.numpy()[sel].ravel()) <= set(sel)  # neighbours stay on their primitive
    slab = g.primitive == 0
    assert float(dmax_shape[slab].max()) < 0.5 * float(dmax_sphere[slab].max())
    # a pose does not change them (distances are rigid-invariant)
    R = torch.tensor(trimesh.transformations.random_rotation_matrix(np.random.default_rng(2).random(3))[:3, :3],
                     dtype=torch.float32)
    before = g.neighbours.clone()
    g.refresh_neighbours(shaped @ R.T + torch.tensor([0.3, -1.0, 2.0]), faces)
    assert torch.equal(g.neighbours, before)


def test_cpu_preset_starts_at_25_primitives_but_the_door_the_paper_preset_keeps_k():
    objects = ("pliers", "folding_chair", "sunglasses", "door", "rubiks_cube", "treasure_box")
    assert [preset("cpu", o).model.n_primitives for o in objects] == [25, 25, 25, 20, 25, 25]
    assert [preset("paper", o).model.n_primitives for o in objects] == [50, 50, 25, 20, 10, 10]


def test_the_cpu_preset_reads_a_twist_and_draws_from_the_window_front_the_paper_preset_neither():
    cpu, paper = preset("cpu", "door"), preset("paper", "door")
    assert (cpu.model.se3, cpu.train.window_front) == (True, 0.5)
    assert (paper.model.se3, paper.train.window_front) == (False, 0.0)


def test_cpu_preset_opacities_cannot_fade_to_the_prune_threshold_within_its_schedule():
    # Adam moves a logit by at most ~lr per step; from the initial 0.9, crossing tau_alpha takes
    # (logit(0.9) - logit(tau_alpha)) / lr steps, which must exceed the whole warm-up + main schedule.
    cfg = preset("cpu", "door")
    lr = cfg.train.lr_primitive * cfg.train.lr_opacity_scale
    steps = cfg.train.warmup_iters + cfg.train.main_iters
    margin = torch.logit(torch.tensor(0.9)) - torch.logit(torch.tensor(cfg.control.prune_opacity))
    assert steps * lr < float(margin)


def test_zero_dT_head_leaves_primitives_in_place(tiny_door):
    from dynprim_bench.sequence import load_sequence
    from method.model import DPrism
    seq = load_sequence(tiny_door)
    cfg = preset("cpu", "door").model
    model = DPrism(cfg, seq.motion_range, len(seq.times), np.random.default_rng(0))
    for t in (0.0, 0.4, 1.0):
        posed = model.pose(t)
        torch.testing.assert_close(posed.T, model.prims.T)
        torch.testing.assert_close(posed.vertices, model.prims.world_vertices(model.prims.T, model.prims.rot6d))
    net = DeformNetwork(width=32)
    dT, dR = net(torch.randn(5, 3), torch.tensor(0.5))
    assert dT.abs().max() == 0 and dR.shape == (5, 6)


def test_rotation_offsets_add_as_6d_vectors(tiny_door):
    """se3=False (the paper's form; the cpu preset reads a twist): T + dT and rot6d + dR."""
    from dataclasses import replace

    from dynprim_bench.sequence import load_sequence
    from method.model import DPrism
    seq = load_sequence(tiny_door)
    model = DPrism(replace(preset("cpu", "door").model, n_primitives=3, se3=False), seq.motion_range, len(seq.times), np.random.default_rng(0))
    T, rot6d, dT = model.apply_offsets(torch.zeros(3, 3), torch.zeros(3, 6))
    torch.testing.assert_close(T, model.prims.T)
    torch.testing.assert_close(dT, torch.zeros(3, 3))
    torch.testing.assert_close(rotation_6d_to_matrix(rot6d), rotation_6d_to_matrix(model.prims.rot6d))
    dT, dR = torch.randn(3, 3), torch.randn(3, 6)
    T, rot6d, dT_posed = model.apply_offsets(dT, dR)
    torch.testing.assert_close(rot6d, model.prims.rot6d + dR)
    torch.testing.assert_close(T, model.prims.T + dT)
    torch.testing.assert_close(dT_posed, dT)
    assert model.pose(0.3).dR.shape == (3, 6)


def test_se3_motion_turns_each_primitive_about_the_twists_axis(tiny_door):
    """se3=True: the twist (theta a, theta p x a) turns a primitive by theta about the axis a
    through p: its centre goes to Rz (T - p) + p and its rotation to Rz R, for every primitive alike."""
    from dataclasses import replace

    from dynprim_bench.sequence import load_sequence
    from method.model import DPrism
    seq = load_sequence(tiny_door)
    model = DPrism(replace(preset("cpu", "door").model, n_primitives=3, se3=True), seq.motion_range, len(seq.times),
                   np.random.default_rng(0))
    T, rot6d, dT = model.apply_offsets(torch.zeros(3, 3), torch.zeros(3, 6))
    torch.testing.assert_close(T, model.prims.T)
    torch.testing.assert_close(rotation_6d_to_matrix(rot6d), rotation_6d_to_matrix(model.prims.rot6d))
    theta, a, p = np.pi / 2, torch.tensor([0.0, 0.0, 1.0]), torch.tensor([0.3, -0.2, 0.0])
    omega, v = (theta * a).expand(3, 3), (theta * torch.cross(p, a, dim=0)).expand(3, 3)
    T, rot6d, dT = model.apply_offsets(v.contiguous(), torch.cat([omega, torch.zeros(3, 3)], 1))
    Rz = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    torch.testing.assert_close(T, (model.prims.T - p) @ Rz.T + p, atol=1e-5, rtol=0)
    torch.testing.assert_close(rotation_6d_to_matrix(rot6d), Rz @ rotation_6d_to_matrix(model.prims.rot6d), atol=1e-5, rtol=0)
    torch.testing.assert_close(dT, T - model.prims.T)


def test_se3_training_turns_through_the_rotation_heads_first_three_outputs(tiny_door, tmp_path):
    """Trained with se3=True, the network's rotation head learns omega = dR[:3] (rows 0-2 leave zero)
    and its other three outputs, which the twist does not read, get no gradient (stay zero)."""
    tr = tiny_trainer(tiny_door, tmp_path / "run", model={"se3": True})
    tr.run()
    head = tr.model.deform.d_R.weight
    assert head[:3].abs().max() > 0 and head[3:].abs().max() == 0
    assert all(torch.isfinite(p).all() for p in tr.model.parameters())


def test_losses_on_hand_made_cases():
    img = torch.rand(16, 16, 3)
    assert float(losses.loss_gs(img, img)) == pytest.approx(0.0, abs=1e-6)
    assert float(losses.loss_gs(img, img + 0.1, ssim_weight=0.0)) == pytest.approx(0.1, abs=1e-6)
    assert float(losses.loss_mask(torch.ones(4, 4), torch.zeros(4, 4))) == 1.0
    assert float(losses.loss_mask(torch.full((2, 2), 0.5), torch.zeros(2, 2))) == 0.25
    assert float(losses.loss_parsi(torch.tensor([0.25, 1.0]))) == pytest.approx(0.75)
    unit = float(losses.loss_vol(torch.tensor([[1.0, 1.0]]), torch.tensor([[1.0, 1.0, 1.0]])))
    assert unit == pytest.approx(3 / (4 * math.pi), rel=1e-5)
    e, s, alpha, R = torch.ones(2, 2), torch.full((2, 3), 0.5), torch.ones(2), torch.eye(3).expand(2, 3, 3)
    pts = torch.tensor([[0.05, 0.02, 0.01], [0.1, 0.0, 0.0]])
    same = losses.loss_over(pts, torch.zeros(2, 3), R, e, s, alpha)  # both points deep inside both
    assert float(same) == pytest.approx(2 - 1.95, abs=1e-3)
    apart = losses.loss_over(pts, torch.tensor([[0.0, 0, 0], [5.0, 0, 0]]), R, e, s, alpha)
    assert float(apart) == 0.0
    linear = torch.stack([torch.full((3, 3), float(k)) for k in range(3)])  # constant velocity
    ident = matrix_to_rotation_6d(torch.eye(3).expand(3, 3, 3, 3).clone())
    assert float(losses.loss_smooth(linear, ident)) == pytest.approx(0.0, abs=1e-5)
    accel = torch.stack([torch.zeros(3, 3), torch.zeros(3, 3), torch.ones(3, 3)])
    assert float(losses.loss_smooth(accel, ident)) == pytest.approx(1.0, abs=1e-5)
    assert float(losses.loss_trans(torch.tensor([[1.0, -2.0, 3.0]]))) == pytest.approx(2.0)
    assert float(losses.loss_back(torch.ones(2, 3), torch.zeros(2, 3))) == 1.0
    box = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 1.0]])  # padded by 0.1 x extent: x in [-0.1, 1.1], y in [-0.2, 2.2]
    inside, out_x, out_xy = [0.5, 2.1, 1.0], [1.4, 1.0, 0.5], [-0.4, 2.6, 0.5]  # 0, 0.3, |(0.3, 0.4)| = 0.5
    assert float(losses.loss_range(torch.tensor([inside, out_x, out_xy]), box, 0.1)) == pytest.approx(0.8 / 3)


def _scene(n, seed, opaque=False, corner=False, behind=False):
    g = torch.Generator().manual_seed(seed)
    means = (torch.rand(n, 3, generator=g) - 0.5)
    if corner:
        means = means * 0.1 + torch.tensor([0.55, 0.55, 0.0])
    A = torch.randn(n, 3, 3, generator=g) * 0.03
    covs = A @ A.transpose(1, 2) + 1e-5 * torch.eye(3)
    opac = torch.ones(n) if opaque else torch.rand(n, generator=g) * 0.9 + 0.05
    cols = torch.rand(n, 3, generator=g)
    eye = np.array([2.0, 2.5, 1.5])
    cam = Camera.from_gl(look_at(eye, np.zeros(3)), intrinsics(48, 40, 0.69), 48, 40)
    if behind:
        means = torch.cat([means, torch.tensor(eye, dtype=torch.float32)[None] * 1.5])
        covs = torch.cat([covs, covs[:1]])
        opac, cols = torch.cat([opac, opac[:1]]), torch.cat([cols, cols[:1]])
    return means, covs, opac, cols, cam


SCENES = [dict(n=300, seed=0), dict(n=800, seed=1, opaque=True), dict(n=200, seed=2, corner=True),
          dict(n=300, seed=3, behind=True)]


def _grads(fn, inputs, weight):
    inputs = [x.clone().requires_grad_(True) for x in inputs]
    out = fn(*inputs)
    loss = sum((o * w).sum() for o, w in zip(out, weight))
    return out, torch.autograd.grad(loss, inputs)


def _splat(impl):
    def fn(means, covs, opac, cols, cam):
        p = project_gaussians(means, covs, opac, cols, cam)
        return impl(p, cam, torch.ones(3))
    return fn


def _compare_splats(impl, reference, scene, grad_atol, grad_rtol):
    """Render a fixed-seed scene with both; assert equal images/alphas and equal gradients of a
    random weighting wrt means, covariances, opacities and colours. Returns impl's outputs."""
    means, covs, opac, cols, cam = _scene(**scene)
    w = [torch.rand(cam.height, cam.width, 3, generator=torch.Generator().manual_seed(9)),
         torch.rand(cam.height, cam.width, generator=torch.Generator().manual_seed(8))]
    args = [means, covs, opac, cols]
    out, grads = _grads(lambda *a: _splat(impl)(*a, cam), args, w)
    out_ref, grads_ref = _grads(lambda *a: _splat(reference)(*a, cam), args, w)
    for a, b in zip(out, out_ref):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    for a, b in zip(grads, grads_ref):
        torch.testing.assert_close(a, b, atol=grad_atol, rtol=grad_rtol)
    return out


@pytest.mark.parametrize("scene", SCENES)
def test_tile_splatting_matches_brute_force(scene):
    out = _compare_splats(rasterize_tiles, rasterize_brute_force, scene, 2e-4, 1e-4)
    if scene.get("opaque"):
        assert out[1].max() > 0.999  # stacks of opaque Gaussians saturate (early termination)


@pytest.mark.skipif(not cpu_ext.available(), reason="compiled CPU kernels could not be built")
@pytest.mark.parametrize("scene", SCENES)
def test_compiled_splatting_matches_torch(scene):
    _compare_splats(cpu_ext.rasterize_tiles_cpp, rasterize_tiles, scene, 5e-4, 1e-3)


def _sil_scene(seed):
    m = trimesh.creation.icosphere(1)
    g = torch.Generator().manual_seed(seed)
    V = torch.tensor(m.vertices, dtype=torch.float32) * 0.35 + torch.randn(3, generator=g) * 0.1
    V2 = torch.tensor(m.vertices, dtype=torch.float32) * 0.2 + torch.tensor([0.4, 0.0, 0.1])
    verts = torch.cat([V, V2])
    faces = torch.cat([torch.tensor(m.faces), torch.tensor(m.faces) + len(V)])
    group = torch.arange(2).repeat_interleave(len(m.faces))
    alpha = torch.rand(2, generator=g) * 0.5 + 0.4
    cam = Camera.from_gl(look_at(np.array([2.0, 2.0, 1.0]), np.zeros(3)), intrinsics(40, 36, 0.69), 40, 36)
    return verts, faces, group, alpha, cam


@pytest.mark.parametrize("seed", [0, 1])
def test_tile_silhouette_matches_brute_force_and_compiled(seed):
    verts, faces, group, alpha, cam = _sil_scene(seed)
    w = [torch.rand(cam.height, cam.width, generator=torch.Generator().manual_seed(5))]
    (m_t,), g_t = _grads(lambda v, a: (soft_silhouette(v, faces, group, a, cam, 1.0),), [verts, alpha], w)
    (m_b,), g_b = _grads(lambda v, a: (soft_silhouette_brute_force(v, faces, group, a, cam, 1.0),), [verts, alpha], w)
    # faces farther than ln(1e4) sigma from a tile are skipped: their a < 1e-4 (stated tolerance)
    torch.testing.assert_close(m_t, m_b, atol=1e-3, rtol=0)
    torch.testing.assert_close(g_t[0], g_b[0], atol=0.05, rtol=1e-3)
    assert 0.05 < m_t.mean() < 0.9
    # inside a primitive the mask is exactly its opacity, and no pile of faces pushes it past the
    # union of the two primitives
    assert (m_t >= alpha.min() - 1e-5).float().mean() > 0.02
    assert float(m_t.detach().max()) <= float(1 - (1 - alpha).prod()) + 1e-5
    if cpu_ext.available():
        (m_c,), g_c = _grads(lambda v, a: (cpu_ext.soft_silhouette_cpp(v, faces, group, a, cam, 1.0),), [verts, alpha], w)
        torch.testing.assert_close(m_c, m_t, atol=1e-5, rtol=0)
        for a, b in zip(g_c, g_t):
            torch.testing.assert_close(a, b, atol=1e-3, rtol=1e-3)


def test_one_facing_half_of_the_faces_gives_the_same_silhouette_for_either_winding():
    prims = Primitives.random_init(3, np.array([[-0.3] * 3, [0.3] * 3]), 0.3, np.random.default_rng(4), 1)
    with torch.no_grad():
        verts = prims.world_vertices(prims.T, prims.rot6d).float()  # [3, V, 3]
    faces = prims.faces
    cam = Camera.from_gl(look_at(np.array([2.0, 1.5, 1.0]), np.zeros(3)), intrinsics(40, 36, 0.69), 40, 36)
    alpha = torch.tensor([0.9, 0.6, 0.8])
    K, V = verts.shape[:2]
    group = torch.arange(K).repeat_interleave(len(faces))
    every_face = lambda f: (f[None] + torch.arange(K)[:, None, None] * V).reshape(-1, 3)  # noqa: E731
    full = soft_silhouette_brute_force(verts.reshape(-1, 3), every_face(faces), group, alpha, cam, 1.0)
    for f in (faces, faces[:, [0, 2, 1]]):  # front or back half: either covers the silhouette
        keep = front_facing(verts, f, cam.centre).reshape(-1)
        assert 0.3 < float(keep.float().mean()) < 0.7
        culled = soft_silhouette_brute_force(verts.reshape(-1, 3), every_face(f)[keep], group[keep], alpha, cam, 1.0)
        assert float(full.max()) > 0.5 and torch.allclose(culled, full, atol=1e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="gsplat backend needs CUDA")
def test_gsplat_matches_torch():  # pragma: no cover - runs only where CUDA exists
    from method.render import render_gaussians
    means, covs, opac, cols, cam = _scene(n=300, seed=0)
    ref, ref_a = render_gaussians(means, covs, opac, cols, cam, torch.ones(3), "torch")
    cam.w2c = cam.w2c.cuda()
    out, out_a = render_gaussians(means.cuda(), covs.cuda(), opac.cuda(), cols.cuda(), cam, torch.ones(3).cuda(), "gsplat")
    torch.testing.assert_close(out.cpu(), ref, atol=2e-2, rtol=0)


def _eval_loss(trainer):
    with torch.no_grad():
        return float(np.mean([float(sum(trainer.losses(i).values())) for i in range(len(trainer.data.times))]))


def test_twenty_iterations_reduce_the_loss(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run")
    tr.build_optimizer()
    before = _eval_loss(tr)
    info = tr.run()
    assert info["iterations"] == 20
    tr.iteration = 0  # evaluate with the warm-up loss terms, as before
    tr._stage = None
    assert _eval_loss(tr) < before
    assert (tmp_path / "run" / "checkpoint.pt").is_file()


def test_interrupted_training_resumes_to_the_same_state(tiny_door, tmp_path):
    full = tiny_trainer(tiny_door, tmp_path / "full", (4, 8, 2))
    full.run()
    part = tiny_trainer(tiny_door, tmp_path / "part", (4, 8, 2))
    part.total = 7  # "killed" after 7 iterations (a checkpoint is written at the end)
    part.run()
    resumed = tiny_trainer(tiny_door, tmp_path / "part", (4, 8, 2))
    info = resumed.run()
    assert info["resumed"] and info["iterations"] == 14
    for (n, a), (_, b) in zip(full.model.state_dict().items(), resumed.model.state_dict().items()):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4, msg=n)


def test_a_checkpoint_of_another_version_or_configuration_is_refused_by_name(tiny_door, tmp_path):
    from dynprim_bench.sequence import load_sequence
    from method.train import CHECKPOINT_VERSION
    cfg = apply_overrides(preset("cpu", "door"), {"model": {"n_gs": 10, "n_primitives": 3},
                                                  "train": {"resolution": 32, "warmup_iters": 1, "main_iters": 1, "refine_iters": 0}})
    data = TrainingData.from_sequence(load_sequence(tiny_door), 32, crop=cfg.train.crop)
    tr = Trainer(cfg, data, tmp_path, progress=False)
    tr.run()
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert ckpt["version"] == CHECKPOINT_VERSION
    other = apply_overrides(cfg, {"train": {"main_iters": 2}})
    with pytest.raises(ValueError, match=r"written with another configuration \(train.main_iters: 1 -> 2\); to retrain"):
        Trainer(other, data, tmp_path, progress=False).try_resume()
    # written before an option existed: read as that option's default, the code's behaviour then
    older = {**ckpt, "config": {**ckpt["config"], "train": {k: v for k, v in ckpt["config"]["train"].items() if k != "seed"}}}
    torch.save(older, tmp_path / "checkpoint.pt")
    assert Trainer(cfg, data, tmp_path, progress=False).try_resume()  # the preset's seed is the default, 0
    older["config"]["train"].pop("ckpt_every")  # the cpu preset's 250 is not the default 1,000
    torch.save(older, tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError, match="written with another configuration"):
        Trainer(cfg, data, tmp_path, progress=False).try_resume()
    # written with an option since removed: reloads where it was off, is refused where it was on
    removed = {"track_iters": 0, "track_lr": 2e-3, "track_fit_iters": 1000}
    older = {**ckpt, "config": {**ckpt["config"], "train": {**ckpt["config"]["train"], **removed},
                                "loss": {**ckpt["config"]["loss"], "rigid": 0.0, "rigid_k": 4}}}
    torch.save(older, tmp_path / "checkpoint.pt")
    assert Trainer(cfg, data, tmp_path, progress=False).try_resume()
    for section, key, on, change in (("train", "track_iters", 10, r"train.track_iters: 10 -> unset"),
                                     ("loss", "rigid", 0.1, r"loss.rigid: 0.1 -> unset")):
        bad = {**older, "config": {**older["config"], section: {**older["config"][section], key: on}}}
        torch.save(bad, tmp_path / "checkpoint.pt")
        with pytest.raises(ValueError, match=change):
            Trainer(cfg, data, tmp_path, progress=False).try_resume()
    ckpt["version"] = CHECKPOINT_VERSION - 1
    torch.save(ckpt, tmp_path / "checkpoint.pt")
    with pytest.raises(ValueError, match=f"checkpoint version {CHECKPOINT_VERSION - 1}.*this code reads {CHECKPOINT_VERSION}"):
        Trainer(cfg, data, tmp_path, progress=False).try_resume()


def test_crop_boxes_are_one_square_side_around_each_mask():
    a = np.zeros((40, 60), bool)
    a[10:20, 5:13] = True  # 8 wide, 10 high
    b = np.zeros((40, 60), bool)
    b[0:4, 50:60] = True  # 10 wide, 4 high, at the border
    boxes = crop_boxes([a, b, np.zeros((40, 60), bool)], 1.5)
    assert boxes == [(9 - 8, 15 - 8, 15), (55 - 8, 2 - 8, 15), (30 - 8, 20 - 8, 15)]  # side ceil(1.5 x 10)


def test_cropped_training_views_keep_the_object_where_the_camera_projects_it(tiny_door):
    from dynprim_bench.sequence import load_sequence

    seq = load_sequence(tiny_door)
    full = TrainingData.from_sequence(seq, 64)
    crop = TrainingData.from_sequence(seq, 32, crop=1.2)
    assert crop.images.shape[1:3] == (32, 32) and crop.masks.mean() > 2 * full.masks.mean()
    assert crop.pixel_scale == pytest.approx(32 / crop_boxes([m > 0 for m in full.masks.numpy()], 1.2)[0][2])
    for i in range(len(seq.times)):
        cam = crop.cameras[i]
        px = cam.project(cam.to_camera(torch.tensor(seq.gt_vertices[i], dtype=torch.float32))).numpy()
        assert (px >= 0).all() and (px < 32).all()  # the whole object is inside the crop
        ix = np.clip(px.astype(int), 0, 31)
        assert crop.masks[i][ix[:, 1], ix[:, 0]].float().mean() > 0.9  # and lands on its own mask


def test_silhouette_binding_vetoes_the_nearest_primitive_when_its_motion_leaves_the_masks():
    from method import binding
    c2w = np.eye(4)
    c2w[2, 3] = 4.0  # OpenGL camera on +z looking down at the origin
    w2c = np.linalg.inv(c2w)[None].repeat(2, 0)
    intr = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    mask = np.zeros((100, 100), bool)
    mask[45:55, 45:55] = True  # the object sits at the image centre in both views
    move = np.eye(4)
    move[0, 3] = 1.0  # primitive 1 slides 1 unit along x (25 px) in the second view's time
    rel = np.stack([np.stack([np.eye(4), np.eye(4)]), np.stack([np.eye(4), move])])  # [V=2, K=2, 4, 4]
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 10.0]])  # the second point is behind the camera
    counts = binding.silhouette_counts(points, rel, [mask, mask], w2c, intr, np.array([True, True]))
    np.testing.assert_array_equal(counts, [[2, 0], [1, 0]])
    u, v, depth = binding.project(points[:1], w2c[0], intr)
    assert (u[0], v[0], depth[0]) == (50.0, 50.0, 4.0)
    sdf = np.array([[0.2, 0.0], [-0.1, 0.1]])  # primitive 1 is nearer to point 0
    assert binding.bind_with_silhouettes(sdf, counts, np.array([True, True])).tolist() == [0, 0]
    tied = np.array([[2, 0], [2, 0]])
    assert binding.bind_with_silhouettes(sdf, tied, np.array([True, True])).tolist() == [1, 0]  # tie: nearest
    assert binding.bind_with_silhouettes(sdf, counts, np.array([False, True])).tolist() == [1, 1]  # dead ones never
    near_best = np.array([[20, 0], [19, 0]])  # the nearer primitive leaves one mask of 20
    assert binding.bind_with_silhouettes(sdf, near_best, np.array([True, True]), tolerance=0.0).tolist() == [0, 0]
    assert binding.bind_with_silhouettes(sdf, near_best, np.array([True, True]), tolerance=0.1).tolist() == [1, 0]
    assert binding.bind_with_silhouettes(sdf, np.array([[20, 0], [17, 0]]), np.array([True, True]), tolerance=0.1).tolist() == [0, 0]


def test_signed_surface_distance_to_a_spherical_primitive(tiny_door):
    from dataclasses import replace

    from dynprim_bench.sequence import load_sequence
    from method.adapter import DPrismMethod
    from method.model import DPrism
    seq = load_sequence(tiny_door)
    model = DPrism(replace(preset("cpu", "door").model, n_primitives=2, ico_level=2), seq.motion_range, len(seq.times),
                   np.random.default_rng(0))
    with torch.no_grad():
        model.prims.e_raw.zero_()  # e = 1: spheres
        model.prims.log_scale.fill_(float(np.log(0.2 / float(model.prims.s_scene))))  # radius 0.2
        model.prims.T.copy_(torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    method = DPrismMethod()
    method.model, method.alive = model, np.array([True, False])
    d = method.signed_distance(np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.0], [0.0, 0.3, 0.0]]), 0.0)
    np.testing.assert_allclose(d[0], [0.3, -0.1, 0.1], atol=0.01)  # an icosphere of radius 0.2, inside negative
    assert np.isinf(d[1]).all()  # a primitive that does not answer


def test_track_moves_each_point_with_its_own_primitive_from_the_canonical_time():
    from method.adapter import DPrismMethod
    turn = np.eye(4)
    turn[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 degrees about z
    slide = np.eye(4)
    slide[0, 3] = 1.0
    start = np.eye(4)
    start[2, 3] = 0.5  # primitive 1 sits at z = 0.5 at the canonical time 0
    poses = {0.0: np.stack([np.eye(4), start]), 1.0: np.stack([slide, turn @ start])}  # [K=2, 4, 4] per time
    method = DPrismMethod(motion="primitive")
    method._poses = lambda times: np.stack([poses[float(t)] for t in times])
    points = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.5], [0.0, 2.0, 0.0]])
    method._owner = lambda query: np.array([1, 0, 1])
    query = TrackQuery(points, 0.0, np.zeros(3, int), np.zeros((3, 3)), 0)
    out = method.track(query, np.array([0.0, 1.0]))
    np.testing.assert_allclose(out[0], points)  # the canonical time leaves every point in place
    np.testing.assert_allclose(out[1], [[0.0, 1.0, 0.0], [2.0, 0.0, 0.5], [-2.0, 0.0, 0.0]], atol=1e-12)


def test_rigid_parts_gives_each_part_its_least_squares_rigid_motion():
    from method.adapter import rigid_parts
    square = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    pair = np.array([[5.0, 0, 0], [6, 0, 0]])
    points = np.vstack([square, pair])
    part = np.array([0, 0, 0, 0, 1, 1])
    tracks = np.stack([points, points + [1.0, 0, 0]])  # [T=2, N, 3]: everything slides 1 along x at t1
    tracks[1, 0, 0] += 0.4  # one point of the square slides 0.4 further, radially (no turn)
    tracks[1, 5] = [6.0, 3.0, 0.0]  # the pair is not rigid, but a part of two points keeps its tracks
    out = rigid_parts(tracks, points, part)
    np.testing.assert_allclose(out[0], points, atol=1e-12)
    np.testing.assert_allclose(out[1, :4], square + [1.1, 0, 0], atol=1e-12)  # the mean slide, no rotation
    np.testing.assert_array_equal(out[1, 4:], tracks[1, 4:])
    turn = np.eye(4)
    turn[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    rigid = np.stack([points, points @ turn[:3, :3].T + [0, 0, 2.0]])
    np.testing.assert_allclose(rigid_parts(rigid, points, part), rigid, atol=1e-12)  # rigid tracks stay as they are


def test_rigid_parts_holds_a_part_that_only_jitters_still():
    from method.adapter import rigid_parts
    rng = np.random.default_rng(0)
    points = rng.uniform(-1, 1, (40, 3))
    part = np.repeat([0, 1], 20)
    tracks = np.repeat(points[None], 5, 0) + rng.normal(0, 0.003, (5, 40, 3))  # both parts jitter by ~3 mm
    tracks[1:, 20:] += [0.05, 0.0, 0.0]  # part 1 also slides 0.05 from t1 on (mean over frames 0.04)
    out = rigid_parts(tracks, points, part, still_tol=0.02)
    np.testing.assert_array_equal(out[:, :20], np.repeat(points[None, :20], 5, 0))  # held exactly
    np.testing.assert_allclose(out[1:, 20:].mean(1) - points[20:].mean(0), [[0.05, 0, 0]] * 4, atol=0.003)  # followed
    assert not np.array_equal(rigid_parts(tracks, points, part)[:, :20], out[:, :20])  # still_tol 0: the jitter's fit


def test_part_motion_moves_the_points_of_a_part_as_one_body():
    from method.adapter import DPrismMethod
    method = DPrismMethod()  # motion=part
    slide = np.eye(4)
    slide[0, 3] = 0.4  # primitive 1 slides 0.4 along x at t = 1, primitive 0 stays
    method._poses = lambda times: np.stack([np.stack([np.eye(4), slide if t else np.eye(4)]) for t in times])
    points = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]])
    method._owner = lambda query: np.array([0, 0, 1, 1])
    method._parts = lambda times, c: (np.array([0, 0]), [])  # both primitives in one part
    query = TrackQuery(points, 0.0, np.zeros(4, int), np.zeros((4, 3)), 0)
    out = method.track(query, np.array([0.0, 1.0]))
    np.testing.assert_allclose(out[0], points, atol=1e-12)
    np.testing.assert_allclose(out[1], points + [0.2, 0, 0], atol=1e-12)  # the best rigid fit: half the slide, no turn
    method._parts = lambda times, c: (np.array([0, 1]), [])  # two parts: each keeps its primitive's motion
    np.testing.assert_allclose(method.track(query, np.array([0.0, 1.0]))[1], points + [[0, 0, 0], [0, 0, 0], [0.4, 0, 0], [0.4, 0, 0]], atol=1e-12)
    with pytest.raises(BenchmarkError, match="unknown motion"):
        DPrismMethod(motion="wobbly").track(query, np.array([0.0]))
    for bad, message in (({"motion": "wobbly"}, "unknown motion"), ({"binding": "closest"}, "unknown binding"),
                         ({"binding_tolerance": 1.5}, "binding_tolerance must be")):
        with pytest.raises(BenchmarkError, match=message):
            DPrismMethod(**bad).fit(None, None)  # named before the sequence is read or anything trains


def test_the_network_sees_the_canonical_centres_without_gradient(tiny_door):
    from dataclasses import replace

    from dynprim_bench.sequence import load_sequence
    from method.model import DPrism
    seq = load_sequence(tiny_door)
    model = DPrism(replace(preset("cpu", "door").model, n_primitives=3, se3=False), seq.motion_range, len(seq.times), np.random.default_rng(0))
    torch.nn.init.normal_(model.deform.d_T.weight)  # a network that moves things
    T, _, dT, _ = model.pose_params(0.4)
    dT.sum().backward(retain_graph=True)
    assert model.prims.T.grad is None or model.prims.T.grad.abs().sum() == 0  # dT does not reach T
    model.prims.T.grad = None
    T.sum().backward()
    torch.testing.assert_close(model.prims.T.grad, torch.ones_like(model.prims.T))  # T + dT: only directly


def _dead_last_layer_net():
    torch.manual_seed(0)
    net = DeformNetwork(depth=4, width=8)
    with torch.no_grad():
        net.layers[-1].bias.fill_(-1e3)  # no unit of the last hidden layer is positive for any input
        torch.nn.init.normal_(net.d_T.weight)
        net.d_T.bias.fill_(0.3)
    return net


def test_dead_units_are_counted_per_layer():
    live = [int(m.sum()) for m in live_unit_masks(_dead_last_layer_net(), torch.rand(5, 3), torch.linspace(0, 1, 4))]
    assert len(live) == 4 and live[-1] == 0 and all(0 < n <= 8 for n in live[:-1])


def test_recycling_revives_dead_units_without_changing_the_output_and_clears_their_adam_moments():
    net, T, times = _dead_last_layer_net(), torch.rand(5, 3), torch.linspace(0, 1, 4)
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    out, _ = net(T, times[1])
    out.sum().backward()
    optimizer.step()  # Adam now holds moments for every parameter
    live_before = live_unit_masks(net, T, times)
    before = [net(T, t)[0].detach() for t in times]
    n = recycle_dead_units(net, [~m for m in live_before], optimizer, torch.Generator().manual_seed(0))
    assert n == sum(int((~m).sum()) for m in live_before) and n >= 8
    for t, b in zip(times, before):
        torch.testing.assert_close(net(T, t)[0], b)  # outgoing weights of the new units are zero
    assert int(live_unit_masks(net, T, times)[-1].sum()) > 0
    assert float(net.d_T.weight.detach().abs().sum()) == 0  # every last-layer unit was dead: all its outgoing weights reset
    last = net.layers[-1]
    assert float(optimizer.state[last.weight]["exp_avg"].abs().sum()) == 0
    assert float(optimizer.state[net.d_T.weight]["exp_avg_sq"].abs().sum()) == 0
    optimizer.zero_grad()
    net(T, times[2])[0].sum().backward()
    assert float(net.d_T.weight.grad.abs().sum()) > 0  # the output depends on the network again


def test_recycling_is_seeded():
    a, b = _dead_last_layer_net(), _dead_last_layer_net()
    T, times = torch.rand(5, 3), torch.linspace(0, 1, 4)
    for net in (a, b):
        recycle_dead_units(net, [~m for m in live_unit_masks(net, T, times)], None, torch.Generator().manual_seed(3))
    for (name, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        torch.testing.assert_close(x, y, msg=name)


def test_trainer_recycles_a_network_whose_last_layer_died_and_keeps_the_count_through_a_resume(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (2, 6, 0), recycle_every=3)
    with torch.no_grad():
        tr.model.deform.layers[-1].bias.fill_(-1e3)
    info = tr.run()
    assert info["recycled_units"] >= 128  # the dead last layer at least, at iteration 5
    resumed = tiny_trainer(tiny_door, tmp_path / "run", (2, 6, 0), recycle_every=3)
    resumed.try_resume()
    assert resumed.recycled == info["recycled_units"]
    alive = tiny_trainer(tiny_door, tmp_path / "alive", (2, 6, 0), recycle_every=3)
    assert alive.run()["recycled_units"] == 0  # a network whose last layer lives is left alone


TINY_RUN_OPTIONS = {"model": {"n_gs": 30, "n_primitives": 4}, "control": {"enabled": False},
                    "train": {"resolution": 32, "warmup_iters": 2, "main_iters": 3, "refine_iters": 0}}


@pytest.fixture(scope="module")
def tiny_run(tiny_door, tmp_path_factory):
    """A finished 5-iteration D-Prism run of the tiny door, for the benchmarks/ diagnostics."""
    from dynprim_bench.sequence import load_sequence
    from method.adapter import DPrismMethod

    run = tmp_path_factory.mktemp("tiny_run")
    DPrismMethod(progress=False, **TINY_RUN_OPTIONS).make_trainer(load_sequence(tiny_door), run).run()
    return run


def test_training_view_script_writes_training_image_beside_render(tiny_door, tiny_run, tmp_path):
    import json
    import subprocess
    import sys

    import imageio.v3 as iio

    script = [sys.executable, "benchmarks/dprism_train_views.py", "--data", str(tiny_door), "--options", json.dumps(TINY_RUN_OPTIONS)]
    done = subprocess.run([*script, "--run", str(tiny_run), "--times", "0,1", "--zoom", "2", "--out", str(tmp_path / "v.png")],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "training-view PSNR" in done.stdout and "nan" not in done.stdout
    assert iio.imread(tmp_path / "v.png").shape == (2 * 32 * 2, 2 * 32 * 2, 3)  # 2 frames x (image | render), zoom 2
    missing = subprocess.run([*script, "--run", str(tmp_path / "none")], capture_output=True, text=True)
    assert missing.returncode != 0 and "no checkpoint.pt" in missing.stderr
    assert not (tmp_path / "none").exists()  # nothing written for a missing run


def test_gt_motion_loss_script_equals_the_trained_loss_when_no_primitive_carries_a_part(tiny_door, tiny_run):
    import json
    import subprocess
    import sys

    script = [sys.executable, "benchmarks/dprism_gt_motion_loss.py", "--data", str(tiny_door), "--run", str(tiny_run),
              "--options", json.dumps(TINY_RUN_OPTIONS), "--every", "1"]
    columns = lambda out: [line.split(" | ")[2:] for line in out.splitlines() if line.startswith(("[", "all"))]  # noqa: E731
    none = subprocess.run([*script, "--share", "1.01"], capture_output=True, text=True)  # a share no primitive exceeds
    assert none.returncode == 0, none.stderr
    rows = columns(none.stdout)
    assert len(rows) == 6 and all(len(r) == 3 and len(set(r)) == 1 for r in rows)  # nothing moved or held: one loss
    some = subprocess.run([*script, "--share", "0.0"], capture_output=True, text=True)  # every primitive on a moving part carries it
    assert some.returncode == 0, some.stderr
    assert any(trained != moved for trained, moved, _ in columns(some.stdout))


@pytest.mark.parametrize("e, x", [
    ((0.1, 0.1), (2.0, 0.5, 0.0)),  # box-like, a point 200 x its width away: f ~ e^106 > float32's max
    ((0.75, 0.18), (0.0, 0.01, 0.0)),  # on the y axis: |x/s1|^(2/e2) underflows to 0, and e2/e1 < 1
    # the orbit chair's iteration 4837: f = 6e37 is finite, but d f / d(e2/e1) = f log xz = 3.6e38 is not
    ((0.12083811, 1.8289387), (1.8815249, 0.0042102, 2.4183350)),
])
def test_radial_sdf_has_a_finite_gradient_where_the_inside_outside_terms_leave_float32(e, x):
    from method.losses import loss_over
    from method.primitives import radial_sdf

    e = torch.tensor([e], requires_grad=True)
    s = torch.tensor([[0.01, 0.02, 0.4]], requires_grad=True)
    x = torch.tensor([[x]])
    x64, e64, s64 = x.double(), e.detach().double(), s.detach().double()
    exact = x64.norm(dim=-1) * (1 - inside_outside(x64, e64, s64).clamp_min(1e-6) ** (-e64[:, None, 0] / 2))
    torch.testing.assert_close(radial_sdf(x, e, s).double(), exact, rtol=1e-5, atol=1e-7)
    # L_over there is clamped (0 or not), and its gradient was NaN (0 x inf): it must be finite
    loss_over(x[0], torch.zeros(1, 3), torch.eye(3)[None], e, s, torch.ones(1)).backward()
    assert torch.isfinite(e.grad).all() and torch.isfinite(s.grad).all()


def test_radial_sdf_is_the_plain_formula_to_float_rounding_where_f_is_moderate():
    from method.primitives import EPS, radial_sdf

    gen = torch.Generator().manual_seed(0)
    e = 0.1 + 1.8 * torch.rand(4, 2, generator=gen)
    s = 0.05 + torch.rand(4, 3, generator=gen)
    x = torch.randn(4, 50, 3, generator=gen)
    f = inside_outside(x.double(), e.double(), s.double())
    assert (f < 1e30).all()
    plain = x.double().norm(dim=-1) * (1 - f.clamp_min(EPS) ** (-e.double()[:, None, 0] / 2))
    torch.testing.assert_close(radial_sdf(x, e, s).double(), plain, rtol=1e-5, atol=1e-6)


def test_a_non_finite_gradient_stops_training_before_the_parameters_change(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (2, 4, 0))
    tr.run()
    before = {n: p.detach().clone() for n, p in tr.model.named_parameters()}
    hook = tr.model.gaussians.sh.register_hook(lambda g: g * float("nan"))
    with pytest.raises(FloatingPointError, match=r"iteration 6 \(refine stage\).*gaussians\.sh"):
        tr.step()
    hook.remove()
    for n, p in tr.model.named_parameters():
        assert torch.equal(p, before[n]), n
