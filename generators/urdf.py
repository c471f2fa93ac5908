"""Write an `Asset` as a PartNet-Mobility-style folder, and check such a folder before use.

Layout (as PartNet-Mobility): mobility.urdf, textured_objs/<link>.obj, semantics.txt, meta.json,
bounding_box.json. Meshes are stored in rest world coordinates; each link's visual origin is minus
its pivot, so the link frame sits at the joint.
"""
from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from . import __version__
from .asset import Asset

SEMANTIC_JOINT = {"revolute": "hinge", "continuous": "hinge", "prismatic": "slider", "fixed": "static"}


class AssetError(ValueError):
    """A PartNet-Mobility folder that cannot be used; the message names the file."""


def _xyz(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in v)


def urdf_string(asset: Asset) -> str:
    robot = ET.Element("robot", name=asset.name)
    ET.SubElement(robot, "link", name="base")
    pivots = {"base": np.zeros(3)}
    for link in asset.links:
        pivots[link.name] = link.joint.origin if link.joint is not None else np.zeros(3)
    for link in asset.links:
        el = ET.SubElement(robot, "link", name=link.name)
        if link.mesh is not None:
            vis = ET.SubElement(el, "visual", name=f"{link.name}_visual")
            ET.SubElement(vis, "origin", xyz=_xyz(-pivots[link.name]), rpy="0 0 0")
            geom = ET.SubElement(vis, "geometry")
            ET.SubElement(geom, "mesh", filename=f"textured_objs/{link.name}.obj")
        j = link.joint
        jname, jtype, parent = (j.name, j.type, j.parent) if j else (f"fixed_{link.name}", "fixed", "base")
        jel = ET.SubElement(robot, "joint", name=jname, type=jtype)
        ET.SubElement(jel, "origin", xyz=_xyz(pivots[link.name] - pivots[parent]), rpy="0 0 0")
        ET.SubElement(jel, "parent", link=parent)
        ET.SubElement(jel, "child", link=link.name)
        if j is not None and jtype != "fixed":
            ET.SubElement(jel, "axis", xyz=_xyz(j.axis))
            if jtype != "continuous":
                ET.SubElement(jel, "limit", lower=f"{j.limit[0]:.9g}", upper=f"{j.limit[1]:.9g}")
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_partnet_folder(asset: Asset, folder: Path) -> Path:
    """Write the asset as a PartNet-Mobility-style folder; returns the mobility.urdf path."""
    folder = Path(folder)
    (folder / "textured_objs").mkdir(parents=True, exist_ok=True)
    for link in asset.links:
        if link.mesh is not None:
            # unmerged vertices so that each face's colour survives as vertex colours
            mesh = link.mesh.copy()
            mesh.unmerge_vertices()
            mesh.export(folder / "textured_objs" / f"{link.name}.obj", include_normals=False)
    (folder / "mobility.urdf").write_text(urdf_string(asset))
    lines = [f"{l.name} {SEMANTIC_JOINT[l.joint.type if l.joint else 'fixed']} {l.semantic}" for l in asset.links]
    (folder / "semantics.txt").write_text("\n".join(lines) + "\n")
    (folder / "meta.json").write_text(json.dumps(
        {"model_cat": asset.name, "source": "dynprim-bench procedural", "generator_version": __version__},
        indent=2, sort_keys=True) + "\n")
    bounds = np.array([l.mesh.bounds for l in asset.links if l.mesh is not None])
    (folder / "bounding_box.json").write_text(json.dumps(
        {"min": bounds[:, 0].min(0).round(9).tolist(), "max": bounds[:, 1].max(0).round(9).tolist()}) + "\n")
    return folder / "mobility.urdf"


def check_partnet_folder(folder: Path) -> Path:
    """Return the folder's mobility.urdf after checking that it and every mesh it names exist."""
    folder = Path(folder)
    urdf = folder / "mobility.urdf"
    if not folder.is_dir():
        raise AssetError(f"{folder}: not a folder")
    if not urdf.is_file():
        raise AssetError(f"{urdf}: missing (a PartNet-Mobility object folder holds mobility.urdf)")
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise AssetError(f"{urdf}: not valid XML ({exc})") from None
    names = [m.get("filename", "") for m in root.iter("mesh")]
    if not names:
        raise AssetError(f"{urdf}: names no mesh files")
    missing = [n for n in names if not (folder / n.removeprefix("package://")).is_file()]
    if missing:
        raise AssetError(f"{urdf}: {len(missing)} mesh file(s) missing, e.g. {os.path.join(str(folder), missing[0])}")
    return urdf


def semantics(folder: Path) -> dict[str, str]:
    """link name -> semantic label, from semantics.txt when present."""
    path = Path(folder) / "semantics.txt"
    if not path.is_file():
        return {}
    out = {}
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 3:
            out[parts[0]] = parts[2]
    return out
