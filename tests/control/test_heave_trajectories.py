"""Trajectories that carry a plate height: the ``:heave=`` suffix and the ``heave_mm`` column.

Reference values at known times from the closed forms (a held offset, a sine's value, rate
and acceleration; a straight line between waypoints), the stroke and speed limits of the
rig file enforced with one-line errors, and every 2D spec untouched (no height at all).
"""

import math

import pytest
from cli_in_process import run_main

from ballplate.control.trajectories import parse_trajectory
from ballplate.core.config import from_dict, load_rig
from ballplate.core.errors import TrajectoryError

RIG = load_rig("default")
H0 = RIG.geometry.home_height


def test_a_2d_spec_asks_for_no_height():
    for spec in ("circle:80:4", "hold:30,-20", "step:100,0", "square:60:8", "figure8:100:6"):
        ref = parse_trajectory(spec, RIG).reference(1.3)
        assert ref.heave is None and ref.vheave == 0.0 and ref.aheave == 0.0


def test_a_held_heave_is_the_home_height_plus_the_offset_at_every_time():
    traj = parse_trajectory("hold:30,-20:heave=-4", RIG)
    for t in (0.0, 0.7, 12.0):
        ref = traj.reference(t)
        assert ref.heave == pytest.approx(H0 - 0.004, abs=1e-15) and ref.vheave == 0.0 and ref.aheave == 0.0
        assert (ref.x, ref.y) == (0.030, -0.020)


def test_a_sine_heave_at_known_times_and_the_pattern_under_it_unchanged():
    """heave = H0 + 5 mm + 3 mm sin(2 pi t): 5, 8, 5, 2 mm at t = 0, 1/4, 1/2, 3/4 s; rate 6 pi mm/s at 0."""
    traj = parse_trajectory("circle:80:4:heave=5,3,1", RIG)
    plain = parse_trajectory("circle:80:4", RIG)
    w = 2.0 * math.pi
    for t, mm in ((0.0, 5.0), (0.25, 8.0), (0.5, 5.0), (0.75, 2.0), (1.0, 5.0)):
        ref = traj.reference(t)
        assert ref.heave == pytest.approx(H0 + mm / 1000.0, abs=1e-12)
        base = plain.reference(t)
        assert (ref.x, ref.y, ref.vx, ref.vy, ref.ax, ref.ay) == (base.x, base.y, base.vx, base.vy, base.ax, base.ay)
    assert traj.reference(0.0).vheave == pytest.approx(0.003 * w, abs=1e-15)
    assert traj.reference(0.25).vheave == pytest.approx(0.0, abs=1e-15)
    assert traj.reference(0.25).aheave == pytest.approx(-0.003 * w * w, abs=1e-12)
    assert traj.period == 4.0
    # the rate and acceleration are the height's own derivatives
    for t in (0.1, 0.63):
        d = 1e-6
        up, down, mid = traj.reference(t + d), traj.reference(t - d), traj.reference(t)
        assert mid.vheave == pytest.approx((up.heave - down.heave) / (2 * d), abs=1e-8)
        assert mid.aheave == pytest.approx((up.vheave - down.vheave) / (2 * d), abs=1e-6)


def test_waypoints_with_a_heave_column_are_linear_in_height_too(tmp_path):
    path = tmp_path / "lift.csv"
    path.write_text("t_s,x_mm,y_mm,heave_mm\n0,0,0,0\n2,40,0,6\n3,40,20,-2\n")
    traj = parse_trajectory(f"csv:{path}", RIG)
    for t, mm, rate in ((-1.0, 0.0, 0.0), (0.5, 1.5, 3.0), (2.0, 6.0, -8.0), (2.25, 4.0, -8.0), (9.0, -2.0, 0.0)):
        ref = traj.reference(t)
        assert ref.heave == pytest.approx(H0 + mm / 1000.0, abs=1e-12), t
        assert ref.vheave == pytest.approx(rate / 1000.0, abs=1e-12), t
    assert traj.reference(0.5).x == pytest.approx(0.010, abs=1e-12)
    # without the column the same file is 2D
    flat = tmp_path / "flat.csv"
    flat.write_text("t_s,x_mm,y_mm\n0,0,0\n2,40,0\n")
    assert parse_trajectory(f"csv:{flat}", RIG).reference(1.0).heave is None


def test_the_stroke_limit_admits_exactly_the_limit_and_refuses_past_it():
    rig = from_dict({"loop": {"max_heave_mm": 8.0}})
    assert parse_trajectory("hold:0,0:heave=8", rig).reference(0.0).heave == pytest.approx(H0 + 0.008, abs=1e-15)
    assert parse_trajectory("hold:0,0:heave=3,5,1", rig).reference(0.25).heave == pytest.approx(H0 + 0.008, abs=1e-12)
    for spec in ("hold:0,0:heave=8.1", "hold:0,0:heave=-9", "circle:80:4:heave=4,4.5,0.5"):
        with pytest.raises(TrajectoryError, match="loop.max_heave_mm allows 8 mm") as err:
            parse_trajectory(spec, rig)
        assert "\n" not in str(err.value)


