"""DG-Mesh's approximate EMD (approxmatch) ported to the CPU: hand cases, the readable reference
against the numpy and compiled twins, and how it relates to the exact EMD."""
import numpy as np
import pytest
import trimesh

from dynprim_bench.harness import MeshConfig, _frame_distances
from dynprim_bench.metrics import approxmatch as am
from dynprim_bench.metrics.geometry import earth_movers_distance


def cloud(n, seed):
    return np.random.default_rng(seed).normal(size=(n, 3))


def test_hand_cases():
    assert am.approx_emd(np.zeros((1, 3)), np.array([[0.3, 0, 0]])) == pytest.approx(0.3, rel=1e-6)
    a, b = np.array([[0, 0, 0], [1, 0, 0.0]]), np.array([[0.1, 0, 0], [1.1, 0, 0]])
    assert am.approx_emd(a, b) == pytest.approx(0.1, rel=1e-5)  # the exact EMD too
    a = cloud(200, 0)
    assert am.approx_emd(a, a[np.random.default_rng(1).permutation(200)]) < 1e-3


def test_twins_agree_with_the_reference():
    a, b = cloud(257, 2), cloud(257, 3) * [1, 1, 1.4]
    match = am.approxmatch_reference(a, b)
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    ref = float((match * d).sum() / len(a))
    assert match.sum(0).max() <= 1 + 1e-6 and match.sum(1).max() <= 1 + 1e-6
    assert match.sum() == pytest.approx(len(a), rel=1e-6)  # the last level (W = 1) places what is left
    assert am.approx_emd_numpy(a, b, block=64) == pytest.approx(ref, rel=1e-5)
    if am.load() is not None:
        assert am.approx_emd(a, b) == pytest.approx(ref, rel=1e-5)


def test_reads_above_the_exact_emd_and_keeps_its_order():
    a = cloud(300, 4)
    rng = np.random.default_rng(5)
    near, far = a + rng.normal(scale=0.03, size=a.shape), a + rng.normal(scale=0.1, size=a.shape)
    for b in (near, far, cloud(300, 6)):
        assert am.approx_emd(a, b) >= earth_movers_distance(a, b, "lsa") * (1 - 1e-6)
    assert am.approx_emd(a, near) < am.approx_emd(a, far)


def test_rejects_unequal_sets():
    with pytest.raises(ValueError, match="one size"):
        am.approx_emd(np.zeros((3, 3)), np.zeros((4, 3)))


def test_dgmesh_variant_merges_vertices_and_samples_independently():
    box = trimesh.creation.box()
    split = box.copy()  # the same box with every face's corners duplicated (as per-face colours do)
    v, f = split.vertices[split.faces].reshape(-1, 3), np.arange(len(split.faces) * 3).reshape(-1, 3)
    cfg = MeshConfig(variant="dgmesh", emd_samples=512)
    cd, emd, bound = _frame_distances(v, f, box.vertices, box.faces, cfg, "approxmatch", True)
    assert cd == 0.0 and bound is None  # merged to the box's 8 corners
    assert 0.05 < emd < 0.2  # independent samples of one unit box: sampling noise (spacing ~0.1), not 0
    surface = _frame_distances(v, f, box.vertices, box.faces, MeshConfig(emd_samples=512), "lsa", True)
    assert surface[1] == 0.0  # the exact variant samples both with one seed


def test_raycast_chamfer_measures_to_the_exact_surface():
    from dynprim_bench.metrics import surface_distance as sd

    if not sd.available():
        pytest.skip("open3d is not installed (pip install open3d-cpu): mesh.variant=raycast is optional")
    box = trimesh.creation.box()  # unit cube centred at 0
    pts = np.array([[0.0, 0, 0.8], [0.1, 0.2, 0.5], [0.0, 0, 0]])
    assert np.allclose(sd.distance_to_surface(pts, box.vertices, box.faces), [0.3, 0.0, 0.5], atol=1e-6)
    shifted = box.copy()
    shifted.apply_translation([0, 0, 0.01])
    cfg = MeshConfig(variant="raycast", cd_samples=4000)
    cd, _, _ = _frame_distances(shifted.vertices, shifted.faces, box.vertices, box.faces, cfg, "lsa", False)
    sampled, _, _ = _frame_distances(shifted.vertices, shifted.faces, box.vertices, box.faces,
                                     MeshConfig(cd_samples=4000), "lsa", False)
    # to the surface: only the two faces normal to z are 0.01 apart (the side faces slide along
    # themselves), so CD = 0.5 * 2 * (2/6 of the area * 0.01^2 + the rim) ~ 3.3e-5; to samples the
    # sampling spacing (~0.02) adds as much again
    assert 2.5e-5 < cd < 4.5e-5 and sampled > cd
    self_cd, _, _ = _frame_distances(box.vertices, box.faces, box.vertices, box.faces, cfg, "lsa", False)
    assert self_cd < 1e-12
