"""Rebuild the leaderboard from the result files (it is never edited by hand).

    python -m dynprim_bench.leaderboard [results_dir=results] [paper=true] [data_dir=data]

Writes <results_dir>/leaderboard.csv (tidy: one row per source x method x object x camera path x
metric, with the sequence's effective multi-view factors omega / Omega and its dataset
fingerprint) and <results_dir>/leaderboard.md (per camera regime: the multi-view factors, then one
table per metric), with the paper's reference rows (source=paper; the paper's own data, shown
beside the hemisphere regime) beside ours (source=dynprim-bench).

Results of one (object, camera path) must come from one dataset build: with `data_dir=` only
results whose fingerprint matches that folder's meta.json are read; without it, a mix is an error.
"""
from __future__ import annotations

import json
import math
import sys
from importlib import resources
from pathlib import Path

import pandas as pd
from omegaconf import OmegaConf

from .cli import read_options
from .errors import BenchmarkError
from .io import write_csv, write_text
from .names import DEFAULT_REGIME, METRIC_GROUPS, METRIC_INFO, OBJECTS, REGIMES, suggest
from .sequence import dataset_fingerprint

COLUMNS = ["source", "method", "object", "camera_path", "metric", "value", "higher_is_better",
           "omega_deg_per_frame", "Omega", "dataset", "note"]
PAPER_REGIME = DEFAULT_REGIME  # the regime the paper's rows are shown beside


def paper_rows() -> pd.DataFrame:
    with resources.files("dynprim_bench.data").joinpath("paper_tables.csv").open() as f:
        table = pd.read_csv(f)
    table = table.assign(source="paper", camera_path=None, dataset="paper")
    return table[["source", "method", "object", "camera_path", "metric", "value", "dataset"]]


def load_records(results_dir: Path, data_dir: Path | None = None) -> tuple[list[dict], list[str]]:
    """The metrics.json records under results_dir/<method>/<sequence>/, and a note per record left
    out because its dataset fingerprint does not match data_dir's build."""
    records, dropped = [], []
    for path in sorted(Path(results_dir).glob("*/*/metrics.json")):
        if path.parent.name.startswith("."):  # a result folder being written (evaluate's staging)
            continue
        try:
            record = json.loads(path.read_text())
            record["metrics"], record["method"], record["object"]
        except json.JSONDecodeError as exc:
            raise BenchmarkError(f"{path}: not valid JSON ({exc}); rerun that evaluation or delete the file") from None
        except (KeyError, TypeError):
            raise BenchmarkError(f"{path}: not a metrics.json written by dynprim_bench.evaluate "
                                 "(needs method, object and metrics)") from None
        check_metrics(path, record["metrics"])
        record["_path"] = str(path)
        seq = record.get("sequence", {})
        if data_dir is not None:
            folder = Path(data_dir) / seq.get("name", path.parent.name)
            have = dataset_fingerprint(folder) if folder.is_dir() else None
            if have != seq.get("fingerprint"):
                dropped.append(f"{path}: scored on dataset {seq.get('fingerprint')}, {folder} is {have}")
                continue
        records.append(record)
    return records, dropped


def check_metrics(path: Path, metrics) -> None:
    """A record's metrics: known names, each a finite number or null (what the method could not
    answer). json.loads reads the literals NaN and Infinity as floats; neither is a score."""
    if not isinstance(metrics, dict):
        raise BenchmarkError(f"{path}: metrics must be an object of name: value")
    for name, value in metrics.items():
        if name not in METRIC_INFO:
            raise BenchmarkError(f"{path}: unknown metric {name!r}{suggest(name, METRIC_INFO)} "
                                 f"(known: {', '.join(METRIC_INFO)})")
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value)):
            raise BenchmarkError(f"{path}: metric {name} is {value!r}, not a finite number or null; "
                                 "rerun that evaluation or delete the file")


def check_one_dataset(records: list[dict]) -> None:
    """Raise when one (object, camera path) mixes results from different dataset builds."""
    seen: dict[tuple, dict] = {}
    for r in records:
        key = (r["object"], r.get("camera_path", "orbit"))
        fp = r.get("sequence", {}).get("fingerprint")
        seen.setdefault(key, {}).setdefault(fp, []).append(r["_path"])
    for (obj, regime), fps in seen.items():
        if len(fps) > 1:
            listing = "; ".join(f"{fp}: {', '.join(paths)}" for fp, paths in fps.items())
            raise BenchmarkError(f"{obj} ({regime}): results from {len(fps)} different datasets ({listing}); "
                                 "rescore them on one build or pass data_dir=... to keep only that build's")


