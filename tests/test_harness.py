import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dynprim_bench import adapters
from dynprim_bench.adapters import Method, make_method
from dynprim_bench.errors import PredictionError, SequenceError, UnknownMethodError
from dynprim_bench.harness import MeshConfig, RenderConfig, TrackingConfig, evaluate
from dynprim_bench.leaderboard import build_leaderboard
from dynprim_bench.sequence import load_sequence

FAST = dict(tracking_cfg=TrackingConfig(n_points=2000), mesh_cfg=MeshConfig(cd_samples=2000, emd_samples=256, n_jobs=1),
            render_cfg=RenderConfig(lpips=[]))


def score(seq, method, metrics=("tracking", "mesh", "render")):
    method.fit(seq, None)
    return evaluate(seq, method, list(metrics), progress=False, **FAST)


def test_sequence_loads_with_gt(tiny_door):
    seq = load_sequence(tiny_door)
    assert seq.gt_vertices.shape[0] == 8 and seq.gt_faces.shape[1] == 3
    assert seq.part_names == ["frame", "leaf"] and len(seq.part_labels) == seq.gt_vertices.shape[1]
    assert len(seq.splits["test"]) == 2 and seq.splits["train"].intrinsics[0, 0] > 0
    assert seq.splits["train"].rgba(0).shape == (64, 64, 4)


@pytest.fixture
def door_copy(tiny_door, tmp_path):
    return Path(shutil.copytree(tiny_door, tmp_path / "door"))


def test_missing_frame_is_named(door_copy):
    (door_copy / "train" / "r_003.png").unlink()
    with pytest.raises(SequenceError, match=r"frame 3 image .*r_003.png is missing"):
        load_sequence(door_copy)


def test_changed_faces_are_named(door_copy):
    import trimesh
    m = trimesh.load(door_copy / "gt" / "mesh_002.ply", process=False)
    m.faces = m.faces[:, [0, 2, 1]]
    m.export(door_copy / "gt" / "mesh_002.ply")
    with pytest.raises(SequenceError, match=r"mesh_002.ply: faces differ"):
        load_sequence(door_copy)


def test_time_outside_unit_interval_is_named(door_copy):
    path = door_copy / "transforms_train.json"
    data = json.loads(path.read_text())
    data["frames"][5]["time"] = 1.5
    path.write_text(json.dumps(data))
    with pytest.raises(SequenceError, match=r"transforms_train.json: frame 5 .* time 1.5 outside"):
        load_sequence(door_copy)


