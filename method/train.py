"""D-Prism training: warm-up (deformation frozen), main stage, refinement (canonical T and R
frozen, Gaussians unfrozen, learning rates x refine_lr_scale). Checkpoints let an interrupted run
resume where it stopped; the adaptive-control hook runs every `control_every` main iterations."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from dynprim_bench.seeding import stage_rng
from dynprim_bench.settings import flat_settings

from . import losses
from .config import DPrismConfig
from .control import NoControl, sample_inside
from .data import TrainingData
from .deformation import live_unit_masks, recycle_dead_units
from .model import DPrism
from .render import cpu_ext, resolve_backend
from .rotation import rotation_6d_to_matrix

CHECKPOINT = "checkpoint.pt"
# 2: ModelConfig.n_primitives (was K), no model.rotation, loss.rigid or train.curriculum, Adam state
# kept through adaptive control, the network's input detached. Older checkpoints are refused by name, never patched up.
CHECKPOINT_VERSION = 2


def load_resizable(module: torch.nn.Module, state: dict) -> None:
    """load_state_dict that first resizes parameters/buffers whose shape changed (adaptive control
    changes the primitive and Gaussian counts)."""
    own = dict(module.named_parameters()) | dict(module.named_buffers())
    for name, tensor in state.items():
        if name in own and own[name].shape != tensor.shape:
            own[name].data = torch.empty_like(tensor)
    module.load_state_dict(state)


# Options removed from the code: (section, the switch, the value at which it was off, the settings
# that only mattered when it was on). A checkpoint written with the switch off reloads; one trained
# with it on is refused, its setting named. The tracking stage measured no gain over the growing
# window (docs/2026-12-22b-the-orbit-with-the-new-preset.md); local rigidity between primitives held
# the orbit door's leaf to its frame, with neighbours by distance or by motion group
# (docs/2026-12-23c-local-rigidity-as-the-preset.md, docs/2026-12-23d-rigidity-within-motion-groups.md).
REMOVED_OPTIONS = [("train", "track_iters", 0, ("track_lr", "track_lr_rotation", "track_rigid", "track_neighbours",
                                                "track_window", "track_velocity", "track_fit_iters", "track_fit_lr")),
                   ("loss", "rigid", 0.0, ("rigid_k",))]


def with_new_defaults(config: dict) -> dict:
    """A checkpoint's config with the options added since it was written set to their dataclass
    defaults, which are what the code did before each option existed, and the options removed since
    dropped where they were off (so an older run of the same configuration still resumes and reloads)."""
    from dataclasses import fields

    from .config import ControlConfig, LossConfig, ModelConfig, TrainConfig

    out = dict(config)
    for section, cls in (("model", ModelConfig), ("loss", LossConfig), ("train", TrainConfig), ("control", ControlConfig)):
        if isinstance(out.get(section), dict):
            out[section] = {**{f.name: f.default for f in fields(cls)}, **out[section]}
    for section, switch, off, dependent in REMOVED_OPTIONS:
        values = out.get(section)
        if isinstance(values, dict) and values.get(switch, off) == off:
            out[section] = {k: v for k, v in values.items() if k != switch and k not in dependent}
    return out


def config_changes(written: dict, wanted: dict) -> list[str]:
    """`section.key: written -> wanted` for each setting in which two configuration dicts differ."""
    a, b = flat_settings(written), flat_settings(wanted)
    return [f"{k}: {a.get(k, 'unset')} -> {b.get(k, 'unset')}" for k in sorted(a.keys() | b.keys())
            if a.get(k, "unset") != b.get(k, "unset")]


class Trainer:
    def __init__(self, cfg: DPrismConfig, data: TrainingData, run_dir: Path, controller=None, progress: bool = True):
        self.cfg, self.data, self.run_dir = cfg, data, Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(cfg.train.seed)
        self.rng = stage_rng(cfg.train.seed, "dprism_views")
        self.model = DPrism(cfg.model, data.motion_range, len(data.times), stage_rng(cfg.train.seed, "dprism_init"))
        self.controller = controller or NoControl()
        self.backend = resolve_backend(cfg.train.backend)
        self.threads = torch.get_num_threads()  # the compiled kernels' (see cpu_ext.threads_for_kernels)
        self.bg = torch.full((3,), float(cfg.train.background))
        self.iteration, self.history, self.progress = 0, [], progress
        self.total = cfg.train.warmup_iters + cfg.train.main_iters + cfg.train.refine_iters
        self.seconds = 0.0
        self._stage = None
        self.optimizer = None
        self._last_centres = None  # rendered Gaussian centres whose gradient the clone rule reads
        self._box = torch.tensor(np.asarray(data.motion_range), dtype=torch.float32)
        self.recycled = 0  # deformation-network units re-initialised (train.recycle_every)

    # ----- stages and optimiser -------------------------------------------------------------
    def stage(self, it: int | None = None) -> str:
        it = self.iteration if it is None else it
        t = self.cfg.train
        if it < t.warmup_iters:
            return "warmup"
        return "main" if it < t.warmup_iters + t.main_iters else "refine"

    def build_optimizer(self) -> None:
        """Parameter groups of the current stage (a new Adam: stages change what is trained)."""
        t, m, stage = self.cfg.train, self.model, self.stage()
        scale = t.refine_lr_scale if stage == "refine" else 1.0
        p, g = m.prims, m.gaussians
        groups = [{"params": [p.e_raw, p.log_scale], "lr": t.lr_primitive * scale, "name": "shape"},
                  {"params": [p.opacity_raw], "lr": t.lr_primitive * t.lr_opacity_scale * scale, "name": "opacity"},
                  {"params": [g.sh], "lr": t.lr_sh * scale, "name": "sh"}]
        if stage in ("warmup", "main"):
            groups.append({"params": [p.T, p.rot6d], "lr": t.lr_primitive, "name": "pose"})
        else:
            groups.append({"params": [g.bary_logits, g.log_scale_offset, g.quat_offset], "lr": t.lr_gaussian * scale, "name": "gaussian"})
        if stage != "warmup":
            nets = list(m.deform.parameters()) + list(m.inverse.parameters()) if m.cfg.deform else [m.frame_dT, m.frame_dR]
            groups.append({"params": nets, "lr": (t.lr_deform if m.cfg.deform else t.lr_primitive) * scale, "name": "deform"})
        for param in m.parameters():
            param.requires_grad_(False)
        for group in groups:
            for param in group["params"]:
                param.requires_grad_(True)
        # fused: one kernel per step for all parameters instead of ~10 small calls per tensor
        self.optimizer = torch.optim.Adam(groups, eps=1e-15, fused=True)
        self._stage = stage

    # ----- one iteration ------------------------------------------------------------------
    def losses(self, i: int) -> dict[str, torch.Tensor]:
        cfg, m, d = self.cfg, self.model, self.data
        t = float(d.times[i])
        stage = self.stage()
        window = None
        if stage != "warmup":  # the pose at t and its neighbours for L_smooth, from one network pass
            dt = 1.0 / max(len(d.times) - 1, 1)
            posed, rots, dTs = m.posed_window([min(max(t + k * dt, 0.0), 1.0) for k in (-1, 0, 1)], at=1)
            window = (rots, dTs)
        else:
            posed = m.pose(t)
        out = m.render(d.cameras[i], t, self.bg, refine=stage == "refine", backend=self.backend,
                       sigma=cfg.loss.silhouette_sigma, posed=posed)
        posed = out["posed"]
        if stage == "main" and out["centres"].requires_grad and hasattr(self.controller, "observe"):
            out["centres"].retain_grad()  # per-Gaussian gradient magnitudes for cloning
            self._last_centres = out["centres"]
        main_progress = (self.iteration - cfg.train.warmup_iters) / max(cfg.train.main_iters, 1)
        L = {"gs": losses.loss_gs(out["rgb"], d.images[i], cfg.loss.ssim),
             "mask": cfg.loss.mask * losses.loss_mask(out["mask"], d.masks[i]),
             "parsi": cfg.loss.parsi * losses.loss_parsi(m.prims.opacity)}
        if cfg.loss.range > 0:
            L["range"] = cfg.loss.range * losses.loss_range(posed.T, self._box, cfg.loss.range_pad)
        if cfg.loss.vol > 0 and (stage == "warmup" or (stage == "main" and main_progress < cfg.loss.vol_until)):
            L["vol"] = cfg.loss.vol * losses.loss_vol(m.prims.e, m.prims.log_scale.exp())
        if cfg.loss.over > 0:
            R = rotation_6d_to_matrix(posed.rot6d)
            L["over"] = cfg.loss.over * losses.loss_over(self._inside_points(posed.T, R), posed.T, R, m.prims.e,
                                                         m.prims.scale, m.prims.opacity)
        if window is not None:
            rots, dTs = window
            L["smooth"] = cfg.loss.smooth * losses.loss_smooth(dTs, rots)
            if cfg.loss.trans > 0 and stage == "main" and main_progress < cfg.loss.trans_until:
                L["trans"] = cfg.loss.trans * losses.loss_trans(posed.dT)
            if m.cfg.deform:
                back = m.inverse_offset((m.prims.T + posed.dT).detach(), t)
                L["back"] = cfg.loss.back * losses.loss_back(posed.dT.detach(), back)
        return L

    def time_bound(self) -> float:
        """The latest training time a frame may be drawn from now (1: every frame)."""
        t, stage = self.cfg.train, self.stage()
        if t.grow_window <= 0 or stage == "refine":
            return 1.0
        if stage == "warmup":  # the canonical state is the start's
            return t.track_still
        progress = (self.iteration - t.warmup_iters) / max(t.main_iters * t.grow_window, 1)
        return t.track_still + (1.0 - t.track_still) * min(progress, 1.0)

    def sample_frame(self) -> int:
        bound, t = self.time_bound(), self.cfg.train
        times = np.asarray(self.data.times)
        if bound < 1.0:
            allowed = np.flatnonzero(times <= bound)
            if len(allowed):
                if t.window_front > 0 and self.stage() == "main" and self.rng.random() < t.window_front:
                    newest = allowed[times[allowed] > bound - t.window_front_width]
                    allowed = newest if len(newest) else allowed
                return int(allowed[self.rng.integers(len(allowed))])
        return int(self.rng.integers(len(times)))

    def _inside_points(self, T: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        """cfg.loss.over_points random points inside each primitive posed at T [K, 3], R [K, 3, 3], world [K * n, 3]."""
        m = self.model
        with torch.no_grad():  # the samples are data: no graph to build
            local = sample_inside(m.prims.e, m.prims.scale, self.cfg.loss.over_points, None)
            return (torch.einsum("kij,knj->kni", R, local) + T[:, None]).reshape(-1, 3)

    def step(self) -> dict[str, float]:
        if self.backend != "cpp":
            return self._step()
        with cpu_ext.threads_for_kernels(self.threads):
            return self._step()

    def _step(self) -> dict[str, float]:
        if self._stage != self.stage():
            self.build_optimizer()
        m = self.model
        if m.cfg.gs_neighbours == "shape" and self.iteration % max(m.cfg.gs_neighbours_every, 1) == 0:
            with torch.no_grad():
                m.gaussians.refresh_neighbours(m.prims.local_vertices(), m.prims.faces)
        i = self.sample_frame()
        L = self.losses(i)
        total = sum(L.values())
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        self._check_finite(total, L)
        if self._last_centres is not None:
            self.controller.observe(self._last_centres.grad)
        self._last_centres = None
        self.optimizer.step()
        self.iteration += 1
        t = self.cfg.train
        done_main = self.iteration - t.warmup_iters
        if (self.stage() == "main" and t.control_every > 0 and done_main > 0 and done_main % t.control_every == 0
                and self.iteration < t.warmup_iters + t.main_iters):
            self.controller.step(self.model, self.optimizer, self.iteration)  # edits the optimizer's state in place
        if (self.stage() == "main" and t.recycle_every > 0 and self.model.cfg.deform and done_main % t.recycle_every == 0):
            self.recycle()
        return {"iteration": self.iteration, "stage": self._stage, "total": float(total.detach()), **{k: float(v.detach()) for k, v in L.items()}}

    def _check_finite(self, total: torch.Tensor, L: dict) -> None:
        """Stop before a non-finite loss or gradient reaches the parameters (and a checkpoint)."""
        grads = [p.grad for p in self.model.parameters() if p.grad is not None and p.requires_grad]
        # one fused norm over every gradient: finite norms mean finite entries (the exact per-tensor
        # test below runs only when a norm is not finite, e.g. a finite gradient whose norm overflows)
        if bool(torch.isfinite(total)) and (not grads or bool(torch.isfinite(torch.stack(torch._foreach_norm(grads))).all())):
            return
        bad = [name for name, p in self.model.named_parameters() if p.grad is not None and p.requires_grad
               and not bool(torch.isfinite(p.grad).all())]
        if bad or not bool(torch.isfinite(total)):
            terms = ", ".join(f"{k} {float(v.detach()):.4g}" for k, v in L.items())
            raise FloatingPointError(
                f"D-Prism training diverged at iteration {self.iteration} ({self._stage} stage): non-finite "
                f"{'gradient of ' + ', '.join(bad) if bad else 'loss'} (loss terms: {terms}); the parameters were "
                f"not updated, and the last checkpoint in {self.run_dir} is kept")

    def recycle(self) -> int:
        """When the deformation network's last hidden layer has no live unit (none positive for any
        primitive centre over 50 times in [0, 1]), its offsets are one constant and no gradient
        reaches it again: then every dead unit is re-initialised (the output is unchanged at that
        moment). A network with a live last layer is left alone."""
        net, T, times = self.model.deform, self.model.prims.T.detach(), torch.linspace(0, 1, 50)
        live = live_unit_masks(net, T, times)
        if bool(live[-1].any()):
            return 0
        generator = torch.Generator().manual_seed(self.cfg.train.seed * 1_000_003 + self.iteration)
        n = recycle_dead_units(net, [~m for m in live], self.optimizer, generator)
        self.recycled += n
        return n

    # ----- loop, checkpoints ----------------------------------------------------------------
    def save_checkpoint(self) -> Path:
        path = self.run_dir / CHECKPOINT
        tmp = path.with_name(f".{CHECKPOINT}.tmp{os.getpid()}")
        torch.save({"version": CHECKPOINT_VERSION, "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict() if self.optimizer else None,
                    "stage": self._stage, "iteration": self.iteration, "rng": self.rng.bit_generator.state,
                    "torch_rng": torch.get_rng_state(), "history": self.history, "seconds": self.seconds, "recycled": self.recycled,
                    "config": self.cfg.to_dict(), "controller": getattr(self.controller, "state", lambda: None)()}, tmp)
        os.replace(tmp, path)
        return path

    def try_resume(self) -> bool:
        path = self.run_dir / CHECKPOINT
        if not path.is_file():
            return False
        ckpt = torch.load(path, weights_only=False)
        if ckpt.get("version", 1) != CHECKPOINT_VERSION:
            raise ValueError(f"{path}: checkpoint version {ckpt.get('version', 1)} (an older D-Prism); this code reads "
                             f"{CHECKPOINT_VERSION}: delete it or use another work_dir")
        if (written := with_new_defaults(ckpt["config"])) != self.cfg.to_dict():
            changes = "; ".join(config_changes(written, self.cfg.to_dict()))
            raise ValueError(f"{path}: was written with another configuration ({changes}); to retrain, delete "
                             f"{self.run_dir} or pass another work_dir= (overwrite=true replaces results, not runs)")
        load_resizable(self.model, ckpt["model"])
        self.iteration, self.history, self.seconds = ckpt["iteration"], ckpt["history"], ckpt["seconds"]
        self.recycled = ckpt.get("recycled", 0)
        self.rng.bit_generator.state = ckpt["rng"]
        torch.set_rng_state(ckpt["torch_rng"])
        if ckpt.get("controller") is not None and hasattr(self.controller, "load_state"):
            self.controller.load_state(ckpt["controller"])
        if ckpt["optimizer"] is not None and ckpt["stage"] == self.stage():
            self.build_optimizer()
            self.optimizer.load_state_dict(ckpt["optimizer"])
        return True

    def run(self) -> dict:
        resumed = self.try_resume()
        start = time.perf_counter()
        seconds0 = self.seconds
        bar = tqdm(total=self.total, initial=self.iteration, desc="D-Prism", unit="it", disable=not self.progress,
                   leave=False, dynamic_ncols=True)
        while self.iteration < self.total:
            record = self.step()
            if self.iteration % self.cfg.train.log_every == 0 or self.iteration == self.total:
                record["K"] = self.model.prims.n_primitives
                self.history.append(record)
                bar.set_postfix(stage=record["stage"], loss=f"{record['total']:.4f}", K=record["K"])
            self.seconds = seconds0 + time.perf_counter() - start
            if self.iteration % self.cfg.train.ckpt_every == 0 or self.iteration == self.total:
                self.save_checkpoint()
            bar.update()
        bar.close()
        return {"iterations": self.iteration, "seconds": round(self.seconds, 2), "resumed": resumed,
                "seconds_per_iteration": round(self.seconds / max(self.iteration, 1), 4), "K_final": self.model.prims.n_primitives, "recycled_units": self.recycled}
