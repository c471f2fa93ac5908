"""A result folder is written as a unit: readers see the previous result or the new one, and what
an interrupted run leaves (staging folder, the previous result set aside) is tidied by the next."""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dynprim_bench.io import publish_folder, recover_result_folder, staging_folder
from dynprim_bench.leaderboard import load_records


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def _record(folder: Path, epe: float) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").write_text(json.dumps({"method": "static", "object": "door", "metrics": {"EPE": epe}}))


def test_publishing_replaces_the_run_files_and_keeps_a_diagnostics_file_beside_them(tmp_path):
    out = tmp_path / "static" / "door"
    _record(out, 0.2)
    (out / "per_frame.csv").write_text("old")
    (out / "binding_ceiling.json").write_text("{}")
    staging = staging_folder(out)
    _record(staging, 0.1)
    publish_folder(staging, out)
    assert json.loads((out / "metrics.json").read_text())["metrics"]["EPE"] == 0.1
    assert not (out / "per_frame.csv").exists()  # a run file of the old result is not carried over
    assert (out / "binding_ceiling.json").read_text() == "{}"
    assert sorted(p.name for p in out.parent.iterdir()) == ["door"]


def test_what_an_interrupted_run_left_is_tidied_and_never_read_as_a_result(tmp_path):
    results = tmp_path / "results"
    out = results / "static" / "door"
    dead = _dead_pid()
    _record(out.with_name(f".door.old-{dead}"), 0.3)  # killed between the two renames: no door/
    _record(out.with_name(f".door.partial-{dead}"), 0.4)  # killed while writing
    assert load_records(results)[0] == []  # neither is a result
    notes = recover_result_folder(out)
    assert len(notes) == 2 and any("restored the previous result" in n for n in notes)
    assert json.loads((out / "metrics.json").read_text())["metrics"]["EPE"] == 0.3
    assert sorted(p.name for p in out.parent.iterdir()) == ["door"]
    live = out.with_name(f".door.partial-{subprocess.os.getpid()}")  # a running process's: left alone
    live.mkdir()
    assert recover_result_folder(out) == [] and live.is_dir()


def _evaluate(data: Path, results: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "dynprim_bench.evaluate", "method=static", "object=door",
                             f"data_dir={data}", f"results_dir={results}", "metrics=[tracking,mesh]",
                             "mesh.emd_samples=256", "mesh.cd_samples=2000", "progress=false", "overwrite=true"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_an_evaluation_killed_at_any_point_reruns_to_the_same_result_with_nothing_partial_left(tiny_door, tmp_path):
    reference = tmp_path / "reference"
    assert _evaluate(tiny_door.parent, reference).wait() == 0
    want = json.loads((reference / "static" / "door" / "metrics.json").read_text())["metrics"]
    results = tmp_path / "results"
    for delay in (1.0, 2.5, 4.0):
        proc = _evaluate(tiny_door.parent, results)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done = results / "static" / "door" / "metrics.json"
        if done.exists():  # whatever is there is a whole result
            assert json.loads(done.read_text())["metrics"] == want
        rerun = _evaluate(tiny_door.parent, results)
        assert rerun.wait() == 0, rerun.stderr.read()
        assert json.loads(done.read_text())["metrics"] == want
        assert sorted(p.name for p in (results / "static").iterdir()) == ["door"]
        assert sorted(p.name for p in done.parent.iterdir()) == sorted(
            p.name for p in (reference / "static" / "door").iterdir())
