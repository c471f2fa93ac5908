"""Camera paths as pure functions: parameters + generator -> camera-to-world matrices.

Convention: world Z-up; c2w in OpenGL/Blender form (camera x right, y up, looks along -z), as
D-NeRF's transforms_*.json store them.

Two regimes for the training views (`CameraPathConfig.regime`, names in dynprim_bench.names):
`hemisphere` gives every timestamp its own seeded viewpoint on the upper-hemisphere band (the
"teleporting" camera of D-NeRF's and DG-Mesh's synthetic scenes, the paper's regime); `orbit` is
one continuous hand-held path (a casual capture).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynprim_bench.names import DEFAULT_REGIME, REGIMES

# D-NeRF's synthetic scenes use this field of view (transforms_*.json: camera_angle_x).
DNERF_CAMERA_ANGLE_X = 0.6911112070083618


@dataclass(frozen=True)
class CameraPathConfig:
    regime: str = DEFAULT_REGIME  # "hemisphere" (independent view per timestamp) or "orbit" (continuous)
    radius: float = 4.0  # distance to the look-at point, scene units (D-NeRF: ~4)
    elevation_deg: tuple[float, float] = (15.0, 50.0)  # band on the upper hemisphere
    # orbit only:
    azimuth_turns: float = 1.0  # full turns around the object over the sequence
    elevation_cycles: float = 1.5  # up-and-down sweeps through the band over the sequence
    jitter_deg: float = 1.5  # amplitude of smooth hand-held jitter in azimuth/elevation
    jitter_radius: float = 0.05  # amplitude of smooth jitter in radius
    jitter_target: float = 0.02  # amplitude of smooth jitter of the look-at point
    camera_angle_x: float = DNERF_CAMERA_ANGLE_X


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenGL camera-to-world [4, 4] at `eye` looking at `target`."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, np.cross(back, right), back, eye
    return c2w


def spherical_to_xyz(radius, azimuth, elevation) -> np.ndarray:
    """Points [..., 3] at `radius` with azimuth about +z and elevation above the xy plane (radians)."""
    radius, azimuth, elevation = np.broadcast_arrays(radius, azimuth, elevation)
    return np.stack([radius * np.cos(elevation) * np.cos(azimuth),
                     radius * np.cos(elevation) * np.sin(azimuth),
                     radius * np.sin(elevation)], axis=-1)


def smooth_noise(times: np.ndarray, rng: np.random.Generator, dims: int, n_waves: int = 4,
                 max_freq: float = 6.0) -> np.ndarray:
    """Smooth zero-mean noise [T, dims] in [-1, 1]: a sum of random low-frequency sinusoids."""
    freqs = rng.uniform(0.5, max_freq, size=(n_waves, dims))
    phases = rng.uniform(0, 2 * np.pi, size=(n_waves, dims))
    amps = rng.uniform(0.5, 1.0, size=(n_waves, dims))
    waves = amps[None] * np.sin(2 * np.pi * freqs[None] * times[:, None, None] + phases[None])
    return waves.sum(1) / amps.sum(0)[None]


def train_path(times: np.ndarray, cfg: CameraPathConfig, rng: np.random.Generator) -> np.ndarray:
    """The monocular capture: one c2w [T, 4, 4] per timestamp, in the regime `cfg.regime`."""
    if cfg.regime == "hemisphere":
        return hemisphere_views(len(times), cfg, rng)
    if cfg.regime == "orbit":
        return orbit_path(times, cfg, rng)
    raise ValueError(f"unknown camera regime {cfg.regime!r} ({', '.join(REGIMES)})")


def hemisphere_views(n: int, cfg: CameraPathConfig, rng: np.random.Generator) -> np.ndarray:
    """n independent viewpoints c2w [n, 4, 4]: azimuth uniform in [0, 2 pi), elevation uniform by
    area on the band (sin(elevation) uniform), at cfg.radius, looking at the origin."""
    lo, hi = np.radians(cfg.elevation_deg)
    azimuth = rng.uniform(0, 2 * np.pi, size=n)
    elevation = np.arcsin(rng.uniform(np.sin(lo), np.sin(hi), size=n))
    return np.stack([look_at(e, np.zeros(3)) for e in spherical_to_xyz(cfg.radius, azimuth, elevation)])


def orbit_path(times: np.ndarray, cfg: CameraPathConfig, rng: np.random.Generator) -> np.ndarray:
    """One continuous hand-held path c2w [T, 4, 4]: `azimuth_turns` turns, `elevation_cycles`
    sweeps through the band, smooth seeded jitter of angles, radius and look-at point."""
    times = np.asarray(times, dtype=np.float64)
    lo, hi = np.radians(cfg.elevation_deg)
    azimuth0 = rng.uniform(0, 2 * np.pi)
    noise = smooth_noise(times, rng, dims=6)
    jitter = np.radians(cfg.jitter_deg)
    azimuth = azimuth0 + 2 * np.pi * cfg.azimuth_turns * times + jitter * noise[:, 0]
    sweep = 0.5 - 0.5 * np.cos(2 * np.pi * cfg.elevation_cycles * times)
    margin = min(jitter, (hi - lo) / 4)
    elevation = lo + margin + (hi - lo - 2 * margin) * sweep + margin * noise[:, 1]
    radius = cfg.radius + cfg.jitter_radius * noise[:, 2]
    target = cfg.jitter_target * noise[:, 3:6]
    eyes = spherical_to_xyz(radius, azimuth, elevation) + target
    return np.stack([look_at(e, t) for e, t in zip(eyes, target)])


def held_out_views(train_c2w: np.ndarray, n_views: int, cfg: CameraPathConfig,
                   rng: np.random.Generator) -> np.ndarray:
    """c2w [n_views, 4, 4] at other viewpoints: azimuth 60-300 deg away from the train camera of
    the same timestamp (`train_c2w` holds those), elevation anywhere in the band."""
    if n_views == 0:
        return np.zeros((0, 4, 4))
    eyes = train_c2w[:, :3, 3]
    base_az = np.arctan2(eyes[:, 1], eyes[:, 0])
    azimuth = base_az + rng.uniform(np.radians(60), np.radians(300), size=n_views)
    lo, hi = np.radians(cfg.elevation_deg)
    elevation = rng.uniform(lo, hi, size=n_views)
    return np.stack([look_at(e, np.zeros(3)) for e in spherical_to_xyz(cfg.radius, azimuth, elevation)])


def intrinsics(width: int, height: int, camera_angle_x: float) -> np.ndarray:
    """Pinhole K [3, 3] (pixels) as D-NeRF computes it: focal = 0.5 W / tan(0.5 camera_angle_x)."""
    focal = 0.5 * width / np.tan(0.5 * camera_angle_x)
    return np.array([[focal, 0, width / 2], [0, focal, height / 2], [0, 0, 1.0]])
