"""The names every layer shares: objects, camera regimes, sequence folders, frame files, metrics,
schema versions. Generators, harness, leaderboard and D-Prism all read them from here."""
from __future__ import annotations

import difflib
import re

# meta.json / metrics.json / queries: 1.1 added the camera regime and the effective multi-view factors.
SCHEMA_VERSION = "1.1"
READABLE_SCHEMAS = ("1.0", "1.1")  # 1.0 sequences are all continuous-orbit builds

OBJECTS = ("rubiks_cube", "treasure_box", "door", "pliers", "folding_chair", "sunglasses")

# Camera regimes (generators.camera_path): "hemisphere", an independent viewpoint per timestamp on
# the upper hemisphere (D-NeRF style, the paper's, the default); "orbit", one continuous hand-held
# path (a casual capture).
REGIMES = ("hemisphere", "orbit")
DEFAULT_REGIME = "hemisphere"

METRIC_GROUPS = {
    "tracking": ("EPE", "delta_0.05", "delta_0.10"),
    "mesh": ("CD_d_1e-3", "EMD_d"),
    "render": ("PSNR", "SSIM", "LPIPS_alex", "LPIPS_vgg"),
    "articulation": ("joint_axis_err_deg", "joint_pos_err", "joint_type_acc", "joint_state_err_deg", "joint_state_err"),
}

METRIC_INFO = {
    "EPE": {"higher_is_better": False, "units": "scene units (mean L2)"},
    "delta_0.05": {"higher_is_better": True, "units": "fraction of (point, time) pairs with error < 0.05"},
    "delta_0.10": {"higher_is_better": True, "units": "fraction of (point, time) pairs with error < 0.10"},
    "CD_d_1e-3": {"higher_is_better": False, "units": "1e-3 scene units^2 (0.5 x symmetric mean squared NN distance)"},
    "EMD_d": {"higher_is_better": False, "units": "scene units (mean matched distance)"},
    "PSNR": {"higher_is_better": True, "units": "dB"},
    "SSIM": {"higher_is_better": True, "units": "[0, 1]"},
    "LPIPS_alex": {"higher_is_better": False, "units": "LPIPS distance (AlexNet)"},
    "LPIPS_vgg": {"higher_is_better": False, "units": "LPIPS distance (VGG16)"},
    "joint_axis_err_deg": {"higher_is_better": False, "units": "degrees between GT and matched predicted axis (sign-free)"},
    "joint_pos_err": {"higher_is_better": False, "units": "scene units between the axis lines (revolute joints)"},
    "joint_type_acc": {"higher_is_better": True, "units": "fraction of GT joints whose matched joint has their type"},
    "joint_state_err_deg": {"higher_is_better": False, "units": "degrees, mean |q_pred - q_gt| over time (revolute)"},
    "joint_state_err": {"higher_is_better": False, "units": "scene units, mean |q_pred - q_gt| over time (prismatic)"},
}


def suggest(name: str, known) -> str:
    """'; did you mean x?' for a close known name, else ''."""
    close = difflib.get_close_matches(str(name), list(known), n=2)
    return f"; did you mean {' or '.join(close)}?" if close else ""


def sequence_name(object_name: str, regime: str) -> str:
    """Folder name of a sequence: `door` (hemisphere, the default regime) or `door-orbit`."""
    return object_name if regime == DEFAULT_REGIME else f"{object_name}-{regime}"


def split_sequence_name(folder: str) -> tuple[str, str]:
    """(object, regime) from a folder name made by sequence_name()."""
    for regime in REGIMES:
        if regime != DEFAULT_REGIME and folder.endswith(f"-{regime}"):
            return folder[: -len(regime) - 1], regime
    return folder, DEFAULT_REGIME


def index_width(n: int) -> int:
    """Digits of zero-padded frame indices for n files: 3, more past 1000."""
    return max(3, len(str(max(n - 1, 0))))


def frame_name(i: int, n: int) -> str:
    """Image file stem of frame i of n (D-NeRF's r_000)."""
    return f"r_{i:0{index_width(n)}d}"


def mesh_name(i: int, n: int) -> str:
    """Mesh file name of frame i of n (gt/ and D-Prism's meshes/)."""
    return f"mesh_{i:0{index_width(n)}d}.ply"


def mesh_index(filename: str) -> int | None:
    """The frame index of a mesh_<i>.ply name (any padding), or None."""
    m = re.fullmatch(r"mesh_(\d+)\.ply", filename)
    return int(m.group(1)) if m else None
