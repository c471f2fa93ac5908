"""Edit a reconstruction through its joints: transfer a joint's motion from another reconstruction
(with angle scaling), re-time or reverse it, drive it by physics, delete or scale a part.

    python -m method.edit --run runs/dprism/treasure_box --out edits/lid_on_cube \\
        --transfer-from runs/dprism/rubiks_cube --from-joint 0 --joint 0 --scale 0.5
    python -m method.edit --run runs/dprism/door --out edits/door_back --joint 0 --reverse
    python -m method.edit --run runs/dprism/rubiks_cube --out edits/spin --joint 0 --spin 6 --friction 0.1
    python -m method.edit --run runs/dprism/treasure_box --out edits/push --joint 0 --push 1.0 --damping 0.3 --stiffness 1
    python -m method.edit --run runs/dprism/door --out edits/no_leaf --delete-part 0

The joint numbers are those of `python -m method.articulate` (joints.json). Writes, in D-Prism's
run-folder layout (so the viewer, the harness's mesh_sequence adapter and Blender read it):
primitives.json, meshes/mesh_*.ply, primitives.glb, plus asset/ (the articulated asset it was
edited through), edit.json (what was done) and preview.gif.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from dynprim_bench.errors import BenchmarkError
from dynprim_bench.io import write_json

from .articulate import Reconstruction, write_asset


def joint_motion(joint, values: np.ndarray) -> np.ndarray:
    """World transforms [T, 4, 4] that move the joint's child from the canonical state by `values`
    (rotation about the joint's axis line, or translation along it)."""
    out = np.repeat(np.eye(4)[None], len(values), axis=0)
    if joint.type == "revolute":
        R = Rotation.from_rotvec(np.asarray(values)[:, None] * joint.axis[None]).as_matrix()
        out[:, :3, :3] = R
        out[:, :3, 3] = joint.origin - R @ joint.origin
    elif joint.type == "prismatic":
        out[:, :3, 3] = np.asarray(values)[:, None] * joint.axis[None]
    return out


def drive(rec: Reconstruction, joint_index: int, values: np.ndarray, poses: np.ndarray | None = None,
          canonical: np.ndarray | None = None) -> np.ndarray:
    """Primitive poses [T, K, 4, 4]: those of `poses` (default: as reconstructed) with joint
    `joint_index`'s child moved by `values` [T] from its canonical poses (default: frame 0)."""
    joint = rec.joints[joint_index]
    poses = rec.primitives.poses.copy() if poses is None else poses.copy()
    canonical = rec.primitives.poses[0] if canonical is None else canonical
    M = joint_motion(joint, values)
    for k in joint.child:
        poses[:, k] = M @ canonical[k][None]
    return poses


def scale_parts(rec: Reconstruction, factors: dict[int, float]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Canonical poses [K, 4, 4] and local meshes with each part (joint -> factor) scaled about its
    centroid at the canonical frame: centres move to c + f (T - c), meshes scale by f."""
    canonical = rec.primitives.poses[0].copy()
    local = [v.copy() for v in rec.primitives.vertices]
    for j, f in factors.items():
        child = rec.joints[j].child
        c = rec.part_mesh(child).centroid
        for k in child:
            canonical[k, :3, 3] = c + f * (canonical[k, :3, 3] - c)
            local[k] = local[k] * f
    return canonical, local


def resample(times: np.ndarray, values: np.ndarray, new_times: np.ndarray) -> np.ndarray:
    return np.interp(new_times, times, values)


def write_run(rec: Reconstruction, poses: np.ndarray, keep: np.ndarray, out: Path, local: list[np.ndarray]) -> None:
    """primitives.json, meshes/ and primitives.glb of the kept primitives (local meshes `local`)
    at `poses` [T, K, 4, 4]."""
    from generators.writers import write_mesh
    from dynprim_bench.names import mesh_name

    from .export import write_gltf_arrays

    prims = rec.primitives
    kept = np.nonzero(keep)[0]
    frames = [{"time": float(t), "T": poses[i, kept, :3, 3].round(6), "R": poses[i, kept, :3, :3].round(6)}
              for i, t in enumerate(rec.times)]
    write_json({"schema_version": "1.0", "n_primitives": int(len(kept)), "frames": frames, "edited": True,
                "convention": "x_world = R @ x_local + T per primitive (meshes/ holds them posed)"}, out / "primitives.json")
    offsets = np.cumsum([0] + [len(local[k]) for k in kept])
    faces = np.concatenate([prims.faces[k] + offsets[i] for i, k in enumerate(kept)])
    for i in range(len(rec.times)):
        verts = np.concatenate([local[k] @ poses[i, k, :3, :3].T + poses[i, k, :3, 3] for k in kept])
        write_mesh(verts, faces, out / "meshes" / mesh_name(i, len(rec.times)))
    write_gltf_arrays([local[k] for k in kept], [prims.faces[k] for k in kept], poses[:, kept], rec.times,
                      out / "primitives.glb")


def preview(rec: Reconstruction, poses: np.ndarray, keep: np.ndarray, out: Path, local: list[np.ndarray],
            frames: int = 24, size: int = 200) -> Path:
    """A GIF of the edited primitives from one fixed camera (pyrender, as the dataset's renders)."""
    import trimesh

    from generators.camera_path import DNERF_CAMERA_ANGLE_X, look_at, spherical_to_xyz
    from generators.render import Renderer
    from generators.writers import write_gif
    from dynprim_bench.view_scene import colour

    kept = np.nonzero(keep)[0]
    part = {k: 0 for k in range(len(keep))}
    for i, j in enumerate(rec.joints):
        part.update({k: i + 1 for k in j.child})
    meshes = []
    for k in kept:
        m = trimesh.Trimesh(local[k], rec.primitives.faces[k], process=False)
        m.visual.face_colors = list(colour(part[k])) + [255]
        meshes.append([m])
    c2w = look_at(spherical_to_xyz(3.2, np.radians(-60), np.radians(30)), np.zeros(3))
    images = []
    with Renderer(meshes, size, size, yfov=DNERF_CAMERA_ANGLE_X) as renderer:
        for i in np.linspace(0, len(rec.times) - 1, frames).round().astype(int):
            rgba, _ = renderer.render(poses[i][kept], c2w)
            a = rgba[..., 3:] / 255.0
            images.append((rgba[..., :3] * a + 255 * (1 - a)).astype(np.uint8))
    return write_gif(images, out / "preview.gif")


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m method.edit", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="a D-Prism run folder (primitives.json, meshes/)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--joint", type=int, default=0, help="the joint edited (joints.json numbering)")
    p.add_argument("--transfer-from", type=Path, help="another run folder whose joint motion is transferred")
    p.add_argument("--from-joint", type=int, default=0)
    p.add_argument("--scale", type=float, default=1.0, help="multiplies the joint values (transfer or own)")
    p.add_argument("--retime", type=float, default=1.0, help="speed factor: q'(t) = q(min(t * f, 1))")
    p.add_argument("--reverse", action="store_true", help="q'(t) = q(1 - t)")
    p.add_argument("--spin", type=float, help="physics: an initial joint velocity (rad or units per second)")
    p.add_argument("--push", type=float, help="physics: a constant joint force for --push-seconds")
    p.add_argument("--push-seconds", type=float, default=0.6)
    p.add_argument("--damping", type=float, default=0.0)
    p.add_argument("--friction", type=float, default=0.0)
    p.add_argument("--stiffness", type=float, default=0.0, help="a spring back to the canonical state")
    p.add_argument("--seconds", type=float, default=4.0, help="simulated time spread over the sequence")
    p.add_argument("--delete-part", type=int, action="append", default=[], help="joint whose part is removed")
    p.add_argument("--scale-part", nargs=2, action="append", default=[], metavar=("JOINT", "FACTOR"))
    p.add_argument("--no-preview", action="store_true")
    return p.parse_args(argv)


def edited_values(args, rec: Reconstruction, asset_urdf: Path) -> np.ndarray:
    joint = rec.joints[args.joint]
    values = joint.values
    if args.transfer_from is not None:
        source = Reconstruction.from_run(args.transfer_from)
        if not 0 <= args.from_joint < len(source.joints):
            raise BenchmarkError(f"{args.transfer_from}: has {len(source.joints)} joints, no --from-joint {args.from_joint}")
        values = resample(source.times, source.joints[args.from_joint].values, rec.times)
    if args.spin is not None or args.push is not None:
        from generators.kinematics import simulate_joint

        _, values = simulate_joint(asset_urdf, f"joint_{args.joint}", args.seconds, frames=len(rec.times),
                                   damping=args.damping, friction=args.friction, stiffness=args.stiffness,
                                   velocity=args.spin or 0.0, force=args.push or 0.0, force_seconds=args.push_seconds)
    t = (rec.times - rec.times[0]) / max(rec.times[-1] - rec.times[0], 1e-12)
    if args.retime != 1.0:
        values = np.interp(np.minimum(t * args.retime, 1.0), t, values)
    if args.reverse:
        values = values[::-1] - values[-1] + values[0]
    return args.scale * values


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        rec = Reconstruction.from_run(args.run)
        if not rec.joints:
            raise BenchmarkError(f"{args.run}: its primitives form no moving part; nothing to edit")
        for j in [args.joint] + args.delete_part + [int(j) for j, _ in args.scale_part]:
            if not 0 <= j < len(rec.joints):
                raise BenchmarkError(f"{args.run}: has {len(rec.joints)} joints (0-{len(rec.joints) - 1}), no joint {j}")
        urdf = write_asset(rec, args.out / "asset", args.run.name)
        values = edited_values(args, rec, urdf)
        factors = {int(j): float(f) for j, f in args.scale_part}
        canonical, local = scale_parts(rec, factors)
        poses = rec.primitives.poses
        for j in factors:  # a scaled part moves with its own fitted joint
            if j != args.joint:
                poses = drive(rec, j, rec.joints[j].values, poses, canonical)
        poses = drive(rec, args.joint, values, poses, canonical)
        keep = np.ones(len(rec.primitives.vertices), bool)
        for j in args.delete_part:
            keep[rec.joints[j].child] = False
        write_run(rec, poses, keep, args.out, local)
        write_json({"run": str(args.run), "joint": args.joint, "values": values, "times": rec.times,
                    "arguments": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}},
                   args.out / "edit.json")
        if not args.no_preview:
            preview(rec, poses, keep, args.out, local)
    except (BenchmarkError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"joint {args.joint} ({rec.joints[args.joint].type}): values {values.min():.3f} .. {values.max():.3f} "
          f"over {len(rec.times)} frames -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