def test_unknown_schema_is_named(door_copy):
    meta = json.loads((door_copy / "meta.json").read_text())
    meta["schema_version"] = "9.9"
    (door_copy / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(SequenceError, match="schema_version '9.9' unknown"):
        load_sequence(door_copy)


def test_oracle_scores_perfectly_everywhere(tiny_door):
    res = score(load_sequence(tiny_door), make_method("oracle"))
    m = res.metrics
    assert m["EPE"] == 0.0 and m["delta_0.05"] == 1.0 and m["delta_0.10"] == 1.0
    assert m["CD_d_1e-3"] == 0.0 and m["EMD_d"] == 0.0
    assert m["PSNR"] == pytest.approx(100.0) and m["SSIM"] == pytest.approx(1.0)
    assert set(res.extra["per_part_EPE"]) == {"frame", "leaf"}


def test_static_and_rigid_calibrate(tiny_door):
    seq = load_sequence(tiny_door)
    static = score(seq, make_method("static"), ["tracking", "mesh"])
    rigid = score(seq, make_method("rigid", n_samples=3000), ["tracking", "mesh"])
    assert static.per_frame["EPE"][0] == 0.0 and static.metrics["EPE"] > 0.05
    assert static.extra["per_part_EPE"]["frame"] == 0.0  # the frame does not move
    assert rigid.metrics["EPE"] < static.metrics["EPE"]
    assert "PSNR" not in static.metrics  # render not asked


def test_mesh_scores_name_the_emd_solver_and_its_certified_bound(tiny_door):
    from dynprim_bench.errors import BenchmarkError
    from dynprim_bench.metrics import emd_auction

    seq = load_sequence(tiny_door)
    method = make_method("rigid")
    method.fit(seq, None)
    runs = {}
    for solver in (["auction"] if emd_auction.available() else []) + ["pot"]:
        cfg = MeshConfig(cd_samples=500, emd_samples=256, n_jobs=1, emd_solver=solver)
        runs[solver] = evaluate(seq, method, ["mesh"], FAST["tracking_cfg"], cfg, FAST["render_cfg"], progress=False)
    assert runs["pot"].extra["mesh"]["emd_solver"].startswith("POT") and runs["pot"].extra["mesh"]["emd_bound"] == 0.0
    if "auction" in runs:
        bound = runs["auction"].extra["mesh"]["emd_bound"]
        assert runs["auction"].extra["mesh"]["emd_solver"].startswith("auction") and 0.0 <= bound <= 1e-9
        pot, auction = runs["pot"].per_frame["EMD_d"], runs["auction"].per_frame["EMD_d"]
        assert (pot[1:] > 0.01).all() and (auction >= pot - 1e-12).all() and (auction <= pot + bound + 1e-12).all()
    with pytest.raises(BenchmarkError, match="unknown mesh.emd_solver 'simplex'"):
        evaluate(seq, method, ["mesh"], FAST["tracking_cfg"], MeshConfig(emd_solver="simplex", n_jobs=1), FAST["render_cfg"], progress=False)


def test_auto_emd_solver_falls_back_to_pot_where_the_auction_does_not_build(monkeypatch):
    from dynprim_bench import harness
    from dynprim_bench.errors import BenchmarkError
    from dynprim_bench.metrics import emd_auction

    monkeypatch.setattr(emd_auction, "available", lambda: False)
    assert harness.resolve_emd_solver("auto") == "pot" and harness.resolve_emd_solver("lsa") == "lsa"
    with pytest.raises(BenchmarkError, match="mesh.emd_solver=auction: the compiled solver did not build"):
        harness.resolve_emd_solver("auction")


def test_metrics_a_method_cannot_answer_are_not_applicable(tiny_door):
    res = score(load_sequence(tiny_door), make_method("static"))
    assert res.metrics["PSNR"] is None and "does not render" in res.not_applicable["PSNR"]


class _Bad(Method):
    name = "bad"

    def __init__(self, answer, **kw):
        super().__init__(**kw)
        self.answer = answer

    def track(self, query, times):
        return self.answer(query, times)

    def meshes(self, times):
        n = 4
        return [np.zeros((n + (i % 2), 3)) for i in range(len(times))], np.array([[0, 1, 2]])


def test_nan_and_wrong_shape_predictions_are_rejected(tiny_door):
    seq = load_sequence(tiny_door)

    def nan(q, t):
        out = np.zeros((len(t),) + q.points.shape)
        out[3, 7, 1] = np.nan
        return out

    with pytest.raises(PredictionError, match=r"'bad': track\(\) holds 1 NaN"):
        score(seq, _Bad(nan), ["tracking"])
    with pytest.raises(PredictionError, match=r"track\(\) has shape \(8, 2000\), expected \(8, 2000, 3\)"):
        score(seq, _Bad(lambda q, t: np.zeros((len(t), len(q.points)))), ["tracking"])


def test_inconsistent_mesh_sequence_is_not_scored_on_cd(tiny_door):
    res = score(load_sequence(tiny_door), _Bad(lambda q, t: None), ["mesh"])
    assert res.metrics["CD_d_1e-3"] is None and "not a consistent mesh sequence" in res.not_applicable["EMD_d"]


def test_registry_suggests_and_finds_entry_points(monkeypatch):
    with pytest.raises(UnknownMethodError, match="did you mean oracle"):
        make_method("oracel")

    class EP:
        name = "mymethod"

        def load(self):
            return _Bad

    monkeypatch.setattr(adapters, "entry_points", lambda group: [EP()] if group == adapters.ENTRY_POINT_GROUP else [])
    assert "mymethod" in adapters.available_methods()
    assert isinstance(make_method("mymethod", answer=None), _Bad)
    with pytest.raises(ValueError, match="already registered"):
        adapters.register_method("oracle", _Bad)


def test_general_dnerf_scene_scores_rendering_only(tiny_door, tmp_path):
    scene = Path(shutil.copytree(tiny_door, tmp_path / "humanoid"))
    shutil.rmtree(scene / "gt")
    (scene / "meta.json").unlink()
    seq = load_sequence(scene)
    assert not seq.has_gt
    res = score(seq, make_method("oracle"))
    assert res.metrics["PSNR"] == pytest.approx(100.0)
    assert res.metrics["EPE"] is None and "no GT meshes" in res.not_applicable["CD_d_1e-3"]


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "dynprim_bench.evaluate", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_end_to_end_and_leaderboard(tiny_door, tmp_path):
    data, results = tiny_door.parent, tmp_path / "results"
    common = [f"data_dir={data}", f"results_dir={results}", f"work_dir={tmp_path / 'runs'}", "progress=false",
              "tracking.n_points=2000", "mesh.emd_samples=128", "mesh.cd_samples=1000", "render.lpips=[]"]
    proc = _cli("method=oracle", "object=door", *common)
    assert proc.returncode == 0, proc.stderr
    record = json.loads((results / "oracle" / "door" / "metrics.json").read_text())
    assert record["metrics"]["EPE"] == 0.0 and record["mesh"]["emd_samples"] == 128
    assert record["config"]["mesh"]["emd_solver"] == "auto" and record["mesh"]["emd_bound"] == 0.0  # oracle: every sample shared
    assert record["versions"]["numpy"] == np.__version__
    assert record["machine"]["cores"] == os.cpu_count() and record["machine"]["cpu"]  # D-Prism's numbers move with the CPU
    assert (results / "oracle" / "door" / "per_frame.csv").read_text().startswith("frame,time,EPE")
    assert (results / "oracle" / "door" / "per_frame.png").stat().st_size > 1000
    assert (results / "oracle" / "door" / "plan_view.png").stat().st_size > 1000  # oracle gives meshes
    table = build_leaderboard(results)
    ours = table[table.source == "dynprim-bench"]
    assert set(ours.metric) >= {"EPE", "CD_d_1e-3", "EMD_d", "PSNR"}
    assert (table.source == "paper").sum() == 180
    epe = table[(table.metric == "EPE")]
    assert epe.higher_is_better.eq(False).all()


def test_leaderboard_shows_not_applicable_metrics_with_their_reason(tmp_path):
    from dynprim_bench.leaderboard import markdown
    for method, value, reasons in (("oracle", 0.0, {}), ("rigid", None, {"joint_axis_err_deg": "rigid gives no joints"})):
        folder = tmp_path / method / "door"
        folder.mkdir(parents=True)
        record = {"method": method, "object": "door", "camera_path": "hemisphere",
                  "metrics": {"joint_axis_err_deg": value, "EPE": None}, "not_applicable": reasons}
        (folder / "metrics.json").write_text(json.dumps(record))
    table = build_leaderboard(tmp_path, include_paper=False)
    assert set(table.metric) == {"joint_axis_err_deg"}  # EPE was not scored (null without a reason): no row
    rigid = table[table.method == "rigid"].iloc[0]
    assert np.isnan(rigid.value) and rigid.note == "rigid gives no joints"
    assert table[table.method == "oracle"].iloc[0].value == 0.0
    text = markdown(table)
    assert "| dynprim-bench | rigid    |      – |" in text
    assert "- rigid: rigid gives no joints (door)" in text


def test_method_seed_overrides_the_evaluate_seed_only_for_the_method(tiny_door, tmp_path):
    common = [f"data_dir={tiny_door.parent}", f"work_dir={tmp_path / 'runs'}", "progress=false",
              "metrics=[tracking]", "tracking.n_points=500", "seed=3"]
    for extra, method_seed in (([], 3), (["method.seed=7"], 7)):
        results = tmp_path / f"results{method_seed}"
        proc = _cli("method=oracle", "object=door", f"results_dir={results}", *common, *extra)
        assert proc.returncode == 0, proc.stderr
        config = json.loads((results / "oracle" / "door" / "metrics.json").read_text())["config"]
        assert config["method"]["seed"] == method_seed and config["seed"] == 3


def test_cli_bad_input_exits_2(tiny_door, tmp_path):
    proc = _cli("method=stattic", "object=door", f"data_dir={tiny_door.parent}")
    assert proc.returncode == 2 and "unknown method 'stattic'" in proc.stderr and "static" in proc.stderr
    proc = _cli("method=oracle", "object=door", f"data_dir={tmp_path / 'nowhere'}")
    assert proc.returncode == 2 and "no such sequence folder" in proc.stderr


def test_plan_view_marks_the_moving_part_and_names_a_missing_mesh(tiny_door, tmp_path):
    import imageio.v3 as iio
    import trimesh

    from dynprim_bench import plan_view
    from dynprim_bench.sequence import load_sequence
    seq = load_sequence(tiny_door)
    assert plan_view.moving_parts(seq).tolist() == [False, True]  # door frame, leaf
    assert plan_view.main_rotation_axis(seq) == 2  # the hinge is vertical (z up)
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    for f in (0, 7):
        trimesh.Trimesh(seq.gt_vertices[f], seq.gt_faces, process=False).export(meshes / f"mesh_{f:03d}.ply")
    out = plan_view.plan_view(seq, plan_view.meshes_from_folder(meshes, [0, 7]), tmp_path / "plan.png")
    assert iio.imread(out).shape[1] > iio.imread(out).shape[0]  # two panels side by side
    assert plan_view.main(["--data", str(tiny_door), "--meshes", str(meshes), "--frames", "0,3",
                           "--out", str(tmp_path / "x.png")]) == 2  # mesh_003.ply is missing
    assert not (tmp_path / "x.png").exists()


def test_resolving_static_imports_no_model_code():
    code = ("import sys; from dynprim_bench import evaluate; evaluate._register_configs({'static'}); "
            "from dynprim_bench.adapters import make_method; make_method('static'); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('method', 'torch')))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_threads_follow_omp_num_threads_and_are_recorded(monkeypatch):
    import torch

    from dynprim_bench import threads
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    before = torch.get_num_threads()
    try:
        info = threads.configure_threads()
        assert info["threads"] == 1 and info["source"] == "OMP_NUM_THREADS" and torch.get_num_threads() == 1
        from dynprim_bench.harness import MeshConfig, mesh_processes
        assert mesh_processes(MeshConfig()) == 1 and mesh_processes(MeshConfig(n_jobs=3)) == 3  # EMD frames follow threads
        info = threads.configure_threads(2)
        assert info["threads"] == 2 and info["source"] == "threads=" and torch.get_num_threads() == 2
        assert mesh_processes(MeshConfig()) == 2
        info = threads.configure_threads()  # a multirun's next job: the "2" written above is not the user's
        assert info["source"] == "available cores" and info["threads"] == threads.available_cores()
        monkeypatch.delenv("OMP_NUM_THREADS")
        info = threads.configure_threads()
        assert info["source"] == "available cores" and info["threads"] == threads.available_cores()
        assert "threads: " in threads.describe(info) and info["omp_wait_policy"]
    finally:
        torch.set_num_threads(before)
