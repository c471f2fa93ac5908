import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import build_tiny
from generators import camera_path
from generators.build import main as build_main
from generators.pipeline import BuildConfig, build_sequence, subset_indices
from dynprim_bench.metrics import emf
from dynprim_bench.names import sequence_name, split_sequence_name
from dynprim_bench.seeding import stage_rng

FIXTURES = Path(__file__).parent / "fixtures"


def _view_angles(c2w: np.ndarray) -> np.ndarray:
    d = -c2w[:, :3, 3] / np.linalg.norm(c2w[:, :3, 3], axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((d[:-1] * d[1:]).sum(-1), -1, 1)))


def _regime(name: str) -> camera_path.CameraPathConfig:
    return camera_path.CameraPathConfig(regime=name)


def test_hemisphere_views_are_independent_and_cover_the_band():
    times = np.arange(200) / 199
    c2w = camera_path.train_path(times, _regime("hemisphere"), stage_rng(0, "camera_path"))
    eyes = c2w[:, :3, 3]
    np.testing.assert_allclose(np.linalg.norm(eyes, axis=-1), 4.0)
    elevation = np.degrees(np.arcsin(eyes[:, 2] / 4.0))
    assert 15.0 <= elevation.min() < 18.0 and 47.0 < elevation.max() <= 50.0
    azimuth = np.arctan2(eyes[:, 1], eyes[:, 0])
    assert np.histogram(azimuth, bins=8, range=(-np.pi, np.pi))[0].min() > 10  # every octant visited
    angles = _view_angles(c2w)
    assert angles.mean() > 50 and np.percentile(angles, 90) > 100  # consecutive views far apart
    assert abs(np.corrcoef(np.cos(azimuth[:-1]), np.cos(azimuth[1:]))[0, 1]) < 0.2  # no continuity
    forward = -c2w[:, :3, 2]
    np.testing.assert_allclose(np.einsum("ni,ni->n", forward, -eyes / 4.0), 1.0, atol=1e-12)  # looks at 0
    orbit = camera_path.train_path(times, _regime("orbit"), stage_rng(0, "camera_path"))
    assert _view_angles(orbit).max() < 5.0  # the orbit moves a few degrees a frame


def test_orbit_is_unchanged_against_the_fixture_made_before_regimes():
    ref = np.load(FIXTURES / "orbit_cameras_v0.npz")
    for seed, n in ((0, 200), (3, 17)):
        times = np.arange(n) / (n - 1)
        cfg = _regime("orbit")
        c2w = camera_path.train_path(times, cfg, stage_rng(seed, "camera_path"))
        test = camera_path.held_out_views(c2w[subset_indices(n, 5)], 5, cfg, stage_rng(seed, "test_views"))
        # to 1e-14, not bytes: numpy's SIMD trig differs by an ulp between CPUs with and without
        # AVX-512 (2.2e-16 on an AMD EPYC against the fixture made on an Intel Xeon)
        np.testing.assert_allclose(c2w, ref[f"train_seed{seed}_n{n}"], rtol=0, atol=1e-14)
        np.testing.assert_allclose(test, ref[f"test_seed{seed}_n{n}"], rtol=0, atol=1e-14)


def test_orbit_build_files_are_byte_identical_to_the_fixture(tmp_path):
    cfg = BuildConfig(frames=5, resolution=32, test_views=2, val_views=1, camera=_regime("orbit"))
    root = build_sequence(tmp_path / "door", cfg, object_name="door", progress=False)
    ref = json.loads((FIXTURES / "orbit_door_5x32_sha256.json").read_text())
    got = {name: hashlib.sha256((root / name).read_bytes()).hexdigest() for name in ref}
    assert got == ref


def test_held_out_views_stay_away_from_the_train_view_in_both_regimes():
    times = np.arange(40) / 39
    for regime in ("hemisphere", "orbit"):
        cfg = _regime(regime)
        c2w = camera_path.train_path(times, cfg, stage_rng(0, "camera_path"))
        idx = subset_indices(40, 10)
        test = camera_path.held_out_views(c2w[idx], 10, cfg, stage_rng(0, "test_views"))
        az_train = np.arctan2(c2w[idx, 1, 3], c2w[idx, 0, 3])
        az_test = np.arctan2(test[:, 1, 3], test[:, 0, 3])
        gap = np.degrees(np.abs(np.angle(np.exp(1j * (az_test - az_train)))))
        assert gap.min() >= 60.0 - 1e-9


def test_unknown_regime_is_named():
    with pytest.raises(ValueError, match="unknown camera regime 'orbital'"):
        camera_path.train_path(np.zeros(2), _regime("orbital"), stage_rng(0, "x"))


def _turning_camera(k_deg: float, n: int, radius: float = 4.0, elevation_deg: float = 0.0) -> np.ndarray:
    az = np.radians(k_deg) * np.arange(n)
    eyes = camera_path.spherical_to_xyz(radius, az, np.radians(elevation_deg))
    return np.stack([camera_path.look_at(e, np.zeros(3)) for e in eyes])


