"""Adaptive control of the primitive set (D-Prism Sec. 3.2.3): clone, merge, prune.

A strategy in gsplat's sense (`gsplat/strategy/default.py`): it sees the model's parameters, the
optimizer and its own state, never the trainer. The trainer calls `observe()` after each
main-stage backward pass and `step()` every `train.control_every` main-stage iterations. Every
change goes through `remap()`, which rebuilds the primitive and Gaussian tensors from a row map
and edits the optimizer's state in place: the moments of kept rows follow them, new rows start at
zero, step counts are kept, and the optimizer object (with its parameter groups) stays the same.
Each operation is appended to `log_path` (the run's control_log.jsonl).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .config import ControlConfig
from .primitives import inside_outside, sphere_angles, superquadric_points
from .rotation import rotation_6d_to_matrix


class NoControl:
    def step(self, model, optimizer, iteration: int) -> bool:
        return False


def operation_counts(log: list[dict]) -> dict[str, int]:
    """From a control log: primitives cloned, merged away (a group of n loses n - 1) and pruned."""
    count = lambda op, size: sum(size(e["primitives"]) for e in log if e["op"] == op)  # noqa: E731
    return {"cloned": count("clone", len), "merged_away": count("merge", lambda gs: sum(len(g) - 1 for g in gs)),
            "pruned": count("prune", len)}


def sample_inside(e, s, n: int, gen: torch.Generator | None) -> torch.Tensor:
    """n points inside each primitive, local coordinates [K, n, 3] (surface points scaled by u^(1/3):
    superquadrics are star-shaped about their centre). gen None: torch's global generator."""
    dirs = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen), dim=-1)
    eta, omega = sphere_angles(dirs)
    return superquadric_points(eta, omega, e, s) * torch.rand(e.shape[0], n, 1, generator=gen) ** (1 / 3)


def overlap_matrix(T: torch.Tensor, R: torch.Tensor, e: torch.Tensor, s: torch.Tensor, n: int,
                   gen: torch.Generator) -> np.ndarray:
    """O[i, j] = share of points inside primitive i that are also inside j (O[i, i] = 0).
    T [K, 3], R [K, 3, 3] posed; e [K, 2]; s [K, 3]."""
    local = sample_inside(e, s, n, gen)  # [K, n, 3]
    world = torch.einsum("kij,knj->kni", R, local) + T[:, None]  # [K, n, 3]
    pts = world.reshape(-1, 3)
    in_j = torch.einsum("kji,kmj->kmi", R, pts[None] - T[:, None])  # [K, K n, 3] in j's frame
    inside = (inside_outside(in_j, e, s) <= 1).float().reshape(len(T), len(T), n)  # [j, i, n]
    O = inside.mean(-1).T.numpy()  # [i, j]
    np.fill_diagonal(O, 0.0)
    return O


def merge_groups(O: np.ndarray, tau: float) -> list[np.ndarray]:
    """Edges from each primitive to its most-overlapping neighbour when above tau; groups are the
    connected components with more than one member."""
    K = len(O)
    best = O.argmax(1)
    keep = O[np.arange(K), best] > tau
    graph = coo_matrix((np.ones(keep.sum()), (np.arange(K)[keep], best[keep])), shape=(K, K))
    n, labels = connected_components(graph, directed=False)
    return [np.nonzero(labels == g)[0] for g in range(n) if (labels == g).sum() > 1]


def volume_jump_prune(volumes: np.ndarray, jump: float) -> np.ndarray:
    """Boolean mask of primitives below the highest gap of more than `jump`x in the sorted volumes."""
    order = np.argsort(volumes)
    v = volumes[order]
    ratios = v[1:] / np.maximum(v[:-1], 1e-12)
    gaps = np.nonzero(ratios > jump)[0]
    out = np.zeros(len(volumes), bool)
    if len(gaps):
        out[order[: gaps[-1] + 1]] = True
    return out


