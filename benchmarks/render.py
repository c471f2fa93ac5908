"""Renderer speed, forward + backward, for every CPU backend in the same run.

    python benchmarks/render.py            # 20k Gaussians / 20 primitives at 128^2 and 256^2, + 100k at 256^2

Prints seconds per forward+backward for the pure-PyTorch reference and the compiled kernels, their
ratio, and a floor from the operation count: (pixel, Gaussian) pairs actually evaluated x ~30 flops
(forward + backward) at the machine's measured single-core FMA rate x cores.
"""
from __future__ import annotations

import os
import time

import numpy as np
import torch
import trimesh

from generators.camera_path import intrinsics, look_at
from method.render import cpu_ext
from method.render.camera import Camera
from method.render.silhouette_torch import face_tile_lists, soft_silhouette, CUTOFF, _project_faces
from method.render.splat_torch import project_gaussians, rasterize_tiles, tile_lists


def timed(fn, reps=3):
    fn()
    best = float("inf")
    for _ in range(reps):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def flops_per_second() -> float:
    a = torch.rand(512, 512)
    torch.set_num_threads(1)
    sec = timed(lambda: a @ a)
    torch.set_num_threads(os.cpu_count())
    return 2 * 512 ** 3 / sec


def gaussian_scene(n, res, seed=0):
    g = torch.Generator().manual_seed(seed)
    prim = torch.randint(0, 20, (n,), generator=g)
    centres = torch.rand(20, 3, generator=g) - 0.5
    dirs = torch.nn.functional.normalize(torch.randn(n, 3, generator=g), dim=-1)
    means = centres[prim] + 0.12 * dirs  # Gaussians on 20 spheres, like bound Gaussians
    A = torch.randn(n, 3, 3, generator=g) * 0.006
    covs = A @ A.transpose(1, 2) + 1e-7 * torch.eye(3)
    cam = Camera.from_gl(look_at(np.array([2.2, 2.2, 1.6]), np.zeros(3)), intrinsics(res, res, 0.69), res, res)
    return means, covs, torch.rand(n, generator=g) * 0.8 + 0.1, torch.rand(n, 3, generator=g), cam


def bench_splat(n, res, floor_rate):
    means, covs, opac, cols, cam = gaussian_scene(n, res)
    bg = torch.ones(3)
    out = {}
    impls = {"torch": rasterize_tiles}
    if cpu_ext.available():
        impls["cpp"] = cpu_ext.rasterize_tiles_cpp
    for name, impl in impls.items():
        def run():
            m = means.clone().requires_grad_(True)
            c = cols.clone().requires_grad_(True)
            p = project_gaussians(m, covs, opac, c, cam)
            img, alpha = impl(p, cam, bg)
            (img.sum() + alpha.sum()).backward()
        out[name] = timed(run, reps=1 if name == "torch" else 5)
    p = project_gaussians(means, covs, opac, cols, cam)
    lists, _, _ = tile_lists(p, cam, 16)
    pairs = int((lists >= 0).sum()) * 256
    out["floor"] = pairs * 30 / floor_rate
    return out


def bench_silhouette(res, floor_rate, K=20):
    m = trimesh.creation.icosphere(2)  # 642 vertices, as the probe
    g = torch.Generator().manual_seed(0)
    base = torch.tensor(m.vertices, dtype=torch.float32)
    verts = torch.cat([base * 0.12 + (torch.rand(3, generator=g) - 0.5) for _ in range(K)])
    faces = torch.cat([torch.tensor(m.faces) + k * len(base) for k in range(K)])
    group = torch.arange(K).repeat_interleave(len(m.faces))
    alpha = torch.full((K,), 0.8)
    cam = Camera.from_gl(look_at(np.array([2.2, 2.2, 1.6]), np.zeros(3)), intrinsics(res, res, 0.69), res, res)
    out = {}
    impls = {"torch": soft_silhouette}
    if cpu_ext.available():
        impls["cpp"] = cpu_ext.soft_silhouette_cpp
    for name, impl in impls.items():
        def run():
            v = verts.clone().requires_grad_(True)
            impl(v, faces, group, alpha, cam, 1.0).sum().backward()
        out[name] = timed(run, reps=1 if name == "torch" else 5)
    tri, _, _ = _project_faces(verts, faces, group, cam)
    pairs = int((face_tile_lists(tri, res, res, 16, CUTOFF) >= 0).sum()) * 256
    out["floor"] = pairs * 60 / floor_rate
    return out


def main() -> None:
    rate = flops_per_second() * os.cpu_count()
    print(f"cores: {os.cpu_count()}  torch {torch.__version__}  compiled kernels: {cpu_ext.available()}  "
          f"floor rate: {rate / 1e9:.1f} GFLOP/s")
    print(f"{'case':36s} {'torch s':>9s} {'cpp s':>9s} {'ratio':>7s} {'floor s':>9s}")
    only = os.environ.get("BENCH_ONLY", "")
    cases = [("splat 20k Gaussians 128^2", lambda: bench_splat(20_000, 128, rate)),
             ("splat 20k Gaussians 256^2", lambda: bench_splat(20_000, 256, rate)),
             ("splat 100k Gaussians 256^2", lambda: bench_splat(100_000, 256, rate)),
             ("silhouette 20 primitives 128^2", lambda: bench_silhouette(128, rate)),
             ("silhouette 20 primitives 256^2", lambda: bench_silhouette(256, rate))]
    for name, fn in cases:
        if only and only not in name:
            continue
        r = fn()
        cpp = r.get("cpp", float("nan"))
        print(f"{name:36s} {r['torch']:9.3f} {cpp:9.3f} {r['torch'] / cpp:7.1f} {r['floor']:9.4f}")


if __name__ == "__main__":
    main()
