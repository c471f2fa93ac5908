import numpy as np
from scipy.spatial.distance import cdist
import pytest
import trimesh

from dynprim_bench.errors import InconsistentTopologyError
from dynprim_bench.metrics import geometry, image, tracking
from dynprim_bench.metrics.lpips import load_lpips


def test_constant_offset_gives_epe_of_its_length_and_step_deltas():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(5, 100, 3))
    d = np.array([0.03, 0.04, 0.0])  # |d| = 0.05
    err = tracking.tracking_errors(gt + d, gt)
    assert tracking.epe(err) == pytest.approx(0.05, abs=1e-12)
    assert tracking.delta_3d(err, 0.05 + 1e-9) == 1.0
    assert tracking.delta_3d(err, 0.05 - 1e-9) == 0.0
    np.testing.assert_allclose(tracking.per_frame_epe(err), np.full(5, 0.05))


def test_delta_counts_pairs_strictly_below_threshold():
    err = np.array([[0.0, 0.05, 0.099, 0.1], [0.2, 0.01, 0.1, 0.5]])
    assert tracking.delta_3d(err, 0.05) == pytest.approx(2 / 8)
    assert tracking.delta_3d(err, 0.10) == pytest.approx(4 / 8)
    assert tracking.epe(err) == pytest.approx(err.mean())


def test_per_part_epe():
    err = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 5.0]])
    out = tracking.per_part_epe(err, np.array([0, 1, 0]), 3)
    np.testing.assert_allclose(out[:2], [3.0, 2.0])
    assert np.isnan(out[2])


def test_barycentric_samples_lie_on_the_mesh_and_follow_it():
    mesh = trimesh.creation.box()
    fi, bary = tracking.sample_surface(mesh.vertices, mesh.faces, 500, seed=3)
    pts = tracking.points_on_mesh(mesh.vertices, mesh.faces, fi, bary)
    assert np.abs(np.abs(pts).max(axis=1) - 0.5).max() < 1e-12  # on the unit box surface
    fi2, bary2 = tracking.sample_surface(mesh.vertices, mesh.faces, 500, seed=3)
    np.testing.assert_array_equal(fi, fi2)  # seeded
    moved = np.stack([mesh.vertices, mesh.vertices + [1.0, 2.0, 3.0]])
    np.testing.assert_allclose(tracking.points_on_mesh(moved, mesh.faces, fi, bary)[1], pts + [1, 2, 3])


def test_chamfer_on_hand_computed_sets():
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    # a->b: min(1, 4) = 1; b->a: mean(1, 4) = 2.5; CD = 0.5 * (1 + 2.5)
    assert geometry.chamfer_distance(a, b) == pytest.approx(1.75)
    assert geometry.chamfer_distance(b, a) == pytest.approx(1.75)
    assert geometry.chamfer_distance(b, b) == 0.0


def _auction_built():
    from dynprim_bench.metrics import emd_auction
    return emd_auction.available()


SOLVERS = ["lsa", "pot", pytest.param("auction", marks=pytest.mark.skipif("not _auction_built()", reason="no compiler"))]


