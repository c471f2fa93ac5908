"""The paper's D-Prism ablations, run through the benchmark CLI and tabulated beside the paper.

    python -m method.ablations [--data-dir data] [--only deform_off,clone_on,...] [--table-only]

Each variant is one `python -m dynprim_bench.evaluate method=dprism ...` run with a config
override, written to results/ablations/<variant>/dprism/<object>/; the reference rows ("deform on";
"clone off", as the cpu preset does not clone; tau_o = 0.7 on the pliers, which start at 25
primitives) are the main runs in results/dprism/<object>/ (run those first:
`python -m dynprim_bench.evaluate method=dprism object=all`). A finished variant run is reused only
when its configuration equals its reference's but for the variant's own setting; one trained with
another preset is retrained. The table goes to results/ablations.md.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from pathlib import Path

from dynprim_bench.io import write_text
from dynprim_bench.summary import config_differences, train_seconds
from .control import operation_counts

DEFORM_OBJECT, CLONE_OBJECT, MERGE_OBJECT = "rubiks_cube", "sunglasses", "pliers"
# name -> (object, Hydra overrides). Each variant scores only the metrics its comparison needs
# (LPIPS and EMD are the slow ones on a CPU); "n/a" in the table means not scored.
VARIANTS = {
    "deform_off": (DEFORM_OBJECT, ["method.model.deform=false", "metrics=[tracking,mesh]"]),
    "clone_on": (CLONE_OBJECT, ["method.control.clone=true", "metrics=[tracking,render]", "render.lpips=[]"]),
    "merge_tau_0.3": (MERGE_OBJECT, ["method.control.merge_tau=0.3", "metrics=[tracking]"]),
    "merge_tau_1.0": (MERGE_OBJECT, ["method.control.merge_tau=1.0", "metrics=[tracking]"]),
}
# Paper, Tab. "Ablation study for Motion Modeling" (rubiks_cube). Its delta columns are printed in
# the order 0.05, 0.10 but hold the main table's 0.10, 0.05 values; they are stored by meaning here.
PAPER_DEFORM = {
    "w/o deform": {"EPE": 0.177, "delta_0.05": 0.632, "delta_0.10": 0.692, "CD_d_1e-3": 3.642, "EMD_d": 0.168},
    "w/ deform": {"EPE": 0.063, "delta_0.05": 0.869, "delta_0.10": 0.877, "CD_d_1e-3": 3.237, "EMD_d": 0.114},
}
# Paper, Tab. "... Clone Operation" (D-NeRF jumpingjacks / mutant, PSNR).
PAPER_CLONE = {"w/o clone": {"jumpingjacks": 25.87, "mutant": 24.67}, "w/ clone": {"jumpingjacks": 29.07, "mutant": 26.52}}
COLUMNS = ["EPE", "delta_0.05", "delta_0.10", "CD_d_1e-3", "EMD_d", "PSNR", "SSIM"]
TRAILING = ["primitives (K init -> alive)", "cloned / merged away / pruned", "train s", "threads", "paper"]  # after the metrics


def stale_settings(name: str, record: dict, reference: dict | None) -> list[str]:
    """The settings in which a variant's run differs from its reference (the main run), other than
    the variant's own overrides, and the machine where both records name theirs: non-empty means
    the two were trained with different presets or on different CPUs."""
    if reference is None:
        return []
    own = {o.split("=", 1)[0].removeprefix("method.") for o in VARIANTS[name][1] if o.startswith("method.")}
    stale = [d for d in config_differences(record, reference) if d.split("=", 1)[0] not in own]
    # D-Prism's single-seed numbers move with the CPU (float order), so a variant pairs only with a
    # main run of the same machine; records written before they named it are taken as they are
    if record.get("machine") and reference.get("machine") and record["machine"] != reference["machine"]:
        stale.append(f"machine={record['machine']} ({reference['machine']})")
    return stale


def run_variant(name: str, data_dir: str, results_root: Path, results: Path, work: Path) -> None:
    obj, overrides = VARIANTS[name]
    path = results / name / "dprism" / obj / "metrics.json"
    if (record := _load(path)) is not None:
        stale = stale_settings(name, record, _load(results_root / "dprism" / obj / "metrics.json"))
        if not stale:
            print(f"[ablations] {name}: reusing {path}")
            return
        # The harness refuses a checkpoint trained with another configuration, so start afresh.
        print(f"[ablations] {name}: {path} was trained with {', '.join(stale)} (reference's in brackets); retraining")
        shutil.rmtree(work / name, ignore_errors=True)
    cmd = [sys.executable, "-m", "dynprim_bench.evaluate", "method=dprism", f"object={obj}", f"data_dir={data_dir}",
           f"results_dir={results / name}", f"work_dir={work / name}", "overwrite=true", *overrides]
    print("[ablations]", " ".join(cmd[1:]), flush=True)
    subprocess.run(cmd, check=True)


def _load(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _row(label: str, rec: dict | None, paper: dict | None = None) -> str:
    if rec is None:
        return f"| {label} | " + " | ".join(["not run"] * (len(COLUMNS) + len(TRAILING))) + " |"
    m, info = rec["metrics"], rec.get("method_info", {})
    cells = [f"{m[c]:.4g}" if m.get(c) is not None else "n/a" for c in COLUMNS]
    counts = f"{info.get('config', {}).get('model', {}).get('n_primitives', '?')} -> {info.get('n_primitives', '?')}"
    paper_cells = ", ".join(f"{k} {v}" for k, v in (paper or {}).items()) or "-"
    threads = (rec.get("threads") or {}).get("threads", "?")
    ops = _control_counts(info)
    ops = " / ".join(str(ops[k]) for k in ("cloned", "merged_away", "pruned")) if ops else "?"
    return (f"| {label} | " + " | ".join(cells)
            + f" | {counts} | {ops} | {train_seconds(rec) or rec['seconds']['fit']:.0f} | {threads} | {paper_cells} |")


def _control_counts(info: dict) -> dict | None:
    """The record's adaptive-control counts; for a record written before it held them, counted
    from its run folder's control_log.jsonl when that folder is on this machine."""
    if "control" in info:
        return info["control"]
    log = Path(info.get("run_dir", "")) / "control_log.jsonl"
    if not info.get("run_dir") or not log.is_file():
        return None
    return operation_counts([json.loads(line) for line in log.read_text().splitlines() if line.strip()])


