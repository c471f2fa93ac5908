"""D-Prism configuration: one dataclass per component, the paper's per-object settings, and the
named presets `paper` (the paper's numbers) and `cpu` (fits a 2-core CPU; the default without CUDA)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace

import torch

# Paper, supplementary Tab. "Initialization Settings": K / N_gs / s_scene per object.
PAPER_OBJECTS = {
    "rubiks_cube": (10, 50_000, 0.4), "treasure_box": (10, 50_000, 0.4), "door": (20, 10_000, 0.2),
    "pliers": (50, 8_000, 0.1), "folding_chair": (50, 10_000, 0.1), "sunglasses": (25, 10_000, 0.25),
    "dnerf": (50, 5_000, 0.25),  # the D-NeRF humanoids
}


CPU_START = 25  # primitives the cpu preset starts with
CPU_KEEPS_PAPER_K = frozenset({"door"})  # objects it starts at the paper's K instead
# The cpu preset's opacity lr, as a share of lr_primitive. The parsimony loss lowers every opacity
# (0.9 at the start) by about this lr per Adam step; 0.1 suited 4,400 steps, and 1/15 over 6,400 ends
# them at the same ~0.5. At 0.1 over 6,400 steps they cross the 0.3 prune threshold together (the
# pliers ended with 4 of 22 above it, delta_0.10 0.930; docs/2026-12-18b-opacity-rate.md).
OPACITY_LR_SCALE = 1 / 15


@dataclass
class ModelConfig:
    n_primitives: int = 20  # initial primitive count (the paper's K)
    n_gs: int = 10_000  # Gaussians bound to each primitive
    s_scene: float = 0.2  # multiplies the initial primitive scales
    ico_level: int = 2  # icosphere subdivisions of each primitive mesh (2: 162 vertices, 320 faces)
    sh_degree: int = 3
    deform: bool = True  # False: a learnable pose per primitive per frame instead of the network
    net_depth: int = 8
    net_width: int = 256
    k_pos: int = 10
    k_time: int = 6
    se3: bool = False  # False: the paper's T + dT, R + dR; True: the outputs are a twist (ours; model.DPrism.apply_offsets)
    # Where each Gaussian's "three nearest fixed centres" (its frame and dmax) are found: "shape",
    # on the current superquadrics, again every gs_neighbours_every iterations (see
    # BoundGaussians.refresh_neighbours), or "sphere", once on the unit icosphere (measured worse:
    # box-like primitives get discs 2-3x too wide; docs/2026-12-15-dprism-orbit-diagnostics.md).
    gs_neighbours: str = "shape"
    gs_neighbours_every: int = 10


@dataclass
class LossConfig:
    """Weights from the paper (Implementation Details); L_gs and L_mask have weight 1."""

    ssim: float = 0.2  # L_gs = (1 - ssim) L1 + ssim (1 - SSIM), as 3DGS
    mask: float = 1.0
    over: float = 1.0
    parsi: float = 0.1
    vol: float = 0.05
    smooth: float = 1.0
    trans: float = 0.5
    back: float = 0.01
    range: float = 0.0  # ours: L_range (losses.loss_range), on in the cpu preset where training uses crops
    range_pad: float = 0.1
    trans_until: float = 0.3  # L_trans is applied during this fraction of the main stage ("early")
    vol_until: float = 1.0  # L_vol is applied during warm-up and this fraction of the main stage
    over_points: int = 64  # points sampled inside each primitive for L_over
    silhouette_sigma: float = 1.0  # soft-silhouette edge width, pixels at the training resolution


@dataclass
class TrainConfig:
    resolution: int = 800  # training image side (images are resized)
    crop: float = 0.0  # > 0: train on square crops of this many times the largest mask extent (method/data.py)
    warmup_iters: int = 5_000  # deformation network frozen
    main_iters: int = 60_000
    refine_iters: int = 60_000
    lr_primitive: float = 1e-3
    lr_opacity_scale: float = 1.0  # opacity lr = lr_primitive x this (ours; < 1 lets shapes settle first)
    lr_deform: float = 8e-4
    lr_sh: float = 2.5e-3
    lr_gaussian: float = 1e-3  # refinement-only Gaussian parameters (before the x0.01 below)
    refine_lr_scale: float = 0.01
    control_every: int = 2_000  # adaptive control period (the hook; see method/control.py)
    recycle_every: int = 0  # > 0: every this many main iterations, revive a deformation network whose last layer died (Trainer.recycle; ours)
    # > 0: the warm-up sees only frames with t <= track_still, and the main stage's frames t <= a
    # bound that grows linearly from track_still to 1 over this fraction of the main stage (ours).
    grow_window: float = 0.0
    # > 0: while the window grows, this share of the main stage's draws comes from its newest frames
    # (t > bound - window_front_width), so each frame is fitted soon after it is admitted (ours).
    window_front: float = 0.0
    window_front_width: float = 0.05
    track_still: float = 0.1  # the start taken as still: the window's first bound (named for the removed tracking stage; records hold it)
    ckpt_every: int = 1_000
    log_every: int = 50
    background: float = 1.0  # white, as the evaluation composites
    backend: str = "auto"  # auto | torch | gsplat
    seed: int = 0


@dataclass
class ControlConfig:
    enabled: bool = True
    clone: bool = True
    merge: bool = True
    prune: bool = True
    tau_g: float = 4e-5  # Gaussian gradient threshold
    tau_p: float = 0.15  # share of a primitive's Gaussians above tau_g that triggers a clone
    clone_max_scale: float = 0.5  # a primitive larger than this (largest semi-axis / scene extent) is halved first
    merge_tau: float = 0.7  # tau_o: overlap that links a primitive to its most-overlapping neighbour
    merge_drop_overlap: float = 0.8  # in a group, members overlapping another member more than this are dropped
    merge_drop_volume: float = 1 / 3  # ... and members under this share of the group's largest volume
    prune_opacity: float = 0.3
    prune_volume_jump: float = 10.0
    overlap_points: int = 256  # samples per primitive for the overlap ratios
    overlap_times: int = 16  # timestamps the overlap is averaged over
    max_primitives: int = 200


@dataclass
class DPrismConfig:
    preset: str = "cpu"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    control: ControlConfig = field(default_factory=ControlConfig)

    def to_dict(self) -> dict:
        return asdict(self)


def preset(name: str, object_name: str | None = None) -> DPrismConfig:
    """`paper`: the paper's schedule and per-object K / N_gs / s_scene. `cpu`: the same model at
    low resolution with few Gaussians and 8,100 iterations (7-11 min of training per object on 2
    cores; 6,000 main iterations: on the paper regime's door 1,300 left the leaf's motion half
    learned, delta_0.10 0.66 -> 0.84 with the oracle-binding ceiling 0.76 -> 1.00,
    docs/2026-12-15-dprism-paper-regime.md; 4,000 -> 6,000 with the slower opacity rate below: door
    EPE 0.044 -> 0.033, chest 0.179 -> 0.148, docs/2026-12-18b-opacity-rate.md)."""
    K, n_gs, s_scene = PAPER_OBJECTS.get(object_name or "", PAPER_OBJECTS["dnerf"])
    if name == "paper":
        return DPrismConfig("paper", ModelConfig(n_primitives=K, n_gs=n_gs, s_scene=s_scene, gs_neighbours="shape"), LossConfig(),
                            TrainConfig(), ControlConfig())
    if name == "cpu":
        # CPU_START primitives to start, not the paper's K, but the door's 20. Down from 50: the
        # pliers' and chair's 50 clone to ~42 and double the step time; from 25 the chair scored
        # better, the pliers about the same (delta_0.10 0.994 vs 0.997; docs/2026-12-16c-binding-tolerance.md).
        # Up from 10 without cloning: cube delta_0.10 0.761 -> 0.770 (orbit 0.368 -> 0.614), chest
        # 0.509 -> 0.517 (orbit 0.389 -> 0.467); the door at 25: 0.963 -> 0.955 (orbit 0.561 -> 0.515)
        # (docs/2026-12-22e-motion-priors-and-more-primitives.md, docs/2026-12-22f-a-25-primitive-start.md).
        # Primitives start at s_scene 0.1 (not the paper's per-object 0.1-0.4) with no L_vol, whose
        # price on a thin primitive is more than the mask loss a sunglasses temple is worth at 64 px:
        # only then does the warm-up's state hold the temples (docs/2026-12-19-thin-parts-and-tracking.md).
        # se3: the network's rotation and translation outputs are one twist, so a primitive turns
        # about an axis through the part rather than its own centre (with window_front below: the
        # hemisphere cube 0.770 -> 0.819, the orbit door 0.561 -> 0.808;
        # docs/2026-12-24e-frontier-draws-and-se3-follow-the-cube.md).
        model = ModelConfig(n_primitives=K if object_name in CPU_KEEPS_PAPER_K else CPU_START, n_gs=120, s_scene=0.1, ico_level=1, sh_degree=1, net_width=128, gs_neighbours="shape",
                            se3=True)
        # A short schedule needs faster rates; opacities move 15x slower than shapes so that
        # primitives settle before the mask and parsimony losses fade them. The warm-up fits the
        # frames with t <= 0.05, and the main stage's frames widen from there to all of them over
        # its first 60 %, so each new frame starts near one already fitted (sunglasses delta_0.10
        # 0.835 -> 0.94; L_trans, which held primitives still early, is not needed then;
        # docs/2026-12-22-a-growing-time-window.md). Half of the draws while it widens come from its
        # newest 5 % (window_front), so a new frame is fitted before the next ones are admitted.
        train = TrainConfig(resolution=64, crop=1.2, warmup_iters=2_000, main_iters=6_000, refine_iters=100,
                            lr_primitive=5e-3, lr_opacity_scale=OPACITY_LR_SCALE, lr_deform=1e-3, lr_sh=1e-2, lr_gaussian=1e-2,
                            refine_lr_scale=0.1, control_every=250, ckpt_every=250, log_every=25, backend="auto",
                            track_still=0.05, grow_window=0.6, window_front=0.5)
        loss = LossConfig(over_points=32, vol=0.0, vol_until=0.0, trans=0.0, range=1.0)
        # The paper's tau_g = 4e-5 is on 3DGS screen-space gradients at 800 px; the clone rule here
        # sees world-space centre gradients of a 64 px loss, whose median is ~2e-3 on the door:
        # 0.02 lets about one primitive in twenty qualify at a control step (0.005: 18 of 20).
        # No pruning: the volume-jump rule removed the 17 thin primitives of the sunglasses at
        # iteration 1,150 (docs/2026-12-19-thin-parts-and-tracking.md). No cloning: it doubled the
        # primitives and the step time; without it delta_0.10 rose on the door (0.948 -> 0.963),
        # chest, pliers and sunglasses, held on the chair, fell on the cube (0.778 -> 0.761, ten
        # primitives; docs/2026-12-22c-a-cpu-preset-without-cloning.md); on the orbit it costs the
        # ten-primitive cube and chest (0.637 -> 0.368, 0.493 -> 0.389; docs/2026-12-22d). tau_g / tau_p stay for
        # `method.control.clone=true` (the clone ablation).
        control = ControlConfig(clone=False, tau_g=0.02, overlap_times=8, overlap_points=128, prune=False)
        return DPrismConfig("cpu", model, loss, train, control)
    raise ValueError(f"unknown preset {name!r} (paper or cpu)")


def default_preset() -> str:
    return "paper" if torch.cuda.is_available() else "cpu"


def apply_overrides(cfg: DPrismConfig, overrides: dict) -> DPrismConfig:
    """Nested overrides like {"train": {"main_iters": 100}, "model": {"n_primitives": 8}}; unknown keys raise."""
    out = cfg
    for section, values in overrides.items():
        if section == "preset":
            continue
        current = getattr(out, section, None)
        if current is None or not isinstance(values, dict):
            raise ValueError(f"unknown D-Prism config section {section!r} (model, loss, train, control)")
        names = {f.name for f in fields(current)}
        bad = set(values) - names
        if bad:
            raise ValueError(f"unknown D-Prism {section} option(s) {sorted(bad)}; known: {sorted(names)}")
        for name, value in values.items():
            check_value(section, name, value, getattr(current, name))
        out = replace(out, **{section: replace(current, **values)})
    return out


# options that must be at least 1 (counts, sizes, periods used as a modulus); every other number >= 0
AT_LEAST_ONE = {("model", "n_primitives"), ("model", "n_gs"), ("model", "net_depth"), ("model", "net_width"),
                ("train", "resolution"), ("train", "ckpt_every"), ("train", "log_every"), ("model", "gs_neighbours_every")}


def check_value(section: str, name: str, value, default) -> None:
    """An override of the type of the preset's value (an int where a float is expected is fine), a
    finite number >= 0 (>= 1 for AT_LEAST_ONE): a ValueError naming `section.name` otherwise."""
    kind = type(default)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = {bool: isinstance(value, bool), int: number and isinstance(value, int), float: number,
          str: isinstance(value, str)}.get(kind, True)
    if not ok:
        raise ValueError(f"{section}.{name}={value!r}: expected {'a whole number' if kind is int else kind.__name__} "
                         f"(the preset's is {default!r})")
    if kind in (int, float):
        low = 1 if (section, name) in AT_LEAST_ONE else 0
        if not math.isfinite(value) or value < low:
            raise ValueError(f"{section}.{name}={value!r}: must be a finite number >= {low}")
