"""The README's result tables: built from metrics.json records, written into marked README blocks."""
import json

import pytest

from dynprim_bench.errors import BenchmarkError
from dynprim_bench.summary import main, replace_blocks, tables


def _record(results, method, metrics, regime="hemisphere", **extra):
    folder = results / method / ("door" if regime == "hemisphere" else f"door-{regime}")
    folder.mkdir(parents=True)
    record = {"method": method, "object": "door", "camera_path": regime, "metrics": metrics,
              "sequence": {"name": folder.name, "fingerprint": regime, "emf": {"omega_deg_per_frame": 73.04, "Omega": 1779.4}},
              **extra}
    (folder / "metrics.json").write_text(json.dumps(record))


@pytest.fixture
def results(tmp_path):
    out = tmp_path / "results"
    _record(out, "static", {"EPE": 0.1856, "delta_0.10": 0.4708, "CD_d_1e-3": 19.96, "EMD_d": 0.1801})
    _record(out, "rigid", {"EPE": 0.1433, "delta_0.10": 0.4357})
    _record(out, "dprism", {"EPE": 0.04375, "delta_0.05": 0.8077, "delta_0.10": 0.95748, "CD_d_1e-3": 0.3799,
                            "EMD_d": 0.0676, "PSNR": 30.267, "joint_axis_err_deg": 2.6024, "joint_pos_err": 0.10493,
                            "joint_type_acc": 1.0, "joint_state_err_deg": 28.637},
            method_info={"train": {"seconds": 367.4}}, seconds={"fit": 370.0, "tracking": 18.6, "mesh": 34.2, "render": 90.9},
            articulation={"joints": [{"gt_type": "revolute"}], "predicted_joints": 7})
    return out


def _tables(results):
    from dynprim_bench.leaderboard import load_records
    return tables(load_records(results, None)[0])


def test_tables_give_the_baselines_the_method_and_the_papers_delta(results):
    out = _tables(results)
    assert set(out) == {"hemisphere", "articulation"}  # no orbit record, no orbit table
    row = out["hemisphere"].splitlines()[2]
    # train 367.4 s = 6.1 min; + scoring 143.7 s = 8.5 min; the paper's D-Prism door delta_0.10 is 0.990
    assert row == ("| door | 73.0 / 1779 | 0.186 / 0.143 / **0.044** | 0.808 | 0.471 / 0.436 / **0.957** (0.990) | "
                   "19.96 / 0.38 | 0.180 / 0.068 | 30.3 | 6.1 / 8.5 |")
    assert out["articulation"].splitlines()[2] == "| door | 1 / 7 | 2.6 | 0.105 | 1.00 | 28.6 |"


def test_orbit_rows_have_no_paper_column_and_missing_values_are_dashes(results):
    _record(results, "dprism", {"EPE": 0.124, "delta_0.10": 0.5556}, regime="orbit")
    lines = _tables(results)["orbit"].splitlines()
    assert lines[2] == "| door | 73.0 / 1779 | – / – / **0.124** | – | – / – / **0.556** | – / – | – / – | – | – |"
    assert len(lines) == 3  # both runs' configurations agree (neither has one): no note


def test_an_orbit_run_trained_otherwise_than_the_hemisphere_run_is_named(results):
    hemi = results / "dprism" / "door" / "metrics.json"
    record = json.loads(hemi.read_text())
    # track_iters: an option the older orbit record predates, not a difference
    record["method_info"]["config"] = {"train": {"main_iters": 6000, "lr_opacity_scale": 1 / 15, "track_iters": 0}, "model": {"n_gs": 120}}
    hemi.write_text(json.dumps(record))
    _record(results, "dprism", {"EPE": 0.124}, regime="orbit",
            method_info={"config": {"train": {"main_iters": 4000, "lr_opacity_scale": 0.1}, "model": {"n_gs": 120}}})
    assert _tables(results)["orbit"].splitlines()[-1] == (
        "Trained with another configuration than the hemisphere run (that run's value in brackets): "
        "door: train.lr_opacity_scale=0.1 (0.06667), train.main_iters=4000 (6000).")


def test_an_option_an_older_record_predates_counts_as_what_the_method_did_before_it(results):
    """D-Prism fills an option added since a record was written with its dataclass default (what
    the code did before the option), so an older orbit run is named beside a hemisphere run with it on."""
    hemi = results / "dprism" / "door" / "metrics.json"
    record = json.loads(hemi.read_text())
    record["method_info"]["config"] = {"model": {"n_gs": 120, "se3": True}, "train": {"window_front": 0.0}}
    hemi.write_text(json.dumps(record))
    _record(results, "dprism", {"EPE": 0.124}, regime="orbit", method_info={"config": {"model": {"n_gs": 120}, "train": {}}})
    assert _tables(results)["orbit"].splitlines()[-1] == (
        "Trained with another configuration than the hemisphere run (that run's value in brackets): "
        "door: model.se3=False (True).")  # window_front: 0.0 is its default, no difference


def test_readme_blocks_are_replaced_and_the_text_around_them_kept(results, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- summary:hemisphere -->\nold\n<!-- /summary:hemisphere -->\nmiddle\n"
                      "<!-- summary:articulation -->\n<!-- /summary:articulation -->\nend\n")
    assert main([f"results_dir={results}", f"readme={readme}"]) == 0
    text = readme.read_text()
    assert "old" not in text and text.startswith("intro\n<!-- summary:hemisphere -->\n| object |")
    assert "**0.957** (0.990)" in text and "| door | 1 / 7 |" in text
    assert text.endswith("<!-- /summary:articulation -->\nend\n") and "\nmiddle\n" in text
    assert main([f"results_dir={results}", f"readme={readme}"]) == 0
    assert readme.read_text() == text  # rewriting is idempotent
    shortfall = (results / "shortfall.md").read_text()
    assert "## hemisphere" in shortfall and "None: every object is above both bars." in shortfall


