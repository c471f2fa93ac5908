"""The viewer in a real headless browser (Chromium driven by Playwright): the canvas draws the
sequence and changes when the time slider moves. Skipped, with the reason, where no browser is
installed (make setup installs Debian's chromium when it runs as root)."""
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARTIFACTS = Path(__file__).resolve().parent.parent / "results" / "viewer_test"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scene_cfg(tiny_door, **over):
    from dynprim_bench.view import DEFAULTS
    return OmegaConf.create({**DEFAULTS, "data_dir": str(tiny_door.parent), "object": "door", "port": _free_port(),
                             "image_side": 32, **over})


def test_gt_parts_rebuild_the_gt_meshes_and_errors_load(tiny_door, tmp_path):
    from dynprim_bench import view_scene
    from dynprim_bench.adapters import make_method
    from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
    from dynprim_bench.sequence import load_sequence
    seq = load_sequence(tiny_door)
    parts = view_scene.gt_parts(seq)
    assert parts.names == ["frame", "leaf"]
    face_part = seq.part_labels[seq.gt_faces[:, 0]]
    for t in (0, 5):
        wxyz, pos = parts.wxyz_position(t)
        for p in range(2):
            from scipy.spatial.transform import Rotation
            R = Rotation.from_quat(np.roll(wxyz[p], -1)).as_matrix()
            world = parts.vertices[p] @ R.T + pos[p]
            expected = seq.gt_vertices[t][np.unique(seq.gt_faces[face_part == p])]
            np.testing.assert_allclose(world, expected, atol=1e-6)
    method = make_method("static")
    method.fit(seq, None)
    res = evaluate(seq, method, ["tracking"], TrackingConfig(n_points=300, save_errors=True), MeshConfig(), RenderConfig(lpips=[]),
                   progress=False)
    np.savez(tmp_path / "e.npz", **res.point_errors)
    points, err = view_scene.point_errors(tmp_path / "e.npz", seq)
    assert points.shape == (8, 300, 3) and err.shape == (8, 300)
    assert err[0].max() < 1e-6 and err.max() == pytest.approx(res.point_errors["errors"].astype(np.float32).max())
    assert view_scene.error_colours(np.array([0.0, 0.2]))[1].tolist() != view_scene.error_colours(np.array([0.0]))[0].tolist()


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (apt-get install chromium; make setup does it as root)")
def test_viewer_draws_and_the_time_slider_moves_the_door(tiny_door, tmp_path):
    pytest.importorskip("viser")
    sync_api = pytest.importorskip("playwright.sync_api")
    from dynprim_bench.adapters import make_method
    from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
    from dynprim_bench.sequence import load_sequence
    from dynprim_bench.view import Viewer

    seq = load_sequence(tiny_door)
    method = make_method("static")
    method.fit(seq, None)
    res = evaluate(seq, method, ["tracking"], TrackingConfig(n_points=2000, save_errors=True), MeshConfig(),
                   RenderConfig(lpips=[]), progress=False)
    out = tmp_path / "results" / "static" / "door"
    out.mkdir(parents=True)
    np.savez(out / "per_point_errors.npz", **res.point_errors)
    viewer = Viewer(_scene_cfg(tiny_door, method="static", results_dir=str(tmp_path / "results")))
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    try:
        with sync_api.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=[
                "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                "--disable-background-networking", "--disable-component-update", "--no-first-run", "--disable-sync"])
            page = browser.new_page(viewport={"width": 900, "height": 700})
            start = time.perf_counter()
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            page.wait_for_timeout(4000)  # the scene arrives over the websocket
            first = ARTIFACTS / "frame_0.png"
            page.screenshot(path=str(first))
            print(f"first frame in {time.perf_counter() - start:.1f} s -> {first}")
            viewer.slider.value = viewer.n_frames // 2  # what dragging the slider does
            page.wait_for_timeout(2500)
            second = ARTIFACTS / f"frame_{viewer.n_frames // 2}.png"
            page.screenshot(path=str(second))
            browser.close()
    finally:
        viewer.server.stop()
    import imageio.v3 as iio
    a = iio.imread(first)[..., :3].astype(float)
    b = iio.imread(second)[..., :3].astype(float)
    canvas = a[:, : a.shape[1] // 2]  # the left half: the 3D view, away from the panel
    assert canvas.std() > 5 and (np.abs(canvas - 255).sum(-1) > 60).mean() > 0.01  # not blank
    changed = (np.abs(a - b).sum(-1) > 30).mean()
    assert changed > 0.002, f"only {changed:.4f} of the pixels changed when the frame moved"
