"""Offscreen rendering with pyrender: the only module that imports pyrender / PyOpenGL.

The GL platform must be chosen before PyOpenGL is imported. `select_platform()` keeps a
PYOPENGL_PLATFORM the user set; otherwise it probes EGL (Mesa's software rasteriser on a CPU
machine, the GPU where one exists) and then OSMesa in a subprocess, and uses the first that works.
"""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

PLATFORMS = ("egl", "osmesa")
_PROBE = ("import numpy as np; np.infty = getattr(np, 'infty', np.inf); import pyrender; "
          "r = pyrender.OffscreenRenderer(8, 8); r.delete()")
_selected: str | None = None


class RenderPlatformError(RuntimeError):
    pass


def select_platform() -> str:
    """Choose and set the PyOpenGL platform; returns its name ('egl' or 'osmesa')."""
    global _selected
    if _selected is not None:
        return _selected
    forced = os.environ.get("PYOPENGL_PLATFORM")
    candidates = [forced] if forced else list(PLATFORMS)
    errors = []
    for name in candidates:
        env = dict(os.environ, PYOPENGL_PLATFORM=name)
        probe = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True)
        if probe.returncode == 0:
            os.environ["PYOPENGL_PLATFORM"] = name
            _selected = name
            return name
        errors.append(f"{name}: {probe.stderr.strip().splitlines()[-1] if probe.stderr.strip() else 'failed'}")
    raise RenderPlatformError(
        "no offscreen GL platform works (" + "; ".join(errors) + "). EGL needs libEGL + Mesa "
        "(apt-get install libegl1 libgl1-mesa-dri); OSMesa needs apt-get install libosmesa6 and "
        "PyOpenGL>=3.1.4 (pip install --no-deps PyOpenGL==3.1.7)")


def _pyrender():
    select_platform()
    if not hasattr(np, "infty"):  # pyrender 0.1.45 still uses the alias removed in NumPy 2
        np.infty = np.inf
    import pyrender
    return pyrender


class Renderer:
    """Renders posed meshes (per part: a list of trimesh meshes in the part frame) to RGBA + depth."""

    def __init__(self, part_meshes: list[list], width: int, height: int, yfov: float,
                 znear: float = 0.05, zfar: float = 100.0):
        pyrender = _pyrender()
        self._pr = pyrender
        self.scene = pyrender.Scene(bg_color=[0, 0, 0, 0], ambient_light=[0.35, 0.35, 0.35])
        self.part_nodes = [[self.scene.add(pyrender.Mesh.from_trimesh(m, smooth=False)) for m in meshes]
                           for meshes in part_meshes]
        self._seg_map = {node: (255, 255, 255) for nodes in self.part_nodes for node in nodes}
        self.camera = self.scene.add(pyrender.PerspectiveCamera(yfov=yfov, aspectRatio=width / height,
                                                                znear=znear, zfar=zfar))
        # a head light plus a fixed key light from above: faces of every orientation stay readable
        self.head_light = self.scene.add(pyrender.DirectionalLight(intensity=2.0))
        self.scene.add(pyrender.DirectionalLight(intensity=1.5),
                       pose=np.array([[1, 0, 0, 0], [0, 0.8, -0.6, 0], [0, 0.6, 0.8, 0], [0, 0, 0, 1.0]]))
        self._gl = pyrender.OffscreenRenderer(width, height)

    def render(self, part_poses: np.ndarray, c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RGBA uint8 [H, W, 4] (alpha = exact object mask from the depth buffer) and depth
        float32 [H, W] (distance along the view axis, 0 where empty) for part poses [P, 4, 4]."""
        for nodes, pose in zip(self.part_nodes, part_poses):
            for node in nodes:
                self.scene.set_pose(node, pose)
        self.scene.set_pose(self.camera, c2w)
        self.scene.set_pose(self.head_light, c2w)
        colour, depth = self._gl.render(self.scene, flags=self._pr.RenderFlags.RGBA)
        # The colour pass is multisampled, so its alpha is fractional coverage at edges; the
        # segmentation pass renders without multisampling, i.e. exact pixel-centre coverage.
        seg, _ = self._gl.render(self.scene, flags=self._pr.RenderFlags.SEG, seg_node_map=self._seg_map)
        rgba = colour.copy()
        rgba[..., 3] = np.where(seg[..., 0] > 0, 255, 0).astype(np.uint8)
        return rgba, depth.astype(np.float32)

    def close(self):
        self._gl.delete()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