def result_rows(records: list[dict]) -> pd.DataFrame:
    """One row per scored metric; a metric the method could not answer is a row with an empty value
    and its not_applicable reason in `note` (so "rigid has no joints" is visible, not missing)."""
    rows = []
    for record in records:
        emf = record.get("sequence", {}).get("emf") or {}
        reasons = record.get("not_applicable") or {}
        for metric, value in record["metrics"].items():
            if value is None and metric not in reasons:
                continue
            rows.append({"source": "dynprim-bench", "method": record["method"], "object": record["object"],
                         "camera_path": record.get("camera_path", "orbit"), "metric": metric,
                         "value": float("nan") if value is None else float(value),
                         "omega_deg_per_frame": emf.get("omega_deg_per_frame"), "Omega": emf.get("Omega"),
                         "dataset": record.get("sequence", {}).get("fingerprint"),
                         "note": reasons.get(metric) if value is None else None})
    return pd.DataFrame(rows, columns=[c for c in COLUMNS if c != "higher_is_better"])


def build_leaderboard(results_dir: Path, include_paper: bool = True, data_dir: Path | None = None) -> pd.DataFrame:
    records, _ = load_records(results_dir, data_dir)
    check_one_dataset(records)
    frames = [f for f in [result_rows(records)] + ([paper_rows()] if include_paper else []) if len(f)]
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    table["higher_is_better"] = table["metric"].map(lambda m: METRIC_INFO.get(m, {}).get("higher_is_better"))
    for col in COLUMNS:
        if col not in table:
            table[col] = None
    return table.sort_values(["metric", "object", "camera_path", "source", "method"], kind="stable",
                             na_position="last")[COLUMNS].reset_index(drop=True)


def _object_order(columns) -> list[str]:
    return [o for o in OBJECTS if o in columns] + sorted(o for o in columns if o not in OBJECTS)


def _emf_table(sub: pd.DataFrame) -> str:
    emf = sub.dropna(subset=["omega_deg_per_frame"]).groupby("object")[["omega_deg_per_frame", "Omega"]].first()
    emf = emf.reindex(_object_order(emf.index)).reset_index()
    emf.columns = ["object", "omega (deg/frame)", "Omega (median)"]
    return emf.to_markdown(index=False, floatfmt=".3g")


def _notes(m: pd.DataFrame) -> list[str]:
    """'– = not applicable' lines under a metric table: method, reason, objects."""
    noted = m.dropna(subset=["note"])
    if noted.empty:
        return []
    lines = [f"- {method}: {note} ({', '.join(_object_order(set(g['object'])))})"
             for (method, note), g in noted.groupby(["method", "note"], sort=True)]
    return ["Not applicable (–):", ""] + lines + [""]


def markdown(table: pd.DataFrame) -> str:
    out = ["# Leaderboard", "", "Built by `python -m dynprim_bench.leaderboard` from the result files. `paper` rows are "
           "the D-Prism paper's numbers on its own data (not ours), shown beside the hemisphere regime. omega: mean "
           "angle between consecutive training view directions (degrees per frame); Omega: camera displacement over "
           "mean GT surface-point displacement between consecutive frames, median over the pairs where the object "
           "moves (DyCheck's effective multi-view factors).", ""]
    ours = table[table["source"] != "paper"]
    regimes = [r for r in REGIMES if r in set(ours["camera_path"])] + sorted(set(ours["camera_path"]) - set(REGIMES))
    if not regimes and (table["source"] == "paper").any():
        regimes = [PAPER_REGIME]
    for regime in regimes:
        sub = table[(table["camera_path"] == regime) | ((table["source"] == "paper") & (regime == PAPER_REGIME))]
        out += [f"## Camera path: {regime}", ""]
        if len(sub[sub["source"] != "paper"]):
            out += ["Effective multi-view factors of the training views:", "", _emf_table(sub[sub["source"] != "paper"]), ""]
        for group, metrics in METRIC_GROUPS.items():
            for metric in metrics:
                m = sub[sub["metric"] == metric]
                if m.empty:
                    continue
                arrow = "higher is better" if METRIC_INFO[metric]["higher_is_better"] else "lower is better"
                pivot = m.groupby(["source", "method", "object"])["value"].first().unstack("object")
                pivot = pivot.reindex(columns=_object_order(pivot.columns))
                flat = pivot.reset_index()
                flat = flat.astype(object).where(flat.notna(), None)  # tabulate shows None as missingval
                out += [f"### {metric} ({group}, {arrow})", "", flat.to_markdown(index=False, floatfmt=".4g", missingval="–"), ""]
                out += _notes(m)
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    try:
        cfg = OmegaConf.create(read_options(argv, {"results_dir": "results", "paper": True, "data_dir": None}))
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results_dir = Path(cfg.results_dir)
    if not results_dir.is_dir():
        print(f"error: {results_dir}: no results folder (run python -m dynprim_bench.evaluate first)", file=sys.stderr)
        return 2
    data_dir = Path(cfg.data_dir) if cfg.data_dir else None
    try:
        table = build_leaderboard(results_dir, bool(cfg.paper), data_dir)
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if data_dir is not None:
        for note in load_records(results_dir, data_dir)[1]:
            print(f"left out: {note}")
    csv_path = write_csv(table, results_dir / "leaderboard.csv")
    write_text(markdown(table), results_dir / "leaderboard.md")
    ours = table[table["source"] != "paper"]
    print(f"{len(ours)} rows from {ours.groupby(['method', 'object', 'camera_path']).ngroups} result files"
          f" + {len(table) - len(ours)} paper rows -> {csv_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
