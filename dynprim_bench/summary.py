"""The README's result tables, built from the result files (never typed by hand).

    python -m dynprim_bench.summary                     # prints the tables
    python -m dynprim_bench.summary readme=README.md    # rewrites the README's marked blocks

One table per camera path compares a method (default `dprism`) with the `static` and `rigid`
baselines on each object; one more gives the method's joint errors on the hemisphere. In a README,
each table lives between `<!-- summary:<name> -->` and `<!-- /summary:<name> -->` (names:
`hemisphere`, `orbit`, `articulation`); the text around the markers is left as it is. With
`readme=`, results/shortfall.md also gets the objects where the method falls short, part by part.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from omegaconf import OmegaConf

from .adapters import method_class
from .cli import read_options
from .errors import BenchmarkError
from .io import write_text
from .leaderboard import PAPER_REGIME, check_one_dataset, load_records, paper_rows
from .names import OBJECTS, REGIMES
from .settings import flat_settings

BASELINES = ("static", "rigid")


def _fmt(value, digits: int, bold: bool = False) -> str:
    if value is None or value != value:
        return "–"
    text = f"{value:.{digits}f}"
    return f"**{text}**" if bold else text


def _by_key(records: list[dict]) -> dict[tuple[str, str, str], dict]:
    return {(r["method"], r["object"], r.get("camera_path", "orbit")): r for r in records}


def train_seconds(record: dict) -> float | None:
    """The training's own seconds (method_info.train.seconds), None where the record has none. A
    record scored again from a finished run holds only the load time as its fit seconds."""
    return ((record.get("method_info") or {}).get("train") or {}).get("seconds")


def _minutes(record: dict) -> str:
    """'train / train + scoring' minutes of a run, from what its record says it spent."""
    train = train_seconds(record)
    if train is None:
        return "–"
    scoring = sum(v for k, v in (record.get("seconds") or {}).items() if k != "fit")
    return f"{train / 60:.1f} / {(train + scoring) / 60:.1f}"


def _settings(record: dict) -> dict:
    """The method's own configuration (method_info.config) as {"section.key": value}, with the
    options added since the record was written filled in by the method (`Method.config_as_today`)."""
    config = (record.get("method_info") or {}).get("config") or {}
    try:
        config = method_class(record.get("method", "")).config_as_today(config)
    except BenchmarkError:
        pass  # a method not installed here: compare the settings as written
    return flat_settings(config)


def _show(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def config_differences(record: dict, reference: dict) -> list[str]:
    """`key=value (reference's value)` for every setting of the method's own configuration in which
    `record` differs from `reference`, sorted by key. Settings only one record has (after the method
    filled in what it added since) are left out."""
    a, b = _settings(record), _settings(reference)
    return [f"{k}={_show(a[k])} ({_show(b[k])})" for k in sorted(set(a) & set(b)) if a[k] != b[k]]


def stale_note(records: list[dict], regime: str, method: str = "dprism") -> str:
    """A line naming the objects whose `regime` run was trained with another configuration than
    the same object's run on the paper's regime (empty when none is)."""
    rows = _by_key(records)
    objects_by_difference: dict[str, list[str]] = {}
    for obj in OBJECTS:
        ours, ref = rows.get((method, obj, regime)), rows.get((method, obj, PAPER_REGIME))
        if ours is not None and ref is not None and (diff := config_differences(ours, ref)):
            objects_by_difference.setdefault(", ".join(diff), []).append(obj)
    if not objects_by_difference:
        return ""
    return (f"\nTrained with another configuration than the {PAPER_REGIME} run (that run's value in brackets): "
            + "; ".join(f"{', '.join(objs)}: {diff}" for diff, objs in objects_by_difference.items()) + ".")


def comparison_table(records: list[dict], regime: str, method: str = "dprism") -> str:
    """Markdown: per object, `static` / `rigid` / method for EPE and delta_0.10 (with the paper's
    D-Prism delta_0.10 in brackets on the paper's regime), the method's delta_0.05, CD_d and EMD_d
    beside `static`'s, PSNR, and the method's train / train + scoring minutes."""
    rows = _by_key(records)
    paper = paper_rows()
    paper = paper[(paper["method"] == "D-Prism") & (paper["metric"] == "delta_0.10")].set_index("object")["value"]
    lines = ["| object | omega / Omega | EPE | method delta_0.05 | delta_0.10 | CD_d 1e-3 static / method | "
             "EMD_d static / method | PSNR | train / train + scoring min |", "|---|---|---|---|---|---|---|---|---|"]
    for obj in OBJECTS:
        ours = rows.get((method, obj, regime))
        if ours is None:
            continue
        base = [rows.get((b, obj, regime), {}).get("metrics", {}) for b in BASELINES]
        m = ours["metrics"]
        emf = ours.get("sequence", {}).get("emf") or {}
        omega = f"{_fmt(emf.get('omega_deg_per_frame'), 1)} / {_fmt(emf.get('Omega'), 0)}"
        epe = " / ".join([_fmt(b.get("EPE"), 3) for b in base] + [_fmt(m.get("EPE"), 3, bold=True)])
        d10 = " / ".join([_fmt(b.get("delta_0.10"), 3) for b in base] + [_fmt(m.get("delta_0.10"), 3, bold=True)])
        if regime == PAPER_REGIME and obj in paper.index:
            d10 += f" ({paper[obj]:.3f})"
        cd = f"{_fmt(base[0].get('CD_d_1e-3'), 2)} / {_fmt(m.get('CD_d_1e-3'), 2)}"
        emd = f"{_fmt(base[0].get('EMD_d'), 3)} / {_fmt(m.get('EMD_d'), 3)}"
        lines.append(f"| {obj} | {omega} | {epe} | {_fmt(m.get('delta_0.05'), 3)} | {d10} | {cd} | {emd} | "
                     f"{_fmt(m.get('PSNR'), 1)} | {_minutes(ours)} |")
    if regime != PAPER_REGIME and (note := stale_note(records, regime, method)):
        lines.append(note)
    return "\n".join(lines)


def articulation_table(records: list[dict], regime: str = PAPER_REGIME, method: str = "dprism") -> str:
    """Markdown: per object, GT / predicted joint counts and the method's joint errors."""
    rows = _by_key(records)
    lines = ["| object | GT joints / predicted | axis error deg | axis position error | type accuracy | state error deg |",
             "|---|---|---|---|---|---|"]
    for obj in OBJECTS:
        ours = rows.get((method, obj, regime))
        if ours is None or "articulation" not in ours:
            continue
        art, m = ours["articulation"], ours["metrics"]
        lines.append(f"| {obj} | {len(art.get('joints', []))} / {art.get('predicted_joints', 0)} | "
                     f"{_fmt(m.get('joint_axis_err_deg'), 1)} | {_fmt(m.get('joint_pos_err'), 3)} | "
                     f"{_fmt(m.get('joint_type_acc'), 2)} | {_fmt(m.get('joint_state_err_deg'), 1)} |")
    return "\n".join(lines)


STILL_EPE = 1e-6  # a part whose `static` EPE is below this does not move
DRIFT_EPE = 0.02  # a still part the method moves by more than this on average drifts
FOLLOWED_EPE = 0.05  # a moving part with an EPE at most this is followed
PAPER_REGIME_DELTA = 0.9  # issue 21's per-object delta_0.10 bar on the paper's regime
CEILING_FILE = "binding_ceiling.json"  # benchmarks/dprism_binding_ceiling.py --out, beside a metrics.json
SAME_SCORE = 5e-5  # a ceiling file's adapter delta_0.10 this close to the record's read the record's run


def binding_ceiling(record: dict) -> dict | None:
    """The oracle-binding rows (benchmarks/dprism_binding_ceiling.py --out) beside a record's
    metrics.json, or None where there is none or it was computed from another build or another
    run (its adapter row does not reproduce the record's delta_0.10)."""
    if not record.get("_path"):
        return None
    path = Path(record["_path"]).parent / CEILING_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
        rows, fingerprint = data["rows"], data["sequence"]["fingerprint"]
        same = abs(rows["adapter"]["delta_0.10"] - record["metrics"]["delta_0.10"]) <= SAME_SCORE
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise BenchmarkError(f"{path}: not a file of benchmarks/dprism_binding_ceiling.py --out ({exc})") from None
    return rows if same and fingerprint == (record.get("sequence") or {}).get("fingerprint") else None


def ceiling_reading(rows: dict | None, bar: float) -> str:
    """What the per-part oracle binding (each GT part moved by the one learned primitive motion that
    fits it best; it reads GT) says of a shortfall: above the bar, the learned motions would pass
    bound right and the binding falls short; at or under it, the motions themselves do."""
    part = (rows or {}).get("per_part_oracle")
    if part is None:
        return "–"
    verdict = "binding falls short" if part["delta_0.10"] > bar else "motion falls short"
    return f"{part['delta_0.10']:.3f}: {verdict}"


def part_readings(method_parts: dict, static_parts: dict) -> list[str]:
    """Per part, `name method (static): reading`. A still part (static's EPE ~0) "drifts" when the
    method's EPE is above DRIFT_EPE, else is "held"; a moving part is "followed" at an EPE of at
    most FOLLOWED_EPE, "not followed" at 90% or more of static's, else "partly followed"."""
    out = []
    for part in sorted(method_parts):
        ours, still = method_parts[part], static_parts.get(part)
        if still is None:
            continue
        if still < STILL_EPE:
            reading = "still part drifts" if ours > DRIFT_EPE else "still, held"
        elif ours <= FOLLOWED_EPE:
            reading = "followed"
        else:
            ratio = ours / still
            reading = "not followed" if ratio >= 0.9 else f"partly followed ({ratio:.0%} of static's error)"
        out.append(f"{part} {ours:.3f} ({still:.3f}): {reading}")
    return out


def shortfall_table(records: list[dict], regime: str, method: str = "dprism") -> str:
    """Markdown: the objects on which the method falls short of issue 21's bars on `regime`
    (delta_0.10 not above `static`'s, or under 0.9 on the paper's regime, or EPE not below both
    `static` and `rigid`), with each GT
    part's EPE beside `static`'s and what that says (part_readings), and the per-part binding
    ceiling where one was computed from the record's run (ceiling_reading)."""
    rows = _by_key(records)
    lines = ["| object | falls short on | per-part EPE, method (static): reading | per-part oracle binding "
             "delta_0.10 (reads GT) |", "|---|---|---|---|"]
    for obj in OBJECTS:
        ours, static, rigid = (rows.get((m, obj, regime)) for m in (method, *BASELINES))
        if ours is None or static is None or rigid is None:
            continue
        m, s, r = ours["metrics"], static["metrics"], rigid["metrics"]
        short, why = [], []
        if m["delta_0.10"] <= s["delta_0.10"]:
            why.append(f"<= static {s['delta_0.10']:.3f}")
        if regime == PAPER_REGIME and m["delta_0.10"] < PAPER_REGIME_DELTA:
            why.append(f"< {PAPER_REGIME_DELTA}")
        if why:
            short.append(f"delta_0.10 {m['delta_0.10']:.3f} ({', '.join(why)})")
        if m["EPE"] >= min(s["EPE"], r["EPE"]):
            short.append(f"EPE {m['EPE']:.3f} >= {'static' if s['EPE'] <= r['EPE'] else 'rigid'} "
                         f"{min(s['EPE'], r['EPE']):.3f}")
        if short:
            parts = part_readings(ours.get("per_part_EPE") or {}, static.get("per_part_EPE") or {})
            bar = max(s["delta_0.10"], PAPER_REGIME_DELTA if regime == PAPER_REGIME else 0.0)
            lines.append(f"| {obj} | {'; '.join(short)} | {'; '.join(parts) or '–'} | "
                         f"{ceiling_reading(binding_ceiling(ours), bar)} |")
    return "\n".join(lines) if len(lines) > 2 else "None: every object is above both bars."


def shortfall_report(records: list[dict], method: str = "dprism") -> str:
    """results/shortfall.md: shortfall_table for every camera path the method has results on."""
    have = {r.get("camera_path", "orbit") for r in records if r["method"] == method}
    out = [f"# Where {method} falls short", "",
           "Written by `python -m dynprim_bench.summary readme=README.md` from the result files. An object is listed "
           f"when its delta_0.10 is not above `static`'s (or under {PAPER_REGIME_DELTA} on the {PAPER_REGIME}) or its EPE "
           "not below both `static`'s and `rigid`'s. A part's "
           f"`static` EPE is what holding it still costs (0 for a part that does not move); a moving part is "
           f"\"followed\" at a method EPE of at most {FOLLOWED_EPE}, \"not followed\" at 90% or more of `static`'s, "
           f"and a still part \"drifts\" when the method moves it more than {DRIFT_EPE} on average. "
           "The last column is the ceiling of `benchmarks/dprism_binding_ceiling.py --out` on the record's own run "
           "(it reads GT, so it is never a score): each GT part moved by the learned primitive motion that fits it "
           f"best. Above the bar (`static`'s delta_0.10; on the {PAPER_REGIME} also {PAPER_REGIME_DELTA}), the learned "
           "motions would pass if the points were bound right (the binding falls short); at or below it, they would "
           "not (the motion falls short).", ""]
    for regime in REGIMES:
        if regime in have:
            out += [f"## {regime}", "", shortfall_table(records, regime, method), ""]
    return "\n".join(out)


def tables(records: list[dict], method: str = "dprism") -> dict[str, str]:
    """{name: markdown table} for every camera path the method has results on, and `articulation`."""
    check_one_dataset(records)
    have = {r.get("camera_path", "orbit") for r in records if r["method"] == method}
    out = {regime: comparison_table(records, regime, method) for regime in REGIMES if regime in have}
    if PAPER_REGIME in have:
        out["articulation"] = articulation_table(records, PAPER_REGIME, method)
    return out


def replace_blocks(text: str, blocks: dict[str, str], where: str = "README") -> str:
    """text with each `<!-- summary:name -->...<!-- /summary:name -->` block's body replaced; a
    block the text has no markers for is an error naming it, and markers without a table stay."""
    for name, body in blocks.items():
        pattern = re.compile(rf"(<!-- summary:{re.escape(name)} -->\n).*?(<!-- /summary:{re.escape(name)} -->)", re.S)
        if not pattern.search(text):
            raise BenchmarkError(f"{where}: no '<!-- summary:{name} -->' ... '<!-- /summary:{name} -->' block "
                                 f"to write the {name} table into")
        text = pattern.sub(lambda match: match.group(1) + body + "\n" + match.group(2), text)
    return text


def main(argv=None) -> int:
    try:
        cfg = OmegaConf.create(read_options(argv, {"results_dir": "results", "method": "dprism", "readme": None, "data_dir": None}))
        records, _ = load_records(Path(cfg.results_dir), Path(cfg.data_dir) if cfg.data_dir else None)
        blocks = tables(records, cfg.method)
        if not blocks:
            raise BenchmarkError(f"{cfg.results_dir}: no results of method {cfg.method!r}")
        if cfg.readme is None:
            for name, body in blocks.items():
                print(f"## {name}\n\n{body}\n")
            return 0
        readme = Path(cfg.readme)
        if not readme.is_file():
            raise BenchmarkError(f"{readme}: no such file")
        write_text(replace_blocks(readme.read_text(), blocks, str(readme)), readme)
        print(f"{readme}: rewrote the {', '.join(blocks)} tables")
        write_text(shortfall_report(records, cfg.method), Path(cfg.results_dir) / "shortfall.md")
        print(f"{Path(cfg.results_dir) / 'shortfall.md'}: where {cfg.method} falls short")
        return 0
    except BenchmarkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
