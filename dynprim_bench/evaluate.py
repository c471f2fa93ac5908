"""Score a method on sequences of the Dynamic Primitive Dataset.

    python -m dynprim_bench.evaluate method=rigid object=door
    python -m dynprim_bench.evaluate method=dprism object=all metrics=[tracking,mesh]
    python -m dynprim_bench.evaluate method=rigid object=door camera_path=orbit   # data/door-orbit
    python -m dynprim_bench.evaluate -m method=static,rigid object=door,pliers   # multirun, one job at a time

Writes results/<method>/<sequence>/{metrics.json, per_frame.csv, per_frame.png}, <sequence> being
the folder name (`door`, `door-orbit`). A result made from another dataset (meta.json fingerprint)
is not overwritten unless overwrite=true.
"""
from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

import hydra
import numpy as np
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf

from . import __version__, plan_view
from .adapters import available_methods, make_method, method_class
from .errors import BenchmarkError
from .harness import MESH_VARIANTS, MeshConfig, RenderConfig, TrackingConfig, check_mesh_variant, evaluate
from .io import publish_folder, recover_result_folder, save_figure, staging_folder, write_csv, write_json
from .names import DEFAULT_REGIME, METRIC_GROUPS, OBJECTS, REGIMES, SCHEMA_VERSION, sequence_name, suggest
from .sequence import dataset_fingerprint, load_sequence
from .threads import configure_threads, describe