def test_the_heave_speed_limit_is_the_sines_peak_rate():
    rig = from_dict({"loop": {"max_heave_mm": 10.0, "max_heave_speed_mm_s": 50.0}})
    # 5 mm at 50 / (2 pi 5) Hz peaks at exactly 50 mm/s; a little faster is refused
    parse_trajectory(f"hold:0,0:heave=0,5,{50.0 / (2 * math.pi * 5):.12f}", rig)
    with pytest.raises(TrajectoryError, match=r"31\.4 mm/s.*loop.max_heave_speed_mm_s allows 10 mm/s"):
        parse_trajectory("hold:0,0:heave=0,5,1", from_dict({"loop": {"max_heave_speed_mm_s": 10.0}}))
    with pytest.raises(TrajectoryError, match="max_heave_speed_mm_s"):
        parse_trajectory("hold:0,0:heave=0,5,1.6", rig)


def test_a_waypoint_file_too_fast_or_too_far_in_height_is_refused(tmp_path):
    fast = tmp_path / "fast.csv"
    fast.write_text("t_s,x_mm,y_mm,heave_mm\n0,0,0,0\n0.05,0,0,6\n")  # 120 mm/s
    with pytest.raises(TrajectoryError, match="120.0 mm/s"):
        parse_trajectory(f"csv:{fast}", RIG)
    far = tmp_path / "far.csv"
    far.write_text("t_s,x_mm,y_mm,heave_mm\n0,0,0,0\n5,0,0,-12\n")
    with pytest.raises(TrajectoryError, match="12.0 mm from its home height"):
        parse_trajectory(f"csv:{far}", RIG)
    with pytest.raises(TrajectoryError, match="heave_mm column already"):
        parse_trajectory(f"csv:{far}:heave=1", RIG)


@pytest.mark.parametrize("spec, words", [
    ("circle:80:4:heave=5,3", "heave H_MM or H_MM,A_MM,HZ"),
    ("circle:80:4:heave=abc", "heave H_MM"),
    ("circle:80:4:heave=nan", "finite"),
    ("circle:80:4:heave=0,-1,1", "amplitude must be >= 0"),
    ("circle:80:4:heave=0,1,0", "frequency positive"),
    ("heave=5:circle:80:4", "goes last"),
    ("circle:80:heave=5:4", "goes last"),
])
def test_a_malformed_heave_term_is_a_one_line_error(spec, words):
    with pytest.raises(TrajectoryError, match=words.replace("(", r"\(").replace(")", r"\)")) as err:
        parse_trajectory(spec, RIG)
    assert "\n" not in str(err.value)


def test_the_cli_refuses_a_stroke_past_the_limit_with_exit_2_and_one_line(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # through main() in this process: tests/cli/test_balance_sim.py runs a process
    code, _, err = run_main(["balance", "--sim", "--duration", "0.2", "--trajectory", "circle:80:4:heave=30"])
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "loop.max_heave_mm" in lines[0] and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_heave_the_steppers_cannot_accelerate_for_is_refused():
    """10 mm at 1.5 Hz asks 0.89 m/s^2; 30000 steps/s^2 over ~40.7 steps/mm at the stroke's top give 0.74."""
    assert parse_trajectory("circle:80:4:heave=0,5,1.5", RIG).peak_heave_accel() == pytest.approx(
        0.005 * (2 * math.pi * 1.5) ** 2)
    with pytest.raises(TrajectoryError, match=r"0\.89 m/s\^2, stepper.max_accel_steps_s2 30000 gives 0\.7\d m/s\^2"):
        parse_trajectory("circle:80:4:heave=0,10,1.5", RIG)
    # the paper's steppers (3500 steps/s^2) refuse even a 3 mm / 1 Hz sine (0.12 m/s^2)
    with pytest.raises(TrajectoryError, match="stepper.max_accel_steps_s2 3500"):
        parse_trajectory("hold:0,0:heave=5,3,1", load_rig("paper"))
    assert parse_trajectory("hold:0,0:heave=5", load_rig("paper")).reference(1.0).heave == pytest.approx(H0 + 0.005)


def test_a_heave_past_the_steppers_speed_or_the_travel_is_refused_in_one_line():
    fast = from_dict({"loop": {"max_heave_mm": 15.0, "max_heave_speed_mm_s": 400.0}})
    with pytest.raises(TrajectoryError, match=r"188\.5 mm/s, stepper.max_speed_steps_s 6000 follows 14\d\.\d mm/s"):
        parse_trajectory("hold:0,0:heave=0,10,3", fast)
    short = from_dict({"loop": {"max_heave_mm": 15.0}, "stepper": {"max_angle_deg": 40.0}})
    with pytest.raises(TrajectoryError, match=r"-2\.0\.\.\+14\.0 mm about home, the level plate reaches only "
                                              r"-15\.0\.\.\+1\d\.\d mm on this rig") as err:
        parse_trajectory("hold:0,0:heave=6,8,0.5", short)
    assert "\n" not in str(err.value)
    parse_trajectory("hold:0,0:heave=-6,8,0.5", short)  # the bottom of the stroke is still there