def test_a_readme_without_a_block_is_named_and_left_untouched(results, tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text("<!-- summary:hemisphere -->\n<!-- /summary:hemisphere -->\n")
    assert main([f"results_dir={results}", f"readme={readme}"]) == 2
    assert "no '<!-- summary:articulation -->'" in capsys.readouterr().err
    assert readme.read_text() == "<!-- summary:hemisphere -->\n<!-- /summary:hemisphere -->\n"
    with pytest.raises(BenchmarkError, match="x.md: no '<!-- summary:orbit"):
        replace_blocks("", {"orbit": "| a |"}, "x.md")


def test_part_readings_name_drift_and_unfollowed_parts():
    from dynprim_bench.summary import part_readings

    ours = {"frame": 0.046, "leaf": 0.391, "lid": 0.272, "legs": 0.03, "seat": 0.0}
    static = {"frame": 0.0, "leaf": 0.384, "lid": 0.595, "legs": 0.145, "seat": 0.0}
    assert part_readings(ours, static) == [
        "frame 0.046 (0.000): still part drifts",
        "leaf 0.391 (0.384): not followed",  # 102% of holding it still
        "legs 0.030 (0.145): followed",
        "lid 0.272 (0.595): partly followed (46% of static's error)",
        "seat 0.000 (0.000): still, held"]


def test_shortfall_lists_only_objects_below_a_bar_with_the_reason(results):
    from dynprim_bench.leaderboard import load_records
    from dynprim_bench.summary import shortfall_table

    records, _ = load_records(results, None)
    assert shortfall_table(records, "hemisphere") == "None: every object is above both bars."  # 0.957 > 0.9, EPE below both
    _record(results, "static", {"EPE": 0.1856, "delta_0.10": 0.4708}, regime="orbit", per_part_EPE={"frame": 0.0, "leaf": 0.282})
    _record(results, "rigid", {"EPE": 0.1433, "delta_0.10": 0.436}, regime="orbit")
    _record(results, "dprism", {"EPE": 0.1646, "delta_0.10": 0.4745}, regime="orbit", per_part_EPE={"frame": 0.019, "leaf": 0.24})
    records, _ = load_records(results, None)
    assert shortfall_table(records, "orbit").splitlines()[2] == (
        "| door | EPE 0.165 >= rigid 0.143 | frame 0.019 (0.000): still, held; "
        "leaf 0.240 (0.282): partly followed (85% of static's error) | – |")  # no ceiling file: a dash


def _ceiling(results, adapter_delta, part_delta, fingerprint="orbit", name="door-orbit"):
    rows = {"adapter": {"EPE": 0.1646, "delta_0.10": adapter_delta}, "per_part_oracle": {"EPE": 0.05, "delta_0.10": part_delta}}
    (results / "dprism" / name / "binding_ceiling.json").write_text(json.dumps(
        {"rows": rows, "sequence": {"name": name, "fingerprint": fingerprint}}))


@pytest.mark.parametrize("adapter_delta, part_delta, fingerprint, reading", [
    (0.4745, 0.6, "orbit", "0.600: binding falls short"),  # above static's 0.4708: right motions, wrong binding
    (0.47453, 0.4708, "orbit", "0.471: motion falls short"),  # at static's: not even bound by GT
    (0.5, 0.6, "orbit", "–"),  # its adapter row is not the record's score: another run
    (0.4745, 0.6, "another build", "–")])
def test_a_shortfall_row_reads_the_binding_ceiling_of_the_records_own_run(results, adapter_delta, part_delta,
                                                                          fingerprint, reading):
    from dynprim_bench.leaderboard import load_records
    from dynprim_bench.summary import shortfall_table

    _record(results, "static", {"EPE": 0.1856, "delta_0.10": 0.4708}, regime="orbit")
    _record(results, "rigid", {"EPE": 0.1433, "delta_0.10": 0.436}, regime="orbit")
    _record(results, "dprism", {"EPE": 0.1646, "delta_0.10": 0.4745}, regime="orbit")
    _ceiling(results, adapter_delta, part_delta, fingerprint)
    row = shortfall_table(load_records(results, None)[0], "orbit").splitlines()[2]
    assert row.endswith(f" | {reading} |")


def test_the_paper_regimes_ceiling_bar_is_0_9_and_a_broken_ceiling_file_is_named(results):
    from dynprim_bench.leaderboard import load_records
    from dynprim_bench.summary import shortfall_table

    record = results / "dprism" / "door" / "metrics.json"
    data = json.loads(record.read_text())
    data["metrics"]["delta_0.10"] = 0.85  # above static's 0.4708, under 0.9: listed
    record.write_text(json.dumps(data))
    _ceiling(results, 0.85, 0.89, "hemisphere", "door")
    row = shortfall_table(load_records(results, None)[0], "hemisphere").splitlines()[2]
    assert row.endswith(" | 0.890: motion falls short |")  # 0.89 beats static's 0.47 but not 0.9
    (results / "dprism" / "door" / "binding_ceiling.json").write_text("{}")
    with pytest.raises(BenchmarkError, match="door/binding_ceiling.json: not a file of benchmarks/dprism_binding_ceiling.py"):
        shortfall_table(load_records(results, None)[0], "hemisphere")
