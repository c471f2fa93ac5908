"""An interactive viewer in the browser (viser): the GT over time, a method's prediction, its
per-point tracking error, and the cameras. Works without a GPU (the browser draws with WebGL).

    python -m dynprim_bench.view data_dir=data object=door [camera_path=hemisphere] [method=dprism]
        [results_dir=results] [work_dir=runs] [meshes=<folder of mesh_*.ply>] [port=8080]

It prints the URL. Shown, each under its own folder in the scene tree (toggle them there):
  /gt            the GT parts, coloured per part, moved per frame
  /dprism        D-Prism's primitives from <work_dir>/dprism/<sequence> (one colour each; per-primitive toggles)
  /prediction    any consistent mesh sequence (`meshes=`), streamed per frame
  /errors        the tracking error of each GT sample (turbo map, 0 to 0.2 scene units) from
                 <results_dir>/<method>/<sequence>/per_point_errors.npz (evaluate ... tracking.save_errors=true)
  /cameras       training cameras (with their images) and test views
A time slider, play / pause and a frame rate are in the panel.
"""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from . import view_scene
from .cli import read_options
from .errors import BenchmarkError
from .names import DEFAULT_REGIME, OBJECTS, sequence_name
from .sequence import load_sequence

DEFAULTS = {"data_dir": "data", "object": "door", "camera_path": DEFAULT_REGIME, "method": None,
            "results_dir": "results", "work_dir": "runs", "meshes": None, "host": "127.0.0.1", "port": 8080,
            "image_side": 96, "max_points": 20_000, "serve": True}


class Viewer:
    """A viser server holding one sequence; `set_frame(t)` moves everything to frame t."""

    def __init__(self, cfg, server=None):
        import viser

        start = time.perf_counter()
        name = sequence_name(cfg.object, cfg.camera_path) if cfg.object in OBJECTS else cfg.object
        self.seq = load_sequence(Path(cfg.data_dir) / name)
        self.n_frames = len(self.seq.times)
        self.load_seconds = time.perf_counter() - start
        self.server = server or viser.ViserServer(host=cfg.host, port=int(cfg.port), verbose=False)
        self.server.scene.set_up_direction("+z")
        lo, hi = self.seq.motion_range if self.seq.motion_range is not None else (-np.ones(3), np.ones(3))
        centre, size = (lo + hi) / 2, float(np.max(hi - lo))
        self.server.initial_camera.look_at = tuple(centre)
        self.server.initial_camera.position = tuple(centre + size * np.array([1.4, -1.8, 1.0]))
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        self.layers: dict[str, tuple[view_scene.RigidMeshes, list]] = {}
        self._lock = threading.Lock()
        # the GT is see-through when a prediction is shown inside it
        self._add_rigid("gt", view_scene.gt_parts(self.seq), opacity=0.35 if cfg.method or cfg.meshes else None)
        if cfg.method == "dprism":
            self._add_rigid("dprism", view_scene.dprism_primitives(Path(cfg.work_dir) / "dprism" / name), toggles=True)
        self.prediction = None
        if cfg.meshes:
            self.prediction, _ = view_scene.mesh_sequence(Path(cfg.meshes), self.n_frames)
        self.errors = None
        if cfg.method:
            path = Path(cfg.results_dir) / cfg.method / name / "per_point_errors.npz"
            if path.is_file():
                self.errors = view_scene.point_errors(path, self.seq, int(cfg.max_points))
        self._add_cameras(int(cfg.image_side))
        self._add_gui()
        self.set_frame(0)
        self.startup_seconds = time.perf_counter() - start

    # ----- scene --------------------------------------------------------------------------
    def _add_rigid(self, layer: str, meshes: view_scene.RigidMeshes, toggles: bool = False, opacity=None) -> None:
        handles = [self.server.scene.add_mesh_simple(f"/{layer}/{n}", v, f, color=c, flat_shading=True, opacity=opacity)
                   for n, v, f, c in zip(meshes.names, meshes.vertices, meshes.faces, meshes.colours)]
        self.layers[layer] = (meshes, handles)
        if toggles:
            with self.server.gui.add_folder(f"{layer} primitives", expand_by_default=False):
                for n, h in zip(meshes.names, handles):
                    box = self.server.gui.add_checkbox(n, initial_value=True)
                    box.on_update(lambda ev, h=h: setattr(h, "visible", ev.target.value))

    def _add_cameras(self, side: int) -> None:
        for split, colour in (("train", (40, 40, 40)), ("test", (220, 60, 60))):
            sp = self.seq.splits.get(split)
            if sp is None:
                continue
            wxyz, pos = view_scene.camera_poses_cv(sp.c2w)
            fov = 2 * np.arctan(0.5 * sp.height / sp.intrinsics[1, 1])
            for i in range(len(sp)):
                image = view_scene.thumbnail(sp.rgba(i), side) if split == "train" and side > 0 else None
                self.server.scene.add_camera_frustum(f"/cameras/{split}/{i}", fov=float(fov), aspect=sp.width / sp.height,
                                                     scale=0.15, color=colour, image=image, wxyz=wxyz[i], position=pos[i])

    def _add_gui(self) -> None:
        gui = self.server.gui
        self.slider = gui.add_slider("frame", min=0, max=self.n_frames - 1, step=1, initial_value=0)
        self.playing = gui.add_checkbox("play", initial_value=False)
        self.fps = gui.add_slider("fps", min=1, max=30, step=1, initial_value=10)
        self.time_label = gui.add_text("time", initial_value="0.000", disabled=True)
        self.slider.on_update(lambda _: self.set_frame(int(self.slider.value)))
        threading.Thread(target=self._play, daemon=True).start()

    def _play(self) -> None:
        while True:
            time.sleep(1.0 / max(int(self.fps.value), 1))
            if self.playing.value:
                self.slider.value = (int(self.slider.value) + 1) % self.n_frames

    def set_frame(self, t: int) -> None:
        with self._lock:
            with self.server.atomic():
                for meshes, handles in self.layers.values():
                    wxyz, pos = meshes.wxyz_position(t)
                    for h, q, p in zip(handles, wxyz, pos):
                        h.wxyz, h.position = q, p
                if self.prediction is not None:
                    import trimesh
                    m = trimesh.load(self.prediction[min(t, len(self.prediction) - 1)], process=False, force="mesh")
                    self.server.scene.add_mesh_simple("/prediction/mesh", m.vertices, m.faces, color=(120, 120, 120),
                                                      opacity=0.6)
                if self.errors is not None:
                    points, err = self.errors
                    self.server.scene.add_point_cloud("/errors/points", points[t], view_scene.error_colours(err[t]),
                                                      point_size=0.012)
                self.time_label.value = f"{self.seq.times[t]:.3f}"

    @property
    def url(self) -> str:
        return f"http://{self.server.get_host()}:{self.server.get_port()}"


def main(argv=None) -> int:
    try:
        cfg = OmegaConf.create(read_options(argv, DEFAULTS))
        if not 0 < int(cfg.port) < 65536:
            raise BenchmarkError(f"port={cfg.port}: a TCP port is 1-65535")
        viewer = Viewer(cfg)
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{viewer.seq.root}: {viewer.n_frames} frames loaded in {viewer.load_seconds:.1f} s, "
          f"scene ready in {viewer.startup_seconds:.1f} s")
    print(f"viewer at {viewer.url}  (Ctrl-C stops)")
    if not cfg.serve:
        viewer.server.stop()
        return 0
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        viewer.server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