def table(results_root: Path, results: Path) -> str:
    head = ("| variant | " + " | ".join(COLUMNS + TRAILING) + " |\n"
            "|---|" + "---|" * (len(COLUMNS) + len(TRAILING)))
    main = lambda obj: _load(results_root / "dprism" / obj / "metrics.json")  # noqa: E731
    abl = lambda name: _load(results / name / "dprism" / VARIANTS[name][0] / "metrics.json")  # noqa: E731
    ref = main(DEFORM_OBJECT) or {}
    train = ref.get("method_info", {}).get("config", {}).get("train", {})
    iters = sum(train.get(k, 0) for k in ("warmup_iters", "main_iters", "refine_iters")) or "?"
    out = ["# D-Prism ablations (preset=cpu)", "",
           f"Generated by `python -m method.ablations`; ours at the cpu preset ({train.get('resolution', '?')} px object "
           f"crops, {iters} iterations) on the paper's camera regime (hemisphere builds), the paper's at 800 px and "
           "125k iterations. Reference rows are the main runs in results/dprism/; each variant ran with its reference's "
           "thread count (D-Prism's numbers change with it). Train times depend on what else ran.", "",
           f"## Motion model: deformation network vs a learnable pose per primitive per frame ({DEFORM_OBJECT})", "",
           head, _row("w/ deform (main run)", main(DEFORM_OBJECT), PAPER_DEFORM["w/ deform"]),
           _row("w/o deform (`method.model.deform=false`)", abl("deform_off"), PAPER_DEFORM["w/o deform"]), "",
           f"## Cloning ({CLONE_OBJECT}; the paper shows it on D-NeRF humanoids, PSNR)", "",
           head, _row("w/ clone (`method.control.clone=true`)", abl("clone_on"), PAPER_CLONE["w/ clone"]),
           _row("w/o clone (main run; the cpu preset does not clone)", main(CLONE_OBJECT), PAPER_CLONE["w/o clone"]), "",
           f"## Merge threshold tau_o ({MERGE_OBJECT}; the paper shows this one qualitatively: tau_o = 1 leaves "
           "redundant primitives, 0.3 merges away real parts, 0.65-0.75 is its range)", "",
           head, _row("tau_o = 0.3", abl("merge_tau_0.3")), _row("tau_o = 0.7 (main run)", main(MERGE_OBJECT)),
           _row("tau_o = 1.0", abl("merge_tau_1.0")), ""]
    stale = {name: diff for name in VARIANTS if (rec := abl(name)) is not None
             and (diff := stale_settings(name, rec, main(VARIANTS[name][0])))}
    if stale:
        out += ["Not comparable with their main run: " + "; ".join(
            f"{name} was trained with {', '.join(diff)} (main run's in brackets)" for name, diff in stale.items())
            + ". Rerun `python -m method.ablations` to retrain them.", ""]
    return "\n".join(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data-dir", default="data")
    p.add_argument("--results", type=Path, default=Path("results"))
    p.add_argument("--work-dir", type=Path, default=Path("runs/ablations"))
    p.add_argument("--only", default=",".join(VARIANTS), help="comma-separated variants")
    p.add_argument("--table-only", action="store_true", help="only rewrite results/ablations.md")
    args = p.parse_args()
    names = [n for n in args.only.split(",") if n]
    unknown = set(names) - set(VARIANTS)
    if unknown:
        sys.exit(f"error: unknown ablation variant(s) {sorted(unknown)}; known: {sorted(VARIANTS)}")
    ablations = args.results / "ablations"
    if not args.table_only:
        for name in names:
            run_variant(name, args.data_dir, args.results, ablations, args.work_dir)
    write_text(table(args.results, ablations), args.results / "ablations.md")
    print(f"[ablations] -> {args.results / 'ablations.md'}")


if __name__ == "__main__":
    main()
