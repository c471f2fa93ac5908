"""The compiled training-view path (method/render/cpu_ext.py, csrc/) against its PyTorch twins:
the bound Gaussians' projection, the one-call splat + silhouette, thread-count independence, and
the model's render through either backend. Plus the faster PyTorch pieces beside their references
(SSIM as banded matrix products, the deformation network over several times in one pass)."""
import numpy as np
import pytest
import torch

from generators.camera_path import intrinsics, look_at
from method import losses
from method.gaussians import TAU_S, BoundGaussians, eval_sh, gaussian_frames
from method.primitives import Primitives
from method.render import cpu_ext, front_facing
from method.render.camera import Camera
from method.render.silhouette_torch import soft_silhouette
from method.render.splat_torch import project_gaussians, rasterize_tiles

from conftest import tiny_trainer

needs_kernels = pytest.mark.skipif(not cpu_ext.available(), reason="compiled CPU kernels could not be built")


def _bound_scene(sh_degree=1, seed=0, K=4, n=60, size=(56, 48)):
    """K random primitives with n bound Gaussians each (neighbours on the posed shapes) and a camera."""
    prims = Primitives.random_init(K, np.array([[-0.35] * 3, [0.35] * 3]), 0.3, np.random.default_rng(seed), 1)
    g = BoundGaussians(prims.faces, n, K, sh_degree, np.random.default_rng(seed + 1), prims.ico_vertices)
    with torch.no_grad():
        verts = prims.world_vertices(prims.T, prims.rot6d)
        g.refresh_neighbours(verts, prims.faces)
        g.sh.normal_(generator=torch.Generator().manual_seed(seed))
    cam = Camera.from_gl(look_at(np.array([1.6, 1.3, 0.9]), np.zeros(3)), intrinsics(*size, 0.69), *size)
    return prims, g, verts.detach(), cam


def _projected_torch(g, centres, sh, opac, cam):
    R, dmax = gaussian_frames(centres, g.neighbours)
    scale = torch.stack([torch.full_like(dmax, TAU_S), dmax, dmax], -1)
    covs = R @ torch.diag_embed(scale ** 2) @ R.transpose(1, 2)
    dirs = torch.nn.functional.normalize(centres - cam.centre[None], dim=-1)
    colours = (eval_sh(g.sh_degree, sh, dirs) + 0.5).clamp_min(0.0)
    return project_gaussians(centres, covs, opac, colours, cam)


@needs_kernels
@pytest.mark.parametrize("sh_degree", [0, 1])
def test_compiled_bound_gaussian_projection_matches_the_pytorch_frames_covariances_colours_and_projection(sh_degree):
    prims, g, verts, cam = _bound_scene(sh_degree)
    centres0 = g.centres(verts, prims.faces).detach()
    opac = torch.rand(len(g), generator=torch.Generator().manual_seed(3))
    weights = None
    results = []
    for compiled in (False, True):
        c = centres0.clone().requires_grad_(True)
        sh = g.sh.detach().clone().requires_grad_(True)
        p = (cpu_ext.project_bound_gaussians_cpp(c, g.neighbours, sh, opac, cam) if compiled
             else _projected_torch(g, c, sh, opac, cam))
        outs = (p.means2d, p.conics, p.colours)
        weights = weights or [torch.randn(o.shape, generator=torch.Generator().manual_seed(i)) for i, o in enumerate(outs)]
        grads = torch.autograd.grad(sum((o * w).sum() for o, w in zip(outs, weights)), [c, sh])
        results.append(((p.means2d, p.conics, p.depths, p.radii, p.colours), grads))
    (ref, ref_grads), (got, got_grads) = results
    for name, a, b in zip(("means2d", "conics", "depths", "radii", "colours"), got, ref):
        torch.testing.assert_close(a.detach(), b.detach(), rtol=1e-4, atol=1e-5, msg=name)
    assert bool((got[3] > 0).all())  # every Gaussian is in front of the camera here
    for name, a, b in zip(("d centres", "d sh"), got_grads, ref_grads):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4 * float(b.abs().max()), msg=name)


def _front_scene(seed=0):
    """The front faces of K primitives (as DPrism.render passes them) and bound Gaussians on them."""
    prims, g, verts, cam = _bound_scene(seed=seed)
    K, V = verts.shape[:2]
    ks = torch.arange(K)
    front = front_facing(verts, prims.faces, cam.centre).reshape(-1)
    faces = (prims.faces[None] + ks[:, None, None] * V).reshape(-1, 3)[front]
    group = ks.repeat_interleave(prims.faces.shape[0])[front]
    return prims, g, verts, cam, faces, group


def _view(compiled, prims, g, verts, cam, faces, group, inputs):
    centres_src, alpha = inputs
    centres = g.centres(centres_src, prims.faces)
    opac = alpha[g.primitive]
    p = (cpu_ext.project_bound_gaussians_cpp(centres, g.neighbours, g.sh, opac, cam) if compiled
         else _projected_torch(g, centres, g.sh, opac, cam))
    bg = torch.ones(3)
    if compiled:
        return cpu_ext.render_view_cpp(p, bg, centres_src.reshape(-1, 3), faces, group, alpha, cam, 1.0)
    rgb, a = rasterize_tiles(p, cam, bg)
    return rgb, a, soft_silhouette(centres_src.reshape(-1, 3), faces, group, alpha, cam, 1.0)