def test_angular_emf_hand_made_paths():
    still = np.repeat(_turning_camera(0, 1), 10, axis=0)
    assert emf.angular_emf(still, lookat=np.zeros(3)) == 0.0
    assert emf.angular_emf(_turning_camera(3.0, 50)) == pytest.approx(3.0, abs=1e-9)  # triangulated look-at
    assert emf.angular_emf(_turning_camera(7.5, 20, elevation_deg=0.0), lookat=np.zeros(3)) == pytest.approx(7.5)
    # alternating between two opposite views: 180 degrees a frame
    flip = np.stack([camera_path.look_at(e, np.zeros(3)) for e in ([4, 0, 0], [-4, 0, 0]) * 3])
    assert emf.angular_emf(flip, lookat=np.zeros(3)) == pytest.approx(180.0)
    np.testing.assert_allclose(emf.triangulate_axes(_turning_camera(20, 10)), 0.0, atol=1e-9)


def test_full_emf_is_camera_over_point_displacement():
    n = 6
    c2w = np.repeat(np.eye(4)[None], n, axis=0)
    c2w[:, 0, 3] = 0.3 * np.arange(n)  # the camera slides 0.3 a frame
    pts = np.zeros((n, 4, 3))
    pts[:, :2, 1] = 0.02 * np.arange(n)[:, None]  # half the points move 0.02 a frame, half stay
    np.testing.assert_allclose(emf.full_emf_per_pair(c2w, pts), 0.3 / 0.01)
    assert emf.full_emf(c2w, pts) == pytest.approx(30.0)
    pts[3:] = pts[3]  # the object stops after frame 3: those pairs are left out
    assert np.isnan(emf.full_emf_per_pair(c2w, pts)[3:]).all()
    assert emf.full_emf(c2w, pts) == pytest.approx(30.0)
    assert emf.full_emf(c2w, np.zeros((n, 4, 3))) is None  # never moves
    assert emf.full_emf(np.repeat(np.eye(4)[None], n, 0), np.cumsum(np.ones((n, 4, 3)), 0)) == 0.0  # still camera


def test_sequence_names_round_trip():
    assert sequence_name("door", "hemisphere") == "door" and sequence_name("door", "orbit") == "door-orbit"
    for name in ("door", "door-orbit", "partnet_10211-orbit", "folding_chair"):
        assert sequence_name(*split_sequence_name(name)) == name


def test_both_regimes_side_by_side_carry_to_metrics_and_leaderboard(tmp_path):
    import subprocess
    import sys

    from dynprim_bench.leaderboard import build_leaderboard, markdown

    data = tmp_path / "data"
    args = ["--object", "door", "--out", str(data), "--frames", "24", "--resolution", "32", "--test-views", "1",
            "--val-views", "0", "--quiet", "--camera-path", "all"]
    assert build_main(args) == 0
    metas = {n: json.loads((data / n / "meta.json").read_text()) for n in ("door", "door-orbit")}
    assert metas["door"]["camera_path"]["regime"] == "hemisphere" and metas["door-orbit"]["camera_path"]["regime"] == "orbit"
    assert metas["door"]["emf"]["omega_deg_per_frame"] > 3 * metas["door-orbit"]["emf"]["omega_deg_per_frame"]
    assert metas["door"]["build"]["camera_path"] == "hemisphere"
    # same object motion, other cameras
    assert (data / "door" / "gt" / "mesh_003.ply").read_bytes() == (data / "door-orbit" / "gt" / "mesh_003.ply").read_bytes()
    assert (data / "door" / "transforms_train.json").read_bytes() != (data / "door-orbit" / "transforms_train.json").read_bytes()
    results = tmp_path / "results"
    proc = subprocess.run([sys.executable, "-m", "dynprim_bench.evaluate", "method=static", "object=door",
                           "camera_path=all", f"data_dir={data}", f"results_dir={results}", "progress=false",
                           "metrics=[tracking]", "tracking.n_points=500"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    for name, regime in (("door", "hemisphere"), ("door-orbit", "orbit")):
        record = json.loads((results / "static" / name / "metrics.json").read_text())
        assert record["camera_path"] == regime and record["object"] == "door"
        assert record["sequence"]["emf"] == pytest.approx(metas[name]["emf"])
    table = build_leaderboard(results, include_paper=False)
    assert set(table["camera_path"]) == {"hemisphere", "orbit"}
    epe = table[table.metric == "EPE"].set_index("camera_path")
    assert epe.loc["orbit", "omega_deg_per_frame"] == pytest.approx(metas["door-orbit"]["emf"]["omega_deg_per_frame"])
    text = markdown(table)
    assert "## Camera path: hemisphere" in text and "## Camera path: orbit" in text