@pytest.mark.parametrize("solver", SOLVERS)
def test_emd_on_hand_computed_sets(solver):
    a = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    b = np.array([[1.0, 1, 0], [0.0, 1, 0]])
    assert geometry.earth_movers_distance(a, b, solver) == pytest.approx(1.0)
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(64, 3))
    assert geometry.earth_movers_distance(pts, pts[rng.permutation(64)], solver) == pytest.approx(0.0, abs=1e-12)
    # a translation by d moves every point by |d|; the matching cannot do better than |d|
    assert geometry.earth_movers_distance(pts, pts + [0.0, 0.0, 0.01], solver) == pytest.approx(0.01, abs=1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
def test_emd_with_shared_points_equals_the_full_assignment(solver):
    import ot
    line = lambda *xs: np.array([[x, 0.0, 0.0] for x in xs])
    # shared 0 and 1 stay put; 5 goes to 2: (0 + 0 + 3) / 3
    assert geometry.earth_movers_distance(line(0, 1, 5), line(2, 0, 1), solver) == pytest.approx(1.0)
    rng = np.random.default_rng(3)
    a = rng.random((120, 3))
    a[10:20] = a[0]  # duplicates inside one set: each copy pairs at most once
    b = np.concatenate([a[rng.permutation(120)[:70]], rng.random((50, 3))])
    shared_a, shared_b = geometry.shared_points(a, b)
    assert shared_a.sum() == shared_b.sum() == 70
    cost = cdist(a, b)
    full = float(np.sum(ot.emd(np.full(120, 1 / 120), np.full(120, 1 / 120), cost) * cost))
    assert geometry.earth_movers_distance(a, b, solver) == pytest.approx(full, rel=1e-9)


def test_emd_solvers_agree():
    rng = np.random.default_rng(2)
    a, b = rng.random((200, 3)), rng.random((200, 3))
    assert geometry.earth_movers_distance(a, b, "lsa") == pytest.approx(geometry.earth_movers_distance(a, b, "pot"), rel=1e-9)


def test_pot_emd_that_stops_short_of_the_optimum_is_an_error_not_a_number(monkeypatch):
    rng = np.random.default_rng(4)
    a, b = rng.random((200, 3)), rng.random((200, 3))
    monkeypatch.setattr(geometry, "POT_MAX_ITERATIONS", 10)
    with pytest.warns(UserWarning), pytest.raises(RuntimeError, match="did not reach the optimum on 200 points"):
        geometry.earth_movers_distance(a, b, "pot")


@pytest.mark.skipif("not _auction_built()", reason="no compiler")
@pytest.mark.parametrize("case", ["uniform", "shifted grid", "clusters"])
def test_auction_emd_is_within_its_certified_bound_of_the_exact_value(case):
    rng = np.random.default_rng(5)
    if case == "uniform":
        a, b = rng.random((300, 3)), rng.random((300, 3))
    elif case == "shifted grid":  # many equal costs (ties)
        g = np.stack(np.meshgrid(*[np.arange(7.0)] * 3, indexing="ij"), -1).reshape(-1, 3)
        a, b = g, g + [0.5, 0.0, 0.0]
    else:  # far-apart clusters: large and small costs in one problem
        a = rng.normal(size=(256, 3)) * 0.01 + rng.integers(0, 4, (256, 1)) * 10.0
        b = rng.normal(size=(256, 3)) * 0.01 + rng.integers(0, 4, (256, 1)) * 10.0
    exact = geometry.earth_movers_distance(a, b, "pot")
    value, bound = geometry.earth_movers_distance_bounded(a, b, "auction")
    assert 0.0 <= bound <= 1e-9
    assert exact - 1e-12 <= value <= exact + bound + 1e-12
    if case == "shifted grid":
        assert value == pytest.approx(0.5, abs=1e-12)  # every point moves by the shift, none can do better


@pytest.mark.skipif("not _auction_built()", reason="no compiler")
def test_auction_assignment_on_a_hand_made_matrix():
    from dynprim_bench.metrics.emd_auction import auction_assignment
    cost = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])  # optimum 1 + 2 + 2 = 5 (0->1, 1->0, 2->2)
    cols, gap = auction_assignment(cost)
    assert sorted(cols) == [0, 1, 2] and cost[[0, 1, 2], cols].sum() == 5.0 and 0.0 <= gap <= 3e-9
    cols, gap = auction_assignment(np.ones((4, 4)))  # all ties: any permutation
    assert sorted(cols) == [0, 1, 2, 3] and 0.0 <= gap <= 4e-9  # at most n x eps_end


def test_inconsistent_topology_is_named():
    f = np.array([[0, 1, 2]])
    with pytest.raises(InconsistentTopologyError, match="faces of frame 1 differ"):
        geometry.check_consistent([np.zeros((3, 3))] * 2, [f, f[:, ::-1]], "method 'x'")
    with pytest.raises(InconsistentTopologyError, match="vertex count changes"):
        geometry.check_consistent([np.zeros((3, 3)), np.zeros((4, 3))], f, "method 'x'")


