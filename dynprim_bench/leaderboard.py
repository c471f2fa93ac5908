"""Rebuild the leaderboard from the result files (it is never edited by hand).

    python -m dynprim_bench.leaderboard [results_dir=results] [paper=true]

Writes <results_dir>/leaderboard.csv (tidy: one row per source x method x object x metric) and
<results_dir>/leaderboard.md (one table per metric group), with the paper's reference rows
(source=paper) beside ours (source=dynprim-bench).
"""
from __future__ import annotations

import json
import sys
from importlib import resources
from pathlib import Path

import pandas as pd
from omegaconf import OmegaConf

from .io import write_csv, write_text
from .metrics import METRIC_INFO

COLUMNS = ["source", "method", "object", "metric", "value", "higher_is_better"]
GROUPS = {"Tracking": ["EPE", "delta_0.05", "delta_0.10"], "Mesh": ["CD_d_1e-3", "EMD_d"],
          "Rendering": ["PSNR", "SSIM", "LPIPS_alex", "LPIPS_vgg"]}


def paper_rows() -> pd.DataFrame:
    with resources.files("dynprim_bench.data").joinpath("paper_tables.csv").open() as f:
        table = pd.read_csv(f)
    table = table.assign(source="paper", method=table["method"])
    return table[["source", "method", "object", "metric", "value"]]


def result_rows(results_dir: Path) -> pd.DataFrame:
    rows = []
    for path in sorted(Path(results_dir).glob("*/*/metrics.json")):
        record = json.loads(path.read_text())
        for metric, value in record["metrics"].items():
            if value is not None:
                rows.append({"source": "dynprim-bench", "method": record["method"], "object": record["object"],
                             "metric": metric, "value": float(value)})
    return pd.DataFrame(rows, columns=["source", "method", "object", "metric", "value"])


def build_leaderboard(results_dir: Path, include_paper: bool = True) -> pd.DataFrame:
    frames = [result_rows(results_dir)] + ([paper_rows()] if include_paper else [])
    table = pd.concat([f for f in frames if len(f)], ignore_index=True) if any(len(f) for f in frames) else pd.DataFrame(columns=COLUMNS[:-1])
    table["higher_is_better"] = table["metric"].map(lambda m: METRIC_INFO.get(m, {}).get("higher_is_better"))
    return table.sort_values(["metric", "object", "source", "method"], kind="stable")[COLUMNS].reset_index(drop=True)


def markdown(table: pd.DataFrame) -> str:
    out = ["# Leaderboard", "", "Built by `python -m dynprim_bench.leaderboard` from the result files; "
           "`paper` rows are the D-Prism paper's numbers (its data, not ours).", ""]
    for group, metrics in GROUPS.items():
        sub = table[table["metric"].isin(metrics)]
        if sub.empty:
            continue
        out += [f"## {group}", ""]
        for metric in metrics:
            m = sub[sub["metric"] == metric]
            if m.empty:
                continue
            arrow = "higher is better" if METRIC_INFO[metric]["higher_is_better"] else "lower is better"
            pivot = m.pivot_table(index=["source", "method"], columns="object", values="value", aggfunc="first")
            pivot = pivot.reindex(columns=[o for o in ("rubiks_cube", "treasure_box", "door", "pliers", "folding_chair", "sunglasses") if o in pivot.columns]
                                  + [o for o in pivot.columns if o not in ("rubiks_cube", "treasure_box", "door", "pliers", "folding_chair", "sunglasses")])
            flat = pivot.reset_index()
            flat = flat.astype(object).where(flat.notna(), None)  # tabulate shows None as missingval
            out += [f"### {metric} ({arrow})", "", flat.to_markdown(index=False, floatfmt=".4g", missingval="–"), ""]
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    cfg = OmegaConf.merge(OmegaConf.create({"results_dir": "results", "paper": True}),
                          OmegaConf.from_dotlist(list(sys.argv[1:] if argv is None else argv)))
    results_dir = Path(cfg.results_dir)
    if not results_dir.is_dir():
        print(f"error: {results_dir}: no results folder (run python -m dynprim_bench.evaluate first)", file=sys.stderr)
        return 2
    table = build_leaderboard(results_dir, bool(cfg.paper))
    csv_path = write_csv(table, results_dir / "leaderboard.csv")
    write_text(markdown(table), results_dir / "leaderboard.md")
    ours = table[table["source"] != "paper"]
    print(f"{len(ours)} rows from {ours.groupby(['method', 'object']).ngroups} result files"
          f" + {len(table) - len(ours)} paper rows -> {csv_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
