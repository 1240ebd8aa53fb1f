"""Every built-in controller, stepped along +-x, +-y and a diagonal and driven round a circle.

A sign error on one axis (a roll sign, a feed-forward sign) is invisible to a test that only
steps along +x; here each axis and each direction is exercised, and circle tracking is bounded.

The bounds are the worst value measured over seeds 3, 4 and 11 (default rig and plant; the
simulation is deterministic for a seed, so machine load does not matter) with a margin of about
1.5x; the test runs seed 3. pid-paper is the sketch's untuned PID: slow, noisy
and badly lagging on a circle, so its bounds are loose, but they still fail when an axis diverges.
"""

import numpy as np
import pytest

from ballplate.evaluation.simulate import run_sim
from ballplate.control.registry import builtin_controllers
from ballplate.control.trajectories import parse_trajectory
from ballplate.core.config import load_rig

DIRECTIONS = {"+x": (0.1, 0.0), "-x": (-0.1, 0.0), "+y": (0.0, 0.1), "-y": (0.0, -0.1), "diagonal": (0.07, -0.07)}

# controller: (final RMS over the last second, mm; overshoot, %; settling time, s; circle RMS, mm)
# measured worst over seeds 3/4/11 -> bound
BOUNDS = {
    "lqr": (0.6, 7.5, 2.5, 4.5),        # 0.30 mm, 4.97 %, 1.65 s (seed 3), 3.06 mm
    "lqr-rg": (1.2, 3.5, 3.0, 5.5),     # 0.67 mm, 1.92 %, 1.93 s, 3.68 mm
    "pid": (2.5, 4.5, 4.0, 4.5),        # 1.39 mm, 2.71 %, 2.67 s (seed 3), 2.87 mm
    "pid-paper": (20.0, 25.0, None, 110.0),  # 12.2 mm, 17.2 %, mostly never settles in 6 s, 92.6 mm
}


def error_mm(res, t_from: float) -> np.ndarray:
    t = res.array("t")
    e = np.hypot(res.array("truth_x") - res.array("ref_x"), res.array("truth_y") - res.array("ref_y"))
    return e[t >= t_from] * 1000.0


def final_rms_mm(res, duration: float) -> float:
    return float(np.sqrt(np.mean(error_mm(res, duration - 1.0) ** 2)))


def test_every_builtin_controller_has_bounds_here():
    assert {n for n, c in builtin_controllers().items() if c.task == "balance"} == set(BOUNDS)


@pytest.mark.parametrize("direction", list(DIRECTIONS))
@pytest.mark.parametrize("name", list(BOUNDS))
def test_a_100mm_step_in_each_direction_settles_near_the_centre(name, direction):
    final_bound, overshoot_bound, settle_bound, _ = BOUNDS[name]
    res = run_sim(load_rig(), name, duration=6.0, start_xy=DIRECTIONS[direction], seed=3)
    m = res.metrics
    assert not m["ball_lost"], res.stop
    assert final_rms_mm(res, 6.0) < final_bound
    assert m["overshoot_pct"] < overshoot_bound
    if settle_bound is not None:
        assert m["settling_time_s"] is not None and m["settling_time_s"] < settle_bound


@pytest.mark.parametrize("name", list(BOUNDS))
def test_an_80mm_circle_is_tracked_within_the_bound(name):
    rig = load_rig()
    res = run_sim(rig, name, duration=8.0, start_xy=(0.08, 0.0), seed=3,
                  trajectory=parse_trajectory("circle:80:4", rig))
    assert not res.metrics["ball_lost"], res.stop
    e = error_mm(res, 4.0)  # after the first lap's transient
    assert float(np.sqrt(np.mean(e ** 2))) < BOUNDS[name][3]
