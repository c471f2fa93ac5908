"""Bad input, as a new user types it: every case gives one line naming the thing, exit code 2, and
writes nothing (no partial sequence, result, query file or leaderboard)."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from generators.build import main as build_main
from dynprim_bench.export_queries import main as queries_main
from dynprim_bench.leaderboard import main as leaderboard_main


def _files(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*")) if root.exists() else []


BUILD_CASES = [  # (args after --out, text the message must hold)
    (["--object", "plyers"], "unknown object 'plyers' (did you mean pliers?)"),
    (["--object", "door", "--frames", "1"], "--frames must be >= 2"),
    (["--object", "door", "--resolution", "4"], "--resolution >= 8"),
    (["--object", "door", "--test-views", "-1"], "--test-views/--val-views >= 0"),
]


@pytest.mark.parametrize("args,message", BUILD_CASES, ids=[c[1][:24] for c in BUILD_CASES])
def test_build_bad_arguments(tmp_path, capsys, args, message):
    out = tmp_path / "out"
    assert build_main(["--out", str(out)] + args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_build_bad_camera_path_is_argparse_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        build_main(["--object", "door", "--camera-path", "orbital", "--out", str(tmp_path / "out")])
    assert exc.value.code == 2 and "invalid choice: 'orbital'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_build_partnet_folder_without_urdf_and_with_a_missing_mesh(tmp_path, capsys):
    out = tmp_path / "out"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert build_main(["--partnet-dir", str(empty), "--out", str(out)]) == 2
    assert f"{empty}" in (err := capsys.readouterr().err) and "mobility.urdf" in err
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "mobility.urdf").write_text('<robot name="x"><link name="a"><visual><geometry>'
                                         '<mesh filename="textured_objs/gone.obj"/></geometry></visual></link></robot>')
    assert build_main(["--partnet-dir", str(broken), "--out", str(out)]) == 2
    assert "gone.obj" in capsys.readouterr().err and not out.exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert build_main(["--object", "door", "--out", str(blocker / "sub")]) == 2  # --out under a file
    assert "--out" in capsys.readouterr().err


def test_build_refuses_an_existing_sequence_built_otherwise(tmp_path, capsys):
    args = ["--object", "door", "--out", str(tmp_path), "--frames", "3", "--resolution", "16",
            "--test-views", "1", "--val-views", "0", "--quiet"]
    assert build_main(args) == 0
    before = _files(tmp_path)
    assert build_main(args[:-1] + ["--seed", "5"]) == 2
    assert "--force" in capsys.readouterr().err and _files(tmp_path) == before


def _evaluate(*args):
    return subprocess.run([sys.executable, "-m", "dynprim_bench.evaluate", *args], capture_output=True, text=True)


EVALUATE_CASES = [  # (overrides, text the message must hold)
    (["method=stattic"], "unknown method 'stattic'; did you mean static"),
    (["method=static", "object=dor"], "did you mean door"),
    (["method=static", "metrics=[trackin]"], "unknown metric group 'trackin'; did you mean tracking?"),
    (["method=static", "camera_path=orbitt"], "unknown camera_path 'orbitt'; did you mean orbit?"),
    (["method=static", "objct=door"], "unknown option 'objct'; did you mean object?"),
    (["method=static", "tracking.n_pts=10"], "unknown option 'tracking.n_pts'; did you mean n_points?"),
    (["method=static", "mesh.variant=dgmsh"], "unknown mesh.variant 'dgmsh'; did you mean dgmesh?"),
    (["method=static", "mesh.emd_solver=pott"], "unknown mesh.emd_solver 'pott'; did you mean pot?"),
    (["method=static", "render.split=tst"], "unknown render.split 'tst'; did you mean test?"),
    (["method=static", "render.lpips=[alexx]"], "unknown render.lpips 'alexx'; did you mean alex?"),
    (["method=static", "tracking.n_points=0"], "tracking.n_points must be a positive integer"),
    (["method=static", "tracking.canonical_index=99", "metrics=[tracking]"], "tracking.canonical_index=99"),
    (["method=dprism", "method.train.main_iter=3"], "unknown option 'method.train.main_iter'; did you mean main_iters"),
    (["method=tracks", "metrics=[tracking]"], "method.path"),
    (["method=dprism", "method.train.main_iters=-5"], "train.main_iters=-5: must be a finite number >= 0"),
    (["method=dprism", "method.train.main_iters=2.5"], "train.main_iters=2.5: expected a whole number"),
    (["method=dprism", "method.train.log_every=0"], "train.log_every=0: must be a finite number >= 1"),
    (["method=dprism", "method.model.se3=maybe"], "model.se3='maybe': expected bool"),
    (["method=dprism", "method.preset=gpu"], "unknown preset 'gpu'"),
    (["method=dprism", "method.seed=abc"], "train.seed='abc': expected a whole number"),
]


@pytest.mark.parametrize("args,message", EVALUATE_CASES, ids=[c[1][:30] for c in EVALUATE_CASES])
def test_evaluate_bad_input(tiny_door, tmp_path, args, message):
    results = tmp_path / "results"
    proc = _evaluate(*args, f"data_dir={tiny_door.parent}", f"results_dir={results}", f"work_dir={tmp_path / 'runs'}",
                     "progress=false")
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr and proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr
    assert not results.exists()


def test_evaluate_refuses_to_overwrite_a_result_from_another_dataset(tiny_door, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(tiny_door, data / "door")
    common = [f"data_dir={data}", f"results_dir={tmp_path / 'results'}", "progress=false", "metrics=[tracking]",
              "tracking.n_points=200", "method=static"]
    assert _evaluate(*common).returncode == 0
    result = tmp_path / "results" / "static" / "door" / "metrics.json"
    assert _evaluate(*common).returncode == 0  # the same dataset: rescoring is fine
    first = result.read_bytes()
    meta = data / "door" / "meta.json"
    meta.write_text(meta.read_text().replace('"seed": 0', '"seed": 7', 1))  # another build
    proc = _evaluate(*common)
    assert proc.returncode == 2 and "another dataset" in proc.stderr and "overwrite=true" in proc.stderr
    assert result.read_bytes() == first
    assert _evaluate(*common, "overwrite=true").returncode == 0
    assert json.loads(result.read_text())["sequence"]["fingerprint"] != json.loads(first)["sequence"]["fingerprint"]


def test_export_queries_bad_input(tiny_door, tmp_path, capsys):
    out = tmp_path / "q"
    base = [f"data_dir={tiny_door.parent}", f"out={out}"]
    for args, message in ((["object=dor"], "did you mean door"), (["object=door", "canonical_index=50"], "canonical_index"),
                          (["object=door", "n_points=0"], "n_points >= 1"), (["object=door", "camera_path=orbit"], "door-orbit")):
        assert queries_main(base + args) == 2
        assert message in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert queries_main([f"data_dir={tiny_door.parent}", "object=door", f"out={blocker / 'sub'}"]) == 2
    assert "cannot write" in capsys.readouterr().err
    assert not out.exists()


def test_leaderboard_bad_input(tmp_path, capsys):
    assert leaderboard_main([f"results_dir={tmp_path / 'none'}"]) == 2
    assert "no results folder" in capsys.readouterr().err
    bad = tmp_path / "results" / "static" / "door"
    bad.mkdir(parents=True)
    (bad / "metrics.json").write_text("{not json")
    assert leaderboard_main([f"results_dir={tmp_path / 'results'}"]) == 2
    assert "static/door/metrics.json: not valid JSON" in capsys.readouterr().err
    (bad / "metrics.json").write_text(json.dumps({"method": "static"}))
    assert leaderboard_main([f"results_dir={tmp_path / 'results'}"]) == 2
    assert "needs method, object and metrics" in capsys.readouterr().err
    assert _files(tmp_path / "results") == ["static", "static/door", "static/door/metrics.json"]


def test_leaderboard_refuses_results_from_two_builds_of_one_sequence(tmp_path, capsys):
    results = tmp_path / "results"
    for method, fp in (("static", "aaaa"), ("rigid", "bbbb")):
        folder = results / method / "door"
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text(json.dumps({
            "method": method, "object": "door", "camera_path": "hemisphere", "metrics": {"EPE": 0.1},
            "sequence": {"name": "door", "fingerprint": fp}}))
    assert leaderboard_main([f"results_dir={results}"]) == 2
    err = capsys.readouterr().err
    assert "door (hemisphere): results from 2 different datasets" in err and "data_dir=" in err
    assert not (results / "leaderboard.csv").exists()


def test_nan_tracks_file_is_named(tiny_door, tmp_path):
    bad = tmp_path / "tracks.npz"
    np.savez(bad, times=np.linspace(0, 1, 8), points=np.full((8, 5, 3), np.nan))
    proc = _evaluate("method=tracks", f"method.path={bad}", "object=door", f"data_dir={tiny_door.parent}",
                     f"results_dir={tmp_path / 'results'}", "metrics=[tracking]", "progress=false")
    assert proc.returncode == 2 and "tracks.npz" in proc.stderr and "NaN" in proc.stderr
    assert not (tmp_path / "results").exists()


@pytest.mark.parametrize("text,message", [
    ('{"method": "static", "object": "door", "metrics": {"EPE": NaN}}', "metric EPE is nan, not a finite number"),
    ('{"method": "static", "object": "door", "metrics": {"EPE": Infinity}}', "metric EPE is inf"),
    ('{"method": "static", "object": "door", "metrics": {"EPE": "0.1"}}', "metric EPE is '0.1'"),
    ('{"method": "static", "object": "door", "metrics": {"delta_010": 0.5}}', "unknown metric 'delta_010'; did you mean delta_0.10"),
])
def test_leaderboard_refuses_a_non_finite_or_unknown_metric_by_name(tmp_path, capsys, text, message):
    bad = tmp_path / "results" / "static" / "door"
    bad.mkdir(parents=True)
    (bad / "metrics.json").write_text(text)
    assert leaderboard_main([f"results_dir={tmp_path / 'results'}"]) == 2
    err = capsys.readouterr().err
    assert "static/door/metrics.json" in err and message in err
    assert not (tmp_path / "results" / "leaderboard.csv").exists()


def _copy_with_train_frames(tiny_door, tmp_path, reorder) -> Path:
    copy = tmp_path / "data" / "door"
    shutil.copytree(tiny_door, copy)
    path = copy / "transforms_train.json"
    data = json.loads(path.read_text())
    data["frames"] = reorder(data["frames"])
    path.write_text(json.dumps(data))
    return copy


@pytest.mark.parametrize("reorder,frame", [
    (lambda f: f[::-1], 1),  # listed in reverse
    (lambda f: f[:2] + [f[3], f[2]] + f[4:], 3),  # two times swapped
    (lambda f: f[:3] + [{**f[3], "time": f[2]["time"]}] + f[4:], 3),  # one time repeated
], ids=["reversed", "swapped", "repeated"])
def test_train_frames_out_of_time_order_are_refused_before_scoring(tiny_door, tmp_path, reorder, frame):
    copy = _copy_with_train_frames(tiny_door, tmp_path, reorder)
    proc = _evaluate("method=oracle", "object=door", f"data_dir={copy.parent}", f"results_dir={tmp_path / 'results'}",
                     "metrics=[tracking]", "progress=false")
    assert proc.returncode == 2
    assert "transforms_train.json" in proc.stderr and f"frame {frame} " in proc.stderr
    assert "strictly increasing time" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "results").exists()


def _gt_tracks(root: Path) -> tuple[np.ndarray, np.ndarray]:
    from dynprim_bench.harness import TrackingConfig
    from dynprim_bench.metrics import tracking
    from dynprim_bench.sequence import load_sequence

    seq, cfg = load_sequence(root), TrackingConfig()
    fi, bary = tracking.sample_surface(seq.gt_vertices[0], seq.gt_faces, cfg.n_points, cfg.seed)
    return seq.times, tracking.points_on_mesh(seq.gt_vertices, seq.gt_faces, fi, bary)


@pytest.mark.parametrize("change,message", [
    (lambda t, p: (t * 0.5, p), "the tracks' times cover [0, 0.5], the GT's [0, 1]"),
    (lambda t, p: (t[:4], p[:4]), "the tracks' times cover [0, 0.4286]"),
    (lambda t, p: (t, np.round(p * 1000).astype(np.int32)), "points are int32"),
    (lambda t, p: (t, p.astype(np.float16)), "points are float16"),
], ids=["times-halved", "times-cut", "int32", "float16"])
def test_a_tracks_file_that_would_score_wrong_is_refused_by_name(tiny_door, tmp_path, change, message):
    times, points = change(*_gt_tracks(tiny_door))
    path = tmp_path / "tracks.npz"
    np.savez(path, times=times, points=points)
    proc = _evaluate("method=tracks", f"method.path={path}", "object=door", f"data_dir={tiny_door.parent}",
                     f"results_dir={tmp_path / 'results'}", "metrics=[tracking]", "progress=false")
    assert proc.returncode == 2 and "tracks.npz" in proc.stderr and message in proc.stderr, proc.stderr
    assert not (tmp_path / "results").exists()


def test_gt_tracks_in_a_tracks_file_score_zero(tiny_door, tmp_path):
    times, points = _gt_tracks(tiny_door)
    path = tmp_path / "tracks.npz"
    np.savez(path, times=times, points=points)
    proc = _evaluate("method=tracks", f"method.path={path}", "object=door", f"data_dir={tiny_door.parent}",
                     f"results_dir={tmp_path / 'results'}", "metrics=[tracking]", "progress=false")
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((tmp_path / "results" / "tracks" / "door" / "metrics.json").read_text())["metrics"]
    assert metrics["EPE"] == pytest.approx(0.0, abs=1e-9) and metrics["delta_0.05"] == 1.0


def test_the_small_clis_refuse_an_unknown_or_mistyped_option_before_any_work(tmp_path, capsys, monkeypatch):
    from dynprim_bench.summary import main as summary_main
    from dynprim_bench.view import main as view_main

    monkeypatch.chdir(tmp_path)  # a typo must not write into the current directory's results/ or queries/
    cases = [
        (leaderboard_main, ["result_dir=elsewhere"], "unknown option 'result_dir'; did you mean results_dir"),
        (leaderboard_main, ["paper=maybe"], "paper='maybe': expected bool"),
        (queries_main, ["object=door", "n_point=100"], "unknown option 'n_point'; did you mean n_points"),
        (queries_main, ["object=door", "n_points=abc"], "n_points='abc': expected int"),
        (queries_main, ["object=door", "seed=-1"], "seed must be >= 0"),
        (summary_main, ["metod=rigid"], "unknown option 'metod'; did you mean method"),
        (view_main, ["port=abc"], "port='abc': expected int"),
        (view_main, ["port=-1"], "port=-1: a TCP port is 1-65535"),
        (leaderboard_main, ["results_dir"], "'results_dir' is not key=value"),
    ]
    for main, args, message in cases:
        assert main(args) == 2, args
        assert message in capsys.readouterr().err, args
    assert _files(tmp_path) == []
