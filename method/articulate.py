"""A reconstruction as an articulated asset: D-Prism's primitives (from a run folder) grouped into
rigid parts, a joint fitted per moving part (dynprim_bench.articulation), written as a
PartNet-Mobility-style folder that generators.kinematics / SAPIEN loads and
`python -m generators.build --partnet-dir` renders again.

    python -m method.articulate --run runs/dprism/door --out assets/door_reconstructed

Writes <out>/mobility.urdf, textured_objs/<part>.obj (the union of the part's primitive meshes at
the first frame, coloured per part), semantics.txt, meta.json, bounding_box.json and joints.json
(each joint's type, axis, origin, limits and its value per frame).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from dynprim_bench import articulation
from dynprim_bench.errors import BenchmarkError
from dynprim_bench.io import write_json
from dynprim_bench.view_scene import RigidMeshes, colour, dprism_primitives

CONTINUOUS_RANGE = 2 * np.pi - 0.2  # a revolute joint turning this far is written as continuous


@dataclass
class Reconstruction:
    """Primitives with per-frame poses, their rigid parts and joints (canonical frame 0)."""

    primitives: RigidMeshes
    times: np.ndarray  # [T]
    labels: np.ndarray  # [K] part of each primitive
    base: int  # the base part's label
    joints: list  # articulation.Joint, child = primitive indices

    @classmethod
    def from_run(cls, run_dir: Path, tol: float = articulation.CENTRE_TOL) -> "Reconstruction":
        prims = dprism_primitives(run_dir)
        table = json.loads((Path(run_dir) / "primitives.json").read_text())
        times = np.array([f["time"] for f in table["frames"]])
        volumes = np.array([np.prod(np.ptp(v, axis=0)) for v in prims.vertices])  # bounding-box volumes: weights
        labels, base, joints = articulation.articulate(prims.poses, prims.poses[0, :, :3, 3], 0, volumes, tol,
                                                       use_rotations=False)
        return cls(prims, times, labels, base, joints)

    def part_mesh(self, members, frame: int = 0) -> trimesh.Trimesh:
        """The union of the members' primitive meshes, posed at `frame` (world coordinates)."""
        meshes = []
        for k in members:
            P = self.primitives.poses[frame, k]
            meshes.append(trimesh.Trimesh(self.primitives.vertices[k] @ P[:3, :3].T + P[:3, 3],
                                          self.primitives.faces[k], process=False))
        return trimesh.util.concatenate(meshes)


def to_asset(rec: Reconstruction, name: str):
    """generators.asset.Asset of the reconstruction: link `body` (the base part) and one link per
    joint, meshes at frame 0, joint limits from the fitted values."""
    from generators.asset import Asset, Joint, Link, MotionScript, coloured

    body = np.nonzero(rec.labels == rec.base)[0]
    links = [Link("body", "base", coloured(rec.part_mesh(body), colour(0)))]
    keys = {}
    for i, j in enumerate(rec.joints):
        lo, hi = j.limits
        kind = "continuous" if j.type == "revolute" and hi - lo > CONTINUOUS_RANGE else j.type
        origin = j.origin if j.type == "revolute" else rec.part_mesh(j.child).centroid
        joint = Joint(f"joint_{i}", kind, "base", origin, j.axis, (lo, hi))
        links.append(Link(f"part_{i}", f"part_{i}", coloured(rec.part_mesh(j.child), colour(i + 1)), joint))
        keys[joint.name] = list(zip(rec.times.tolist(), j.values.tolist()))
    return Asset(name, links, MotionScript(keys))


def write_asset(rec: Reconstruction, out: Path, name: str) -> Path:
    from generators.urdf import write_partnet_folder

    out = Path(out)
    urdf = write_partnet_folder(to_asset(rec, name), out)
    write_json({"schema_version": "1.0", "canonical_time": float(rec.times[0]),
                "joints": [{"name": f"joint_{i}", "link": f"part_{i}", "type": j.type, "axis": j.axis, "origin": j.origin,
                            "limits": j.limits, "times": rec.times, "values": j.values, "primitives": j.child}
                           for i, j in enumerate(rec.joints)],
                "convention": "axis and origin in world coordinates at the canonical time; values (rad or "
                              "scene units) from the canonical time, positive about / along the axis"},
               out / "joints.json")
    return urdf


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m method.articulate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", type=Path, required=True, help="a D-Prism run folder (primitives.json, meshes/)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--name", default=None)
    p.add_argument("--tol", type=float, default=articulation.CENTRE_TOL, help="rigid-group tolerance: mean change of distance between primitive centres, scene units")
    args = p.parse_args(argv)
    try:
        rec = Reconstruction.from_run(args.run, args.tol)
        urdf = write_asset(rec, args.out, args.name or args.run.name)
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(np.unique(rec.labels))} parts, {len(rec.joints)} joints "
          f"({', '.join(j.type for j in rec.joints)}) -> {urdf}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