class AdaptiveControl:
    def __init__(self, cfg: ControlConfig | None = None, scene_extent: float = 1.0, log_path: Path | None = None):
        """scene_extent: the largest side of the motion range (the clone rule's size reference)."""
        self.cfg = cfg or ControlConfig()
        self.scene_extent = float(scene_extent)
        self.log_path = None if log_path is None else Path(log_path)
        self.grad_accum = None
        self.grad_count = 0
        self.log: list[dict] = []

    def state(self) -> dict:
        return {"log": self.log}

    def load_state(self, state: dict) -> None:
        self.log = list(state.get("log", []))

    # ----- statistics -------------------------------------------------------------------
    def observe(self, centre_grad: torch.Tensor | None) -> None:
        """Accumulate per-Gaussian gradient magnitudes of the rendered centres."""
        if centre_grad is None:
            return
        g = centre_grad.detach().norm(dim=-1)
        if self.grad_accum is None or self.grad_accum.shape != g.shape:
            self.grad_accum, self.grad_count = torch.zeros_like(g), 0
        self.grad_accum += g
        self.grad_count += 1

    # ----- the three operations ------------------------------------------------------------
    def clone_candidates(self, model) -> list[int]:
        if self.grad_accum is None or self.grad_count == 0:
            return []
        mean = self.grad_accum / self.grad_count
        prim = model.gaussians.primitive
        high = torch.zeros(model.prims.n_primitives).index_add_(0, prim, (mean > self.cfg.tau_g).float())
        total = torch.zeros(model.prims.n_primitives).index_add_(0, prim, torch.ones_like(mean))
        return torch.nonzero(high / total.clamp_min(1) > self.cfg.tau_p).flatten().tolist()

    def step(self, model, optimizer, iteration: int) -> bool:
        """One control step; True when the primitive set changed."""
        cfg = self.cfg
        changed, fresh = False, range(0)
        with torch.no_grad():
            if cfg.clone:
                cands = self.clone_candidates(model)[: max(cfg.max_primitives - model.prims.n_primitives, 0)]
                if cands:
                    shrink = [bool(model.prims.scale[k].max() > cfg.clone_max_scale * self.scene_extent) for k in cands]
                    self.clone(model, optimizer, cands, shrink, iteration)
                    fresh = range(model.prims.n_primitives - len(cands), model.prims.n_primitives)
                    self._record(model, iteration, "clone", cands, shrunk=[k for k, s in zip(cands, shrink) if s])
                    changed = True
            if cfg.merge and model.prims.n_primitives > 1:
                merged = self.merge(model, optimizer, iteration, fresh)
                if merged:
                    self._record(model, iteration, "merge", merged)
                    changed = True
            if cfg.prune and model.prims.n_primitives > 1:
                pruned = self.prune(model, optimizer, iteration)
                if pruned:
                    self._record(model, iteration, "prune", pruned)
                    changed = True
        self.grad_accum, self.grad_count = None, 0
        return changed

    @torch.no_grad()
    def clone(self, model, optimizer, prims: list[int], shrink: list[bool], iteration: int = 0) -> None:
        K = model.prims.n_primitives
        remap(model, optimizer, list(range(K)) + list(prims), fresh=[False] * K + [True] * len(prims), seed=iteration)
        for j, (k, s) in enumerate(zip(prims, shrink)):
            if s:  # halve the largest axis of both the original and its clone
                for row in (k, K + j):
                    axis = int(model.prims.log_scale[row].argmax())
                    model.prims.log_scale.data[row, axis] -= np.log(2.0)  # halves the world scale too

    @torch.no_grad()
    def merge(self, model, optimizer, iteration: int = 0, fresh: range = range(0)) -> list[list[int]]:
        """`fresh`: primitives cloned at this step; they take no part until the next control step
        (a clone sits on its source, so it would otherwise merge straight back)."""
        cfg = self.cfg
        gen = torch.Generator().manual_seed(iteration)
        times = np.linspace(0, 1, max(2, cfg.overlap_times))
        e, s = model.prims.e, model.prims.scale
        O = np.mean([overlap_matrix(p.T, rotation_6d_to_matrix(p.rot6d), e, s, cfg.overlap_points, gen)
                     for p in (model.pose(float(t)) for t in times)], axis=0)
        O[list(fresh)], O[:, list(fresh)] = 0.0, 0.0
        groups = merge_groups(O, cfg.merge_tau)
        if not groups:
            return []
        vol = model.prims.volume().numpy()
        drop, new_T = set(), {}
        t_ref = 0.0
        posed = model.pose(t_ref)
        for g in groups:
            largest = int(g[np.argmax(vol[g])])
            members = [int(k) for k in g if k == largest or (vol[k] >= cfg.merge_drop_volume * vol[largest]
                       and O[k, [m for m in g if m != k]].max() <= cfg.merge_drop_overlap)]
            drop.update(int(k) for k in g if k != largest)
            w = torch.tensor(vol[members] / vol[members].sum(), dtype=torch.float32)
            T_obs = (w[:, None] * posed.T[members]).sum(0)
            # back to canonical space with the inverse network (observation -> canonical)
            back = model.inverse_offset(T_obs[None], t_ref)[0] if model.cfg.deform else posed.dT[largest]
            new_T[largest] = T_obs - back
        keep = [k for k in range(model.prims.n_primitives) if k not in drop]
        for k, T in new_T.items():
            model.prims.T.data[k] = T
        remap(model, optimizer, keep, fresh=[False] * len(keep), seed=iteration)
        return [[int(k) for k in g] for g in groups]

    @torch.no_grad()
    def prune(self, model, optimizer, iteration: int = 0) -> list[int]:
        cfg = self.cfg
        low = (model.prims.opacity < cfg.prune_opacity).numpy()
        low |= volume_jump_prune(model.prims.volume().numpy(), cfg.prune_volume_jump)
        if low.all():  # never remove everything: keep the most opaque
            low[int(model.prims.opacity.argmax())] = False
        removed = np.nonzero(low)[0].tolist()
        if removed:
            remap(model, optimizer, [k for k in range(model.prims.n_primitives) if not low[k]],
                  fresh=[False] * int((~low).sum()), seed=iteration)
        return removed

    def _record(self, model, iteration: int, op: str, prims, **extra) -> None:
        entry = {"iteration": iteration, "op": op, "primitives": prims, "K_after": model.prims.n_primitives, **extra}
        self.log.append(entry)
        if self.log_path is not None:
            with open(self.log_path, "a") as f:
                f.write(json.dumps(entry) + "\n")


