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
    assert "| w/o clone (`method.control.clone=false`) | not run" in text
    assert "| 12 | ? |" in deform_on  # fit seconds, then the thread count (unknown in this record)
