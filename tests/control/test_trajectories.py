"""Trajectory specs: parsing, geometry, feed-forward consistency, and one-line errors."""

import math

import pytest

from ballplate.control.trajectories import parse_trajectory, reference_of, usable_radius
from ballplate.core.config import load_rig
from ballplate.core.errors import BallplateError, TrajectoryError

RIG = load_rig("default")


def numeric_derivative(traj, t, h=1e-5):
    a, b = traj.reference(t - h), traj.reference(t + h)
    return (b.x - a.x) / (2 * h), (b.y - a.y) / (2 * h), (b.vx - a.vx) / (2 * h), (b.vy - a.vy) / (2 * h)


@pytest.mark.parametrize("spec", ["circle:80:4", "figure8:100:6", "circle:50:3:20,-10", "figure8:60:5:10,10"])
def test_smooth_patterns_have_consistent_velocity_and_acceleration(spec):
    traj = parse_trajectory(spec, RIG)
    for t in (0.1, 0.77, 1.9, 3.3):
        r = traj.reference(t)
        vx, vy, ax, ay = numeric_derivative(traj, t)
        assert (r.vx, r.vy) == pytest.approx((vx, vy), abs=1e-6)
        assert (r.ax, r.ay) == pytest.approx((ax, ay), abs=1e-5)


def test_circle_geometry_and_period():
    traj = parse_trajectory("circle:80:4", RIG)
    for t in (0.0, 0.5, 1.3, 2.9):
        r = traj.reference(t)
        assert math.hypot(r.x, r.y) == pytest.approx(0.08)
        assert math.hypot(r.vx, r.vy) == pytest.approx(0.08 * 2 * math.pi / 4)
    assert traj.reference(1.0).y == pytest.approx(0.08)  # counter-clockwise: a quarter turn
    assert traj.reference(4.0).x == pytest.approx(traj.reference(0.0).x)


def test_hold_and_step():
    h = parse_trajectory("hold:30,-20", RIG).reference(5.0)
    assert (h.x, h.y, h.vx) == pytest.approx((0.03, -0.02, 0.0))
    s = parse_trajectory("step:100,0:1.5", RIG)
    assert s.reference(1.4).x == 0.0 and s.reference(1.5).x == pytest.approx(0.1)


@pytest.mark.parametrize("spec,n", [("square:100:8", 4), ("triangle:100:6", 3), ("polygon:5:90:5", 5)])
def test_polygons_visit_vertices_at_constant_speed(spec, n):
    traj = parse_trajectory(spec, RIG)
    period = traj.period
    edge = period / n
    r0 = float(spec.split(":")[-2])
    for k in range(n):
        v = traj.reference(k * edge + 1e-9)
        ang = 2 * math.pi * k / n
        assert (v.x, v.y) == pytest.approx((r0 / 1000 * math.cos(ang), r0 / 1000 * math.sin(ang)), abs=1e-6)
    speeds = {round(math.hypot(traj.reference(t).vx, traj.reference(t).vy), 9)
              for t in (0.1, edge + 0.1, 2 * edge + 0.1)}
    assert len(speeds) == 1
    mid = traj.reference(edge / 2)
    assert math.hypot(mid.x, mid.y) < r0 / 1000  # edges cut inside the circle


def test_csv_waypoints_interpolate_and_hold(tmp_path):
    f = tmp_path / "w.csv"
    f.write_text("# a comment\nt_s,x_mm,y_mm\n0,0,0\n1,100,0\n3,100,50\n")
    traj = parse_trajectory(f"csv:{f}", RIG)
    assert traj.reference(-1).x == 0.0
    mid = traj.reference(0.5)
    assert (mid.x, mid.vx) == pytest.approx((0.05, 0.1))
    late = traj.reference(2.0)
    assert (late.x, late.y, late.vy) == pytest.approx((0.1, 0.025, 0.025))
    assert traj.reference(10).y == pytest.approx(0.05)


def test_the_plate_edge_is_the_limit():
    limit_mm = usable_radius(RIG) * 1000
    parse_trajectory(f"hold:{limit_mm - 0.5},0", RIG)
    with pytest.raises(TrajectoryError, match="plate allows"):
        parse_trajectory(f"hold:{limit_mm + 0.5},0", RIG)
    with pytest.raises(TrajectoryError, match="plate allows"):
        parse_trajectory("circle:150:4:60,0", RIG)


@pytest.mark.parametrize("spec", [
    "", "spiral:10:2", "circle:80", "circle:x:4", "circle:-80:4", "circle:80:0", "hold:1", "hold:a,b",
    "step:10,0:-1", "polygon:2:50:4", "polygon:3.5:50:4", "square:50", "circle:80:4:1", "hold:nan,0",
    "circle:150:0.5", "csv:/nonexistent/file.csv", "csv:", "circle:80:4:1,2:3",
])
def test_bad_specs_are_one_line_trajectory_errors(spec):
    with pytest.raises(TrajectoryError) as err:
        parse_trajectory(spec, RIG)
    assert isinstance(err.value, BallplateError) and "\n" not in str(err.value)


@pytest.mark.parametrize("content", ["x,y\n1,2\n", "t_s,x_mm,y_mm\n0,0,0\n0,1,1\n",
                                     "t_s,x_mm,y_mm\n0,0,zz\n", "t_s,x_mm,y_mm\n", "t_s,x_mm,y_mm\n0,500,0\n"])
def test_bad_waypoint_files(tmp_path, content):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    with pytest.raises(TrajectoryError):
        parse_trajectory(f"csv:{f}", RIG)


def test_tilt_limit_check_uses_the_rig():
    paper = load_rig("paper")
    parse_trajectory("circle:80:4", paper)
    with pytest.raises(TrajectoryError, match="tilt"):
        parse_trajectory("circle:100:1", paper)


def test_a_runs_reference_is_none_to_hold_the_centre_and_an_empty_spec_is_refused():
    assert reference_of(None, RIG) is None
    with pytest.raises(TrajectoryError, match="^--trajectory: empty spec"):
        reference_of("  ", RIG)
    r = reference_of("circle:80:4", RIG).reference(1.0)
    assert (r.x, r.y) == pytest.approx((0.0, 0.08))  # a quarter turn counter-clockwise from (80, 0) mm