def test_psnr_and_ssim_hand_computed():
    gt = np.full((32, 32, 3), 0.5)
    assert image.psnr(gt + 0.1, gt) == pytest.approx(20.0)  # MSE 0.01
    assert image.psnr(gt, gt) == pytest.approx(100.0)  # capped
    assert image.ssim(gt, gt) == pytest.approx(1.0)
    # constant images: SSIM = (2 mu_x mu_y + C1) / (mu_x^2 + mu_y^2 + C1), C1 = (0.01)^2
    c1 = 0.01 ** 2
    assert image.ssim(np.full((32, 32, 3), 0.25), gt) == pytest.approx((2 * 0.125 + c1) / (0.25 + 0.0625 + c1), rel=1e-6)


def test_lpips_absent_weights_are_reported_not_faked(tmp_path):
    model, why = load_lpips("alex", tmp_path)
    assert model is None and "not found" in why and str(tmp_path) in why


@pytest.mark.parametrize("backbone", ["alex", "vgg"])
def test_lpips_identical_zero_and_grows_with_noise(backbone):
    model, why = load_lpips(backbone)
    if model is None:
        pytest.skip(why)
    rng = np.random.default_rng(0)
    img = rng.random((64, 64, 3)).astype(np.float32) * 0.5 + 0.25
    small = np.clip(img + 0.02 * rng.standard_normal(img.shape), 0, 1)
    large = np.clip(img + 0.2 * rng.standard_normal(img.shape), 0, 1)
    assert model(img, img) == 0.0
    assert 0 < model(img, small) < model(img, large)


def test_lpips_vgg_on_the_differing_window_equals_the_full_image():
    model, why = load_lpips("vgg")
    if model is None:
        pytest.skip(why)
    assert model.vgg_receptive_field() == (196, 16)  # VGG16 to relu5_3
    rng = np.random.default_rng(0)
    for y, x in ((250, 230), (8, 470)):  # a patch in the middle (the window is 432 of 512 px), one at a corner
        a = np.ones((512, 496, 3), np.float32)
        b = a.copy()
        b[y:y + 20, x:x + 18] = rng.random((20, 18, 3))
        a[y + 4:y + 16, x:x + 10] = rng.random((12, 10, 3))
        full = model(a, b, crop=False)
        assert full > 1e-4
        assert model(a, b) == pytest.approx(full, rel=1e-6)


def test_a_compiled_part_that_does_not_build_is_named_and_left_to_the_fallback(tmp_path, monkeypatch, capsys):
    from dynprim_bench.compiled import build_extension

    monkeypatch.setenv("TORCH_EXTENSIONS_DIR", str(tmp_path / "ext"))
    source = tmp_path / "broken.cpp"
    source.write_text("int broken = ;\n")
    module, reason = build_extension("dynprim_broken_test", source, "test part", "using the fallback")
    assert module is None and reason
    assert "note: test part unavailable (" in capsys.readouterr().out


def test_a_stale_build_lock_from_a_dead_process_is_removed_and_a_live_one_kept(tmp_path, capsys):
    import os
    import subprocess
    import sys

    from dynprim_bench.compiled import clear_stale_lock, lock_holders
    lock = tmp_path / "lock"
    # a process that takes the lock the way torch's FileBaton does, then dies without releasing it
    subprocess.run([sys.executable, "-c", f"import os; os.open({str(lock)!r}, os.O_CREAT | os.O_EXCL); os._exit(1)"], check=False)
    assert lock.is_file() and lock_holders(lock) == []
    note = clear_stale_lock(lock)
    assert note and "stale build lock" in note and "no live process holds it" in note and not lock.exists()
    assert "stale build lock" in capsys.readouterr().out
    fd = os.open(lock, os.O_CREAT | os.O_EXCL)  # held by a live process (this one): a build in progress
    try:
        assert lock_holders(lock) == [os.getpid()]
        assert clear_stale_lock(lock) is None and lock.exists()
    finally:
        os.close(fd)
    assert clear_stale_lock(tmp_path / "absent") is None