@needs_kernels
@pytest.mark.parametrize("seed", [0, 1])
def test_one_call_splat_and_silhouette_match_the_pytorch_renderers_with_their_gradients(seed):
    prims, g, verts, cam, faces, group = _front_scene(seed)
    alpha = torch.tensor([0.9, 0.6, 0.8, 0.7])
    w = [torch.rand(cam.height, cam.width, 3, generator=torch.Generator().manual_seed(5)),
         torch.rand(cam.height, cam.width, generator=torch.Generator().manual_seed(6)),
         torch.rand(cam.height, cam.width, generator=torch.Generator().manual_seed(7))]
    results = []
    for compiled in (False, True):
        v, a = verts.clone().requires_grad_(True), alpha.clone().requires_grad_(True)
        outs = _view(compiled, prims, g, verts, cam, faces, group, (v, a))
        grads = torch.autograd.grad(sum((o * x).sum() for o, x in zip(outs, w)), [v, a])
        results.append(([o.detach() for o in outs], grads))
    (ref, ref_grads), (got, got_grads) = results
    assert 0.05 < float(ref[2].mean()) < 0.9 and float(ref[1].mean()) > 0.05  # both renderers see the primitives
    for name, a, b in zip(("rgb", "alpha", "mask"), got, ref):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-5, msg=name)
    for name, a, b in zip(("d vertices", "d opacity"), got_grads, ref_grads):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-3 * float(b.abs().max()), msg=name)


@needs_kernels
def test_the_compiled_view_gives_the_same_bits_at_one_and_two_threads():
    prims, g, verts, cam, faces, group = _front_scene(2)
    alpha = torch.tensor([0.9, 0.6, 0.8, 0.7])
    runs = []
    for threads in (1, 2):
        with cpu_ext.threads_for_kernels(threads):
            v, a = verts.clone().requires_grad_(True), alpha.clone().requires_grad_(True)
            outs = _view(True, prims, g, verts, cam, faces, group, (v, a))
            grads = torch.autograd.grad(sum(o.sum() * (i + 1) for i, o in enumerate(outs)), [v, a])
            runs.append([o.detach() for o in outs] + list(grads))
    for x, y in zip(*runs):
        assert torch.equal(x, y)


def test_threads_for_kernels_sets_one_aten_thread_inside_and_restores_the_count_after():
    before = torch.get_num_threads()
    with cpu_ext.threads_for_kernels(2):
        assert torch.get_num_threads() == 1 and cpu_ext.kernel_threads() == 2
    assert torch.get_num_threads() == before and cpu_ext.kernel_threads() == before


@needs_kernels
def test_the_models_render_is_the_same_through_the_compiled_and_the_pytorch_backend(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (3, 3, 0))
    tr.run()
    m, i = tr.model, 4
    params = [m.prims.T, m.prims.e_raw, m.prims.opacity_raw, m.gaussians.sh]
    results = {}
    for backend in ("torch", "cpp"):
        for p in params:
            p.requires_grad_(True)
            p.grad = None
        out = m.render(tr.data.cameras[i], float(tr.data.times[i]), tr.bg, backend=backend)
        (losses.loss_gs(out["rgb"], tr.data.images[i]) + losses.loss_mask(out["mask"], tr.data.masks[i])).backward()
        results[backend] = [out["rgb"].detach(), out["mask"].detach()] + [p.grad.clone() for p in params]
    for a, b in zip(results["cpp"][:2], results["torch"][:2]):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-5)
    for a, b in zip(results["cpp"][2:], results["torch"][2:]):
        torch.testing.assert_close(a, b, rtol=1e-3, atol=1e-3 * float(b.abs().max()))


def test_ssim_as_banded_matrix_products_equals_the_convolution_reference_with_its_gradient():
    gen = torch.Generator().manual_seed(0)
    for shape in ((64, 64, 3), (37, 50, 3)):
        a = torch.rand(shape, generator=gen).requires_grad_(True)
        b = torch.rand(shape, generator=gen)
        fast, ref = losses.ssim_torch(a, b), losses.ssim_conv(a, b)
        torch.testing.assert_close(fast, ref, rtol=0, atol=1e-6)
        torch.testing.assert_close(torch.autograd.grad(fast, a)[0], torch.autograd.grad(ref, a)[0], rtol=1e-4, atol=1e-8)
    same = torch.rand(20, 20, 3, generator=gen)
    assert float(losses.ssim_torch(same, same)) == pytest.approx(1.0, abs=1e-6)


def test_the_network_over_several_times_in_one_pass_equals_one_pass_per_time(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (0, 0, 0))
    m = tr.model
    with torch.no_grad():
        m.deform.d_T.weight.normal_(0, 0.05)  # heads that are not zero, so the offsets differ by time
        m.deform.d_R.weight.normal_(0, 0.05)
        times = [0.0, 0.3, 0.7]
        dT, dR = m.offsets_at(times)
        posed, rots, moved = m.posed_window(times, at=1)
        for k, t in enumerate(times):
            one_T, one_R = m.offsets(t)
            torch.testing.assert_close(dT[k], one_T, rtol=1e-4, atol=1e-5)
            torch.testing.assert_close(dR[k], one_R, rtol=1e-4, atol=1e-5)
        single = m.pose(0.3)
        assert float((dT[0] - dT[2]).abs().max()) > 1e-3
    torch.testing.assert_close(posed.vertices, single.vertices, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(rots[1], single.rot6d, rtol=1e-4, atol=1e-5)


@needs_kernels
def test_training_gives_the_same_bits_at_one_and_two_threads(tiny_door, tmp_path):
    states = []
    before = torch.get_num_threads()
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            tr = tiny_trainer(tiny_door, tmp_path / f"run{threads}", (3, 4, 1))
            assert tr.backend == "cpp" and tr.threads == threads
            tr.run()
            states.append({k: v.clone() for k, v in tr.model.state_dict().items()})
    finally:
        torch.set_num_threads(before)
    for name, value in states[0].items():
        assert torch.equal(value, states[1][name]), name