# ----- model surgery --------------------------------------------------------------------------

PRIMITIVE_PARAMS = ("T", "log_scale", "rot6d", "e_raw", "opacity_raw")
GAUSSIAN_PARAMS = ("bary_logits", "sh", "log_scale_offset", "quat_offset")
PER_FRAME_PARAMS = ("frame_dT", "frame_dR")  # [n_frames, K, ...] (deform=false): primitive rows on dim 1


def _take(t: torch.Tensor, rows: torch.Tensor, fill: torch.Tensor | None = None, dim: int = 0) -> torch.Tensor:
    """t's rows (along `dim`) with rows == -1 filled by `fill` (zeros by default)."""
    out = t.index_select(dim, rows.clamp_min(0)).clone()
    new = rows < 0
    if new.any():
        idx = torch.nonzero(new).flatten()
        out.index_copy_(dim, idx, torch.zeros_like(out.index_select(dim, idx)) if fill is None else fill.index_select(dim, idx))
    return out


def _resize_param(optimizer, param: torch.nn.Parameter, data: torch.Tensor, rows: torch.Tensor, dim: int = 0) -> None:
    """param.data = data, and the optimizer's moments of `param` taken by the same rows (new rows
    zero); the step count and the Parameter object (so the optimizer's groups) stay the same.
    gsplat's `_update_param_with_optimizer`, for parameters edited in place."""
    param.data = data
    state = optimizer.state.get(param) if optimizer is not None else None
    if not state:
        return
    for key in ("exp_avg", "exp_avg_sq"):
        if key in state:
            state[key] = _take(state[key], rows, dim=dim)


def remap(model, optimizer, source: list[int], fresh: list[bool], seed: int = 0) -> None:
    """New primitive j copies old primitive source[j]. Its Gaussians are the old ones of source[j],
    or, where fresh[j], newly sampled ones (colours copied from the source's). Adam moments follow
    the rows they belong to; new rows start at zero. `seed` seeds the new Gaussians' sampling."""
    p, g = model.prims, model.gaussians
    src = torch.tensor(source, dtype=torch.long)
    prim_rows = torch.tensor([k if not f else -1 for k, f in zip(source, fresh)], dtype=torch.long)
    # Gaussians of the new set, as rows into the old set (-1 = newly sampled)
    rng = np.random.default_rng(seed + 7919 * len(source))
    n_per = model.cfg.n_gs
    rows, new_prim, faces, bary, sh_src = [], [], [], [], []
    old_prim = g.primitive
    for j, (k, f) in enumerate(zip(source, fresh)):
        idx = torch.nonzero(old_prim == k).flatten()
        if f:
            pick = idx[torch.tensor(rng.integers(0, len(idx), n_per))]
            rows.append(torch.full((n_per,), -1, dtype=torch.long))
            faces.append(torch.tensor(rng.integers(0, p.faces.shape[0], n_per)))
            bary.append(torch.tensor(np.log(rng.dirichlet(np.ones(3), n_per)), dtype=torch.float32))
            sh_src.append(pick)
        else:
            rows.append(idx)
            faces.append(g.face[idx])
            bary.append(g.bary_logits.data[idx])
            sh_src.append(idx)
        new_prim.append(torch.full((len(rows[-1]),), j, dtype=torch.long))
    g_rows = torch.cat(rows)
    with torch.no_grad():
        for name in PRIMITIVE_PARAMS:
            param = getattr(p, name)
            _resize_param(optimizer, param, param.data[src].clone(), prim_rows)
        sh_fill = g.sh.data[torch.cat(sh_src)].clone()
        g.face = torch.cat(faces)
        g.primitive = torch.cat(new_prim)
        _resize_param(optimizer, g.bary_logits, torch.cat(bary), g_rows)
        _resize_param(optimizer, g.sh, sh_fill, g_rows)
        _resize_param(optimizer, g.log_scale_offset, _take(g.log_scale_offset.data, g_rows), g_rows)
        quat_fill = torch.tensor([[1.0, 0, 0, 0]]).repeat(len(g_rows), 1)
        _resize_param(optimizer, g.quat_offset, _take(g.quat_offset.data, g_rows, quat_fill), g_rows)
        g.neighbours = _neighbours(g, p, model.cfg.gs_neighbours == "shape")
        if not model.cfg.deform:
            for name in PER_FRAME_PARAMS:
                param = getattr(model, name)
                _resize_param(optimizer, param, param.data[:, src].clone(), prim_rows, dim=1)
    model.cfg.n_primitives = p.n_primitives


def _neighbours(g, p, on_shape: bool) -> torch.Tensor:
    """Three nearest fixed centres on the same primitive, global indices: on the current shapes,
    or on the unit icosphere."""
    return g.neighbours_on(p.local_vertices().detach(), p.faces) if on_shape else g.sphere_neighbours(p.ico_vertices, p.faces)
