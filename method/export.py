"""Run-folder outputs of a trained D-Prism model: per-frame primitive parameters (JSON), the
consistent mesh sequence (PLY, the union of primitive meshes), a glTF with one node per primitive
and its animation, training curves (PNG) and rendered test views (PNG)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from dynprim_bench.io import save_figure, write_json

from .model import DPrism
from .rotation import rotation_6d_to_matrix


@torch.no_grad()
def primitive_table(model: DPrism, times: np.ndarray, alive: np.ndarray) -> dict:
    """Shape, scale and pose per primitive per time."""
    p = model.prims
    frames = []
    for t in times:
        posed = model.pose(float(t))
        R = rotation_6d_to_matrix(posed.rot6d)
        frames.append({"time": float(t), "T": posed.T[alive].numpy().round(6), "R": R[alive].numpy().round(6)})
    return {"schema_version": "1.0", "n_primitives": int(alive.sum()),
            "shape_e1_e2": p.e[alive].numpy().round(6), "scale": p.scale[alive].numpy().round(6),
            "opacity": p.opacity[alive].numpy().round(6), "canonical_T": p.T[alive].numpy().round(6),
            "convention": "x_world = R @ superquadric(e, scale)(x_local) + T; R rows are the 6D basis",
            "frames": frames}


@torch.no_grad()
def mesh_sequence(model: DPrism, times: np.ndarray, alive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Union of the alive primitives' meshes: vertices [T, K_alive * V, 3], shared faces."""
    faces = model.prims.faces.numpy()
    K = int(alive.sum())
    V = model.prims.ico_vertices.shape[0]
    verts = np.stack([model.pose(float(t)).vertices[alive].reshape(-1, 3).numpy() for t in times]).astype(np.float64)
    all_faces = (faces[None] + (np.arange(K) * V)[:, None, None]).reshape(-1, 3)
    return verts, all_faces


def write_mesh_sequence(verts: np.ndarray, faces: np.ndarray, folder: Path) -> None:
    from generators.writers import write_mesh

    from dynprim_bench.names import mesh_name

    for i, v in enumerate(verts):
        write_mesh(v, faces, Path(folder) / mesh_name(i, len(verts)))


@torch.no_grad()
def write_gltf(model: DPrism, times: np.ndarray, alive: np.ndarray, path: Path, duration: float = 4.0) -> Path:
    """The model's alive primitives as a glTF (write_gltf_arrays)."""
    local = model.prims.local_vertices()[alive].numpy()
    faces = model.prims.faces.numpy()
    poses = np.stack([model.primitive_poses(float(t))[alive].numpy() for t in times])
    return write_gltf_arrays(list(local), [faces] * len(local), poses, times, path, duration)


def write_gltf_arrays(local: list[np.ndarray], faces: list[np.ndarray], poses: np.ndarray, times: np.ndarray,
                      path: Path, duration: float = 4.0) -> Path:
    """A glTF 2.0 file: one mesh + node per primitive (local vertices [V_k, 3], faces [F_k, 3]),
    animated by translation and rotation channels from poses [T, K, 4, 4] sampled at `times`
    (LINEAR), over `duration` seconds."""
    import pygltflib as g
    from scipy.spatial.transform import Rotation

    key_times = (np.asarray(times, np.float32) * duration).astype(np.float32)
    blob, views, accessors = bytearray(), [], []

    def add(array: np.ndarray, component: int, kind: str, target=None, minmax=False) -> int:
        data = np.ascontiguousarray(array).tobytes()
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        acc = g.Accessor(bufferView=len(views) - 1, componentType=component, count=len(array), type=kind)
        if minmax:
            acc.min, acc.max = array.min(0).tolist() if array.ndim > 1 else [float(array.min())], \
                array.max(0).tolist() if array.ndim > 1 else [float(array.max())]
        accessors.append(acc)
        return len(accessors) - 1

    time_acc = add(key_times, g.FLOAT, g.SCALAR, minmax=True)
    meshes, nodes, samplers, channels = [], [], [], []
    for k in range(len(local)):
        pos = add(np.asarray(local[k], np.float32), g.FLOAT, g.VEC3, g.ARRAY_BUFFER, minmax=True)
        idx = add(np.asarray(faces[k], np.uint32).reshape(-1), g.UNSIGNED_INT, g.SCALAR, g.ELEMENT_ARRAY_BUFFER)
        meshes.append(g.Mesh(name=f"primitive_{k}", primitives=[g.Primitive(attributes=g.Attributes(POSITION=pos), indices=idx)]))
        T = poses[:, k, :3, 3].astype(np.float32)
        q = Rotation.from_matrix(poses[:, k, :3, :3]).as_quat().astype(np.float32)  # xyzw
        nodes.append(g.Node(name=f"primitive_{k}", mesh=k, translation=T[0].tolist(), rotation=q[0].tolist()))
        for path_name, values, kind in (("translation", T, g.VEC3), ("rotation", q, g.VEC4)):
            samplers.append(g.AnimationSampler(input=time_acc, output=add(values, g.FLOAT, kind), interpolation="LINEAR"))
            channels.append(g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=k, path=path_name)))
    gltf = g.GLTF2(scene=0, scenes=[g.Scene(nodes=list(range(len(nodes))))], nodes=nodes, meshes=meshes,
                   accessors=accessors, bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))],
                   animations=[g.Animation(name="motion", samplers=samplers, channels=channels)])
    gltf.set_binary_blob(bytes(blob))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    gltf.save_binary(str(path))
    return path


def plot_curves(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not history:
        return
    keys = [k for k in history[-1] if k not in ("iteration", "stage", "K")]
    it = [h["iteration"] for h in history]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.5))
    for k in keys:
        axes[0].plot(it, [h.get(k, np.nan) for h in history], label=k, lw=1)
    axes[0].set_yscale("log")
    axes[0].set_xlabel("iteration")
    axes[0].legend(fontsize=7, ncol=2)
    axes[0].set_title("losses (weighted)")
    axes[1].plot(it, [h.get("K", np.nan) for h in history])
    axes[1].set_xlabel("iteration")
    axes[1].set_title("primitives")
    save_figure(fig, path)
    plt.close(fig)


def write_params(model: DPrism, times: np.ndarray, alive: np.ndarray, path: Path) -> None:
    write_json(primitive_table(model, times, alive), path)
