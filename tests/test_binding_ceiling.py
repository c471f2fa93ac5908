"""The oracle bindings of benchmarks/dprism_binding_ceiling.py on a hand-made case."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from dprism_binding_ceiling import (candidate_tracks, ceiling_record, oracle_owners, part_oracle_owners,  # noqa: E402
                                    primitive_errors)


def test_per_point_and_per_part_oracles_pick_the_motions_that_explain_the_gt_tracks():
    times = np.array([0.0, 0.5, 1.0])
    poses = np.tile(np.eye(4), (3, 3, 1, 1))  # primitive 0 still, 1 moves +x by t, 2 (dead) -x by t
    poses[:, 1, 0, 3], poses[:, 2, 0, 3] = times, -times
    points = np.arange(15, dtype=float).reshape(5, 3)
    step = np.array([1.0, 0, 0])
    # part 0: points 0, 1 still; part 1: points 2, 3 move +x, point 4 -x (a part no one primitive explains)
    gt = np.stack([points + t * np.array([0, 0, 1, 1, -1])[:, None] * step for t in times])
    labels = np.array([0, 0, 1, 1, 1])
    alive = np.array([True, True, False])
    moved = candidate_tracks(poses, 0, points, np.array([0, 0, 1, 1, 0]))
    np.testing.assert_allclose(moved[2, 2], points[2] + step)
    # point 4: still (primitive 0) errs by 0.5 on average, +x by 1.0; the dead -x one is never used
    errors = primitive_errors(poses, 0, points, gt, alive)
    np.testing.assert_allclose(errors[:2, 4], [0.5, 1.0])
    assert np.isinf(errors[2]).all()
    assert oracle_owners(errors).tolist() == [0, 0, 1, 1, 0]
    # part 1 with primitive 1: errors 0, 0, 1.0 (mean 1/3); with primitive 0: 0.5, 0.5, 0.5
    assert part_oracle_owners(errors, labels).tolist() == [0, 0, 1, 1, 1]


def test_the_json_it_writes_names_the_build_the_way_a_metrics_record_does(tmp_path):
    from dynprim_bench.sequence import dataset_fingerprint

    folder = tmp_path / "door-orbit"
    folder.mkdir()
    (folder / "meta.json").write_text('{"schema_version": "1.0"}')
    rows = {"adapter": {"delta_0.10": 0.5}, "per_part_oracle": {"delta_0.10": 0.8}}
    out = ceiling_record(folder, 1000, rows)
    assert out["sequence"] == {"name": "door-orbit", "fingerprint": dataset_fingerprint(folder)}
    assert out["rows"] == {"adapter": {"delta_0.10": 0.5}, "per_part_oracle": {"delta_0.10": 0.8}}
    assert out["reads_gt"] is True and out["n_points"] == 1000
