import json

from method.ablations import table


def _metrics(path, **metrics):
    path.mkdir(parents=True)
    record = {"metrics": metrics, "seconds": {"fit": 12.0},
              "method_info": {"n_primitives": 7, "config": {"model": {"n_primitives": 10}}}}
    (path / "metrics.json").write_text(json.dumps(record))


def test_ablation_table_puts_our_runs_beside_the_paper(tmp_path):
    _metrics(tmp_path / "dprism" / "rubiks_cube", EPE=0.05, PSNR=30.0)
    _metrics(tmp_path / "ablations" / "deform_off" / "dprism" / "rubiks_cube", EPE=0.2)
    text = table(tmp_path, tmp_path / "ablations")
    deform_on = next(line for line in text.splitlines() if line.startswith("| w/ deform"))
    deform_off = next(line for line in text.splitlines() if line.startswith("| w/o deform"))
    assert "| 0.05 |" in deform_on and "| 30 |" in deform_on and "10 -> 7" in deform_on and "EPE 0.063" in deform_on
    assert "| 0.2 |" in deform_off and "| n/a |" in deform_off and "EPE 0.177" in deform_off
    assert "| w/ clone (`method.control.clone=true`) | not run" in text
    assert "| ? | 12 | ? |" in deform_on  # control counts and thread count unknown in this record; fit seconds
    record = json.loads((tmp_path / "dprism" / "rubiks_cube" / "metrics.json").read_text())
    record["method_info"]["train"] = {"seconds": 480.0}  # scored again from a finished run: fit is the load time
    (tmp_path / "dprism" / "rubiks_cube" / "metrics.json").write_text(json.dumps(record))
    assert "| ? | 480 | ? |" in table(tmp_path, tmp_path / "ablations")


def _run(path, config):
    path.mkdir(parents=True)
    record = {"metrics": {"EPE": 0.1}, "seconds": {"fit": 1.0}, "method_info": {"n_primitives": 3, "config": config}}
    (path / "metrics.json").write_text(json.dumps(record))


def test_a_variant_is_reused_only_when_it_differs_from_its_main_run_by_its_own_setting(tmp_path, monkeypatch):
    import method.ablations as ablations

    calls = []
    monkeypatch.setattr(ablations.subprocess, "run", lambda cmd, check: calls.append(cmd))
    main_config = {"model": {"deform": True}, "train": {"main_iters": 6000}}
    _run(tmp_path / "dprism" / "rubiks_cube", main_config)
    _run(tmp_path / "ablations" / "deform_off" / "dprism" / "rubiks_cube",
         {"model": {"deform": False}, "train": {"main_iters": 6000}})
    ablations.run_variant("deform_off", "data", tmp_path, tmp_path / "ablations", tmp_path / "work")
    assert calls == []  # differs only by method.model.deform: reused

    _run(tmp_path / "dprism" / "pliers", main_config)  # tau_o's object (ablations.MERGE_OBJECT)
    _run(tmp_path / "ablations" / "merge_tau_0.3" / "dprism" / "pliers",
         {"model": {"deform": True}, "train": {"main_iters": 4000}, "control": {"merge_tau": 0.3}})
    (tmp_path / "work" / "merge_tau_0.3").mkdir(parents=True)
    ablations.run_variant("merge_tau_0.3", "data", tmp_path, tmp_path / "ablations", tmp_path / "work")
    assert len(calls) == 1 and "method.control.merge_tau=0.3" in calls[0] and "overwrite=true" in calls[0]
    assert not (tmp_path / "work" / "merge_tau_0.3").exists()  # its old checkpoint would be refused
    text = ablations.table(tmp_path, tmp_path / "ablations")
    assert "merge_tau_0.3 was trained with control.merge_tau=0.3 (None), train.main_iters=4000 (6000)" not in text
    assert "merge_tau_0.3 was trained with train.main_iters=4000 (6000)" in text
    assert "deform_off was trained" not in text


def test_control_counts_come_from_the_record_or_the_run_folders_log(tmp_path):
    from method.ablations import _control_counts
    from method.control import operation_counts

    log = [{"op": "clone", "primitives": [3, 4]}, {"op": "merge", "primitives": [[0, 2, 5], [1, 7]]},
           {"op": "prune", "primitives": [6]}, {"op": "clone", "primitives": [1]}]
    assert operation_counts(log) == {"cloned": 3, "merged_away": 3, "pruned": 1}
    (tmp_path / "control_log.jsonl").write_text("\n".join(json.dumps(e) for e in log) + "\n")
    assert _control_counts({"run_dir": str(tmp_path)}) == {"cloned": 3, "merged_away": 3, "pruned": 1}
    assert _control_counts({"control": {"cloned": 0, "merged_away": 0, "pruned": 0}, "run_dir": str(tmp_path)})["cloned"] == 0
    assert _control_counts({"run_dir": str(tmp_path / "gone")}) is None


def test_a_variant_from_another_cpu_is_not_paired_with_the_main_run():
    from method.ablations import stale_settings

    config = {"model": {"deform": True}}
    here = {"cpu": "AMD EPYC", "cores": 2, "avx512": True}
    main = {"method_info": {"config": config}, "machine": here}
    variant = {"method_info": {"config": {"model": {"deform": False}}}, "machine": dict(here, avx512=False)}
    assert stale_settings("deform_off", variant, main) == [
        "machine={'cpu': 'AMD EPYC', 'cores': 2, 'avx512': False} ({'cpu': 'AMD EPYC', 'cores': 2, 'avx512': True})"]
    assert stale_settings("deform_off", dict(variant, machine=here), main) == []
    assert stale_settings("deform_off", {"method_info": {"config": {"model": {"deform": False}}}}, main) == []  # unnamed: as it is