@dataclass
class EvaluateConfig:
    defaults: list = field(default_factory=lambda: [
        {"method": "oracle"}, "_self_",
        {"override hydra/launcher": "joblib"},
        {"override hydra/job_logging": "disabled"}, {"override hydra/hydra_logging": "disabled"}])
    method: Any = MISSING  # chosen from the method group: method=<name> [method.<option>=...]
    object: str = "door"  # an object name, a folder name under data_dir, or "all"
    camera_path: str = DEFAULT_REGIME  # the regime an object name resolves to: hemisphere | orbit | all
    data_dir: str = "data"
    results_dir: str = "results"
    work_dir: str = "runs"  # methods keep checkpoints / caches in <work_dir>/<method>/<object>
    metrics: list = field(default_factory=lambda: ["tracking", "mesh", "render"])
    seed: int = 0  # the sampling seed of every metric (and the method's, unless it sets its own)
    overwrite: bool = False  # replace a result that was scored on a different dataset
    threads: Optional[int] = None  # torch / OpenMP threads (default: $OMP_NUM_THREADS, else the available cores)
    progress: bool = True
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    mesh: MeshConfig = field(default_factory=MeshConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    hydra: Any = field(default_factory=lambda: {
        "run": {"dir": "."}, "output_subdir": None,
        "sweep": {"dir": "outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}", "subdir": "${hydra.job.num}"},
        # one multirun job at a time: each takes every core (threads), so parallel jobs would
        # oversubscribe them; hydra.launcher.n_jobs=2 threads=1 runs two single-threaded jobs
        "launcher": {"n_jobs": 1}})


def _register_configs(chosen: set[str]) -> None:
    """Store the evaluate config and one `method` group option per method. Only the chosen
    methods' classes are imported (for their option defaults); the others get a name-only node,
    so `method=static` imports no model code."""
    cs = ConfigStore.instance()
    cs.store(name="evaluate", node=EvaluateConfig)
    for name in available_methods():
        defaults = {}
        if name in chosen:
            try:
                defaults = dict(getattr(method_class(name), "default_options", {}))
            except BenchmarkError:
                pass
        # seed: None = the evaluate seed (`seed=`); `method.seed=` gives the method its own
        cs.store(group="method", name=name, node={"name": name, "seed": None, **defaults})


def _methods_in_argv(argv: list[str]) -> set[str]:
    """The method names on the command line (the config's default, oracle, when none); unknown
    names raise UnknownMethodError with suggestions."""
    known = set(available_methods())
    chosen = set()
    for arg in argv:
        if arg.startswith("method="):
            for name in arg.split("=", 1)[1].split(","):
                if name not in known:
                    make_method(name)  # raises UnknownMethodError with suggestions
                chosen.add(name)
    return chosen or {"oracle"}


def _option_tree(chosen: set[str]) -> dict:
    """Every key a user may override, as nested dicts (None = a leaf)."""
    def tree(obj):
        if dataclasses.is_dataclass(obj):
            return {f.name: tree(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        if isinstance(obj, dict):
            return {k: tree(v) for k, v in obj.items()}
        return None

    top = tree(EvaluateConfig())
    top.pop("defaults")
    top["hydra"] = "*"
    methods = {}
    for name in chosen:
        try:
            methods.update(tree(dict(getattr(method_class(name), "default_options", {}))) or {})
        except BenchmarkError:
            return {**top, "method": "*"}
    top["method"] = {"name": None, "seed": None, **methods}
    return top


def check_overrides(argv: list[str], chosen: set[str]) -> None:
    """Refuse an override whose key does not exist (a typo) with the close name, before Hydra
    would answer it with a traceback. `+key=` (Hydra's explicit add) and flags pass through."""
    tree = _option_tree(chosen)
    for arg in argv:
        if arg.startswith(("-", "+", "~")) or "=" not in arg:
            continue
        key = arg.split("=", 1)[0]
        node, path = tree, []
        for part in key.split("."):
            if node == "*" or node is None and path:
                break
            if not isinstance(node, dict) or part not in node:
                where = ".".join(path) or "evaluate"
                known = list(node) if isinstance(node, dict) else []
                raise BenchmarkError(f"unknown option {key!r}{suggest(part, known)} ({where} takes: {', '.join(sorted(known))})")
            node, path = node[part], path + [part]


def validate_config(cfg) -> None:
    """Values a user types, checked before any method is fitted: one named error each."""
    from .metrics.geometry import EMD_SOLVERS
    from .metrics.lpips import BACKBONES

    check_metric_groups(cfg.metrics)
    choices = {"mesh.variant": (cfg.mesh.variant, MESH_VARIANTS),
               "mesh.emd_solver": (cfg.mesh.emd_solver, ("auto",) + EMD_SOLVERS),
               "render.split": (cfg.render.split, ("test", "val", "train"))}
    choices.update({"render.lpips": (b, BACKBONES) for b in cfg.render.lpips})
    for key, (value, allowed) in choices.items():
        if value not in allowed:
            raise BenchmarkError(f"unknown {key} {value!r}{suggest(value, allowed)} ({', '.join(allowed)})")
    if "mesh" in cfg.metrics:
        check_mesh_variant(cfg.mesh.variant)  # raycast without open3d: say so before anything is fitted
    positive = {"tracking.n_points": cfg.tracking.n_points, "mesh.cd_samples": cfg.mesh.cd_samples,
                "mesh.emd_stride": cfg.mesh.emd_stride}
    if cfg.mesh.emd_samples is not None:
        positive["mesh.emd_samples"] = cfg.mesh.emd_samples
    if cfg.threads is not None:
        positive["threads"] = cfg.threads
    for key, value in positive.items():
        if not isinstance(value, int) or value < 1:
            raise BenchmarkError(f"{key} must be a positive integer, got {value!r}")
    if not isinstance(cfg.tracking.canonical_index, int) or cfg.tracking.canonical_index < 0:
        raise BenchmarkError(f"tracking.canonical_index must be a frame index >= 0, got {cfg.tracking.canonical_index!r}")


def versions() -> dict:
    import scipy
    import trimesh

    out = {"dynprim_bench": __version__, "python": platform.python_version(), "numpy": np.__version__,
           "scipy": scipy.__version__, "trimesh": trimesh.__version__}
    if "torch" in sys.modules:  # recorded when the run used it; not imported for this
        out["torch"] = sys.modules["torch"].__version__
    return out


def machine() -> dict:
    """The CPU a record was made on: D-Prism's numbers move with it (float order; AVX-512 or not),
    so only records of one CPU compare run to run."""
    info = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    fields = dict(line.split(":", 1) for line in text.splitlines()[:40] if ":" in line)
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    info["cpu"] = fields.get("model name", info["cpu"])
    info["avx512"] = "avx512f" in fields.get("flags", "").split()
    return info


def resolve_sequences(data_dir: Path, obj: str, camera_path: str = DEFAULT_REGIME) -> list[str]:
    """Sequence folder names under data_dir: an object name in the chosen regime(s) (`door`,
    `door-orbit`), "all" objects, or any folder name as given (`door-orbit`, `partnet_10211`)."""
    if camera_path not in REGIMES + ("all",):
        raise BenchmarkError(f"unknown camera_path {camera_path!r}{suggest(camera_path, REGIMES)} "
                             f"(one of {', '.join(REGIMES)}, or all)")
    regimes = REGIMES if camera_path == "all" else (camera_path,)
    if obj == "all":
        found = [sequence_name(o, r) for r in regimes for o in OBJECTS if (data_dir / sequence_name(o, r)).is_dir()]
        if not found:
            raise BenchmarkError(f"{data_dir}: holds none of {', '.join(OBJECTS)} in camera_path={camera_path} "
                                 "(build them with python -m generators.build --object all --camera-path ...)")
        return found
    if obj in OBJECTS:
        names = [sequence_name(obj, r) for r in regimes]
        if camera_path == "all":
            names = [n for n in names if (data_dir / n).is_dir()] or names[:1]
        return names
    if not (data_dir / obj).is_dir():
        raise BenchmarkError(f"{data_dir / obj}: no such sequence folder (objects: {', '.join(OBJECTS)}"
                             f"{suggest(obj, OBJECTS)}; build it with python -m generators.build)")
    return [obj]


def check_overwrite(path: Path, fingerprint: str, overwrite: bool) -> None:
    """Refuse to replace a result scored on a different dataset (unless overwrite)."""
    if overwrite or not path.is_file():
        return
    try:
        old = json.loads(path.read_text()).get("sequence", {}).get("fingerprint")
    except (json.JSONDecodeError, AttributeError):
        old = None
    if old != fingerprint:
        raise BenchmarkError(f"{path}: holds a result scored on another dataset (fingerprint {old}, this one "
                             f"{fingerprint}); pass overwrite=true to replace it or results_dir=... to keep both")


def check_metric_groups(metrics) -> list[str]:
    groups = list(metrics)
    for g in groups:
        if g not in METRIC_GROUPS:
            raise BenchmarkError(f"unknown metric group {g!r}{suggest(g, METRIC_GROUPS)} "
                                 f"(metrics=[{','.join(METRIC_GROUPS)}])")
    return groups


def peak_rss_gib() -> float:
    """Peak resident memory of this process so far (fitting included; joblib workers not)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20  # Linux: KiB


def run_one(cfg, method_name: str, obj: str, threads_info: dict | None = None) -> dict:
    seq = load_sequence(Path(cfg.data_dir) / obj)
    if seq.has_gt and cfg.tracking.canonical_index >= len(seq.times):
        raise BenchmarkError(f"tracking.canonical_index={cfg.tracking.canonical_index}: {seq.root} has "
                             f"{len(seq.times)} frames (0-{len(seq.times) - 1})")
    fingerprint = dataset_fingerprint(seq.root)
    out = Path(cfg.results_dir) / method_name / obj
    for note in recover_result_folder(out):
        print(f"note: {note}")
    check_overwrite(out / "metrics.json", fingerprint, bool(cfg.overwrite))
    options = {k: v for k, v in OmegaConf.to_container(cfg.method, resolve=True).items() if k != "name"}
    if options.get("seed") is None:
        options["seed"] = cfg.seed
    if "progress" in options:
        options["progress"] = bool(options["progress"]) and bool(cfg.progress)
    method = make_method(method_name, **options)
    work = Path(cfg.work_dir) / method_name / obj
    start = time.perf_counter()
    method.fit(seq, work)
    fit_seconds = time.perf_counter() - start
    tracking_cfg = TrackingConfig(**{**OmegaConf.to_container(cfg.tracking), "seed": cfg.seed})
    mesh_cfg = MeshConfig(**{**OmegaConf.to_container(cfg.mesh), "seed": cfg.seed})
    result = evaluate(seq, method, list(cfg.metrics), tracking_cfg, mesh_cfg,
                      RenderConfig(**OmegaConf.to_container(cfg.render)), progress=cfg.progress)
    record = {
        "schema_version": SCHEMA_VERSION, "method": method_name, "object": seq.name, "camera_path": seq.regime,
        "metrics": result.metrics, "not_applicable": result.not_applicable, **result.extra,
        "config": {"method": options, "metrics": list(cfg.metrics), "seed": cfg.seed,
                   "tracking": asdict(tracking_cfg), "mesh": asdict(mesh_cfg),
                   "render": OmegaConf.to_container(cfg.render)},
        "sequence": {"root": str(seq.root), "name": obj, "fingerprint": fingerprint, "frames": len(seq.times),
                     "seed": seq.meta.get("seed"), "generator_version": seq.meta.get("generator_version"),
                     "camera_path": seq.regime, "emf": seq.emf},
        "method_info": method.info(), "versions": versions(),
        "seconds": {"fit": round(fit_seconds, 3), **result.seconds},
        "peak_rss_gib": round(peak_rss_gib(), 3), "threads": threads_info, "machine": machine(),
    }
    staging = staging_folder(out)  # every file first, then the folder in place of the old one
    try:
        _write_result(staging, record, result, seq, f"{method_name} on {obj}")
        publish_folder(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return record


def _write_result(folder: Path, record: dict, result, seq, title: str) -> None:
    write_json(record, folder / "metrics.json", nan_as_null=True)
    if result.per_frame:
        import pandas as pd

        table = pd.DataFrame({"frame": np.arange(len(seq.times)), "time": seq.times, **result.per_frame})
        write_csv(table, folder / "per_frame.csv")
        _plot_per_frame(table, title, folder / "per_frame.png")
    if result.point_errors is not None:
        from .io import atomic_write

        atomic_write(folder / "per_point_errors.npz", lambda p: np.savez_compressed(open(p, "wb"), **result.point_errors))
    if result.meshes is not None and result.metrics.get("CD_d_1e-3") is not None:
        _plan_view(seq, *result.meshes, title, folder / "plan_view.png")


def _plan_view(seq, verts: np.ndarray, faces: np.ndarray, title: str, path: Path) -> None:
    """GT vs the scored meshes at a few frames, seen along the main rotation axis."""
    import trimesh

    frames = plan_view.default_frames(seq)
    plan_view.plan_view(seq, {f: trimesh.Trimesh(verts[f], faces, process=False) for f in frames}, path, title=title)


def _plot_per_frame(table, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [c for c in ("EPE", "CD_d_1e-3", "EMD_d") if c in table]
    fig, axes = plt.subplots(len(cols), 1, figsize=(7, 2.2 * len(cols)), sharex=True, squeeze=False)
    for ax, col in zip(axes[:, 0], cols):
        valid = table[col].notna()
        ax.plot(table["time"][valid], table[col][valid], lw=1.2)
        ax.set_ylabel(col)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time")
    axes[0, 0].set_title(title)
    save_figure(fig, path)
    plt.close(fig)


def _summary(record: dict) -> str:
    parts = [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}=n/a" for k, v in sorted(record["metrics"].items())]
    return f"{record['method']} / {record['object']}: " + " ".join(parts)


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


@hydra.main(version_base=None, config_name="evaluate")
def _main(cfg) -> None:
    method_name = cfg.method.name
    try:
        validate_config(cfg)
        objects = resolve_sequences(Path(cfg.data_dir), cfg.object, cfg.camera_path)
        threads_info = configure_threads(cfg.threads)
        print(describe(threads_info))
        for obj in objects:
            record = run_one(cfg, method_name, obj, threads_info)
            print(_summary(record))
            print(f"  -> {Path(cfg.results_dir) / method_name / obj / 'metrics.json'}")
    except BenchmarkError as exc:
        fail(str(exc))


def main() -> None:
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before anything imports torch (see threads.py)
    try:
        chosen = _methods_in_argv(sys.argv[1:])
        check_overrides(sys.argv[1:], chosen)
    except BenchmarkError as exc:
        fail(str(exc))
    _register_configs(chosen)
    _main()


if __name__ == "__main__":
    main()
