"""The growing time window (train.grow_window): the warm-up sees the start, the main stage's frames
widen to all of them."""
import numpy as np

from conftest import tiny_trainer


def test_a_growing_window_warms_up_on_the_start_and_widens_to_every_frame_over_its_share_of_the_main_stage(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (4, 10, 0), grow_window=0.5, track_still=0.2)
    times = np.asarray(tr.data.times)
    bounds = {}
    for it in (0, 3, 4, 6, 9, 14):
        tr.iteration = it
        bounds[it] = tr.time_bound()
        assert all(times[tr.sample_frame()] <= bounds[it] + 1e-9 for _ in range(50))
    assert bounds[0] == bounds[3] == bounds[4] == 0.2  # the warm-up and the main stage's start: the start only
    assert abs(bounds[6] - (0.2 + 0.8 * 2 / 5)) < 1e-9  # 2 of the window's 5 iterations
    assert bounds[9] == bounds[14] == 1.0
    tr.iteration = 9
    assert {tr.sample_frame() for _ in range(200)} == set(range(len(times)))
    every_frame = tiny_trainer(tiny_door, tmp_path / "plain", (4, 10, 0), track_still=0.2, grow_window=0.0)
    assert every_frame.time_bound() == 1.0


def test_l_trans_is_skipped_at_weight_zero(tiny_door, tmp_path):
    # L_trans at the paper's weight (the cpu preset has it off)
    assert "trans" in tiny_trainer(tiny_door, tmp_path / "a", (0, 10, 0), loss={"trans": 0.5}).losses(0)
    assert "trans" not in tiny_trainer(tiny_door, tmp_path / "b", (0, 10, 0)).losses(0)


def test_window_front_draws_its_share_from_the_newest_frames_of_the_growing_window(tiny_door, tmp_path):
    tr = tiny_trainer(tiny_door, tmp_path / "run", (4, 10, 0), grow_window=0.5, track_still=0.2,
                      window_front=1.0, window_front_width=0.3)
    times = np.asarray(tr.data.times)
    tr.iteration = 6  # bound 0.52: every draw from (0.22, 0.52]
    bound = tr.time_bound()
    drawn = {tr.sample_frame() for _ in range(200)}
    assert drawn == set(np.flatnonzero((times > bound - 0.3) & (times <= bound)))
    tr.iteration = 9  # the window is whole: draws are uniform again
    assert {tr.sample_frame() for _ in range(300)} == set(range(len(times)))
    half = tiny_trainer(tiny_door, tmp_path / "half", (4, 10, 0), grow_window=0.5, track_still=0.2,
                        window_front=0.5, window_front_width=0.3)
    half.iteration = 6
    old = sum(times[half.sample_frame()] <= bound - 0.3 for _ in range(2000)) / 2000
    share_old = np.mean(times[times <= bound] <= bound - 0.3)
    assert abs(old - 0.5 * share_old) < 0.05  # half the draws are uniform over the window


def test_window_front_leaves_the_warm_up_draws_alone(tiny_door, tmp_path):
    plain = tiny_trainer(tiny_door, tmp_path / "plain", (4, 10, 0), grow_window=0.5, track_still=0.5, window_front=0.0)
    front = tiny_trainer(tiny_door, tmp_path / "front", (4, 10, 0), grow_window=0.5, track_still=0.5,
                         window_front=1.0, window_front_width=0.1)
    plain.iteration = front.iteration = 2  # warm-up: frames t <= 0.5, uniform, the same random numbers
    assert [plain.sample_frame() for _ in range(50)] == [front.sample_frame() for _ in range(50)]
