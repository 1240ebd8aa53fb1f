"""Rig config: defaults are the paper's rig, profiles, and one-line errors naming the key."""

import subprocess
import sys

import pytest
from cli_in_process import run_main

from ballplate.core.config import load_rig
from ballplate.core.errors import ConfigError


def test_defaults_are_the_papers_rig():
    rig = load_rig()
    g, s = rig.geometry, rig.stepper
    assert (g.base_radius_mm, g.platform_radius_mm, g.rod_mm, g.crank_mm) == (125, 125, 100, 60)
    assert (g.height_offset_mm, g.home_height_mm, g.motor_origin_deg) == (77.69, 37.75, -2.24)
    assert (s.microsteps_per_rev, s.gear_ratio, s.max_speed_steps_s, s.max_accel_steps_s2) == (3200, 5.18, 6000, 30000)
    assert rig.ball.diameter_mm == 40 and rig.ball.accel_gain == pytest.approx(5 / 7)
    assert (rig.camera.width_px, rig.camera.height_px, rig.camera.fps, rig.camera.height_mm) == (316, 208, 60, 460)
    assert rig.control_period == pytest.approx(1 / 60)


def test_paper_profile_differs_only_where_the_sketch_does():
    d, p = load_rig("default"), load_rig("paper")
    assert p.stepper.max_speed_steps_s == 5000 and p.stepper.max_accel_steps_s2 == 3500
    assert p.control_period == pytest.approx(0.020)
    assert p.geometry == d.geometry and p.ball == d.ball and p.camera == d.camera


def test_hollow_ball_factor():
    from ballplate.core.config import from_dict

    assert from_dict({"ball": {"hollow": True}}).ball.accel_gain == pytest.approx(3 / 5)


def test_toml_file_overlays_a_profile(tmp_path):
    f = tmp_path / "myrig.toml"
    f.write_text('profile = "paper"\n[ball]\ndiameter_mm = 38.0\n')
    rig = load_rig(f)
    assert rig.ball.diameter_mm == 38.0 and rig.stepper.max_speed_steps_s == 5000


@pytest.mark.parametrize("text,key", [
    ("[ball]\ndiamter_mm = 40\n", "ball.diamter_mm"),
    ("[geometry]\ncrank_mm = 'long'\n", "geometry.crank_mm"),
    ("[stepper]\nmicrosteps_per_rev = 3200.5\n", "stepper.microsteps_per_rev"),
    ("[geometry]\nrod_mm = 10\n", "geometry.home_height_mm"),
    ("[camera]\nfps = -1\n", "camera.fps"),
    ("[loop]\nmax_tilt_deg = 1e-300\n", "loop.max_tilt_deg"),
    ("[ball]\nhollow = 1\n", "ball.hollow"),
    ("[nonsense]\na = 1\n", "nonsense"),
    ("profile = 'fast'\n", "profile"),
    ("[geometry\n", "not valid TOML"),
])
def test_bad_config_names_the_key(tmp_path, text, key):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_rig(f)


def test_cli_bad_config_is_one_line_exit_2(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[ball]\ndiamter_mm = 40\n")
    out = subprocess.run([sys.executable, "-m", "ballplate", "config", "show", "--rig", str(f)],
                         capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "ball.diamter_mm" in out.stderr
    assert "Traceback" not in out.stderr


def test_config_show_round_trips(tmp_path):
    # in this process (test_cli_bad_config_is_one_line_exit_2 runs config show as a real one)
    code, out, err = run_main(["config", "show", "--rig", "paper"])
    assert code == 0, err
    f = tmp_path / "shown.toml"
    f.write_text(out)
    assert load_rig(f) == load_rig("paper")


def _ik(*args):
    """``ik --json`` through main() in this process (test_ik_cli_outside_workspace_exit_2 runs a real one)."""
    import json

    code, out, err = run_main(["ik", "--height-mm", "37.75", *args, "--json"])
    assert code == 0, err
    return json.loads(out)


def test_ik_cli_json_gives_the_kinematics_values_for_roll_and_pitch():
    import math

    from ballplate.geometry.kinematics import Kinematics

    data = _ik("--roll-deg", "2", "--pitch-deg", "-1")
    assert (data["roll_deg"], data["pitch_deg"]) == (2.0, -1.0)
    sol = Kinematics(load_rig()).solve(0.03775, math.radians(2.0), math.radians(-1.0))
    assert data["steps"] == [int(v) for v in sol.steps] and all(isinstance(s, int) for s in data["steps"])
    assert data["leg_mm"] == pytest.approx([v * 1000.0 for v in sol.leg_lengths], abs=1e-6)
    assert data["motor_deg"] == pytest.approx(list(sol.motor_deg), abs=1e-9)
    # the values themselves (default rig), so a change to the kinematics shows here too
    assert data["steps"] == [-1567, -1586, -1302]
    assert data["leg_mm"] == pytest.approx([117.621552, 118.126662, 110.571864], abs=1e-5)


def test_ik_cli_roll_tilts_about_leg_a_and_pitch_moves_b_and_c_together():
    # leg A sits on the plate's x axis: a roll (about x) leaves it at its level length, and a
    # pitch (about y) moves legs B and C alike
    level = _ik()
    roll = _ik("--roll-deg", "3")
    pitch = _ik("--pitch-deg", "3")
    assert len(set(level["steps"])) == 1
    assert roll["steps"][0] == level["steps"][0] and roll["steps"][1] != roll["steps"][2]
    assert pitch["steps"][1] == pitch["steps"][2] != pitch["steps"][0]
    assert pitch["leg_mm"][0] < level["leg_mm"][0] < pitch["leg_mm"][1]


def test_ik_cli_outside_workspace_exit_2():
    out = subprocess.run([sys.executable, "-m", "ballplate", "ik", "--roll-deg", "40"],
                         capture_output=True, text=True)
    assert out.returncode == 2 and "outside the workspace" in out.stderr and "nan" not in out.stdout.lower()


# The rig files of the issue: each passed `config show` and then crashed or hung `balance --sim`.
IMPOSSIBLE = [
    ("[stepper]\nmicrosteps_per_rev = 1\n", "stepper.microsteps_per_rev"),
    ("[stepper]\ngear_ratio = 1e-9\n", "stepper.gear_ratio"),
    ("[camera]\nlatency_frames = 1e9\n", "camera.latency_frames"),
    ("[stepper]\nmax_accel_steps_s2 = 1e-12\n", "stepper.max_accel_steps_s2"),
    ("[camera]\nfps = 1e9\n", "camera.fps"),
    ("[camera]\nfps = 0.001\n", "camera.fps"),
    ("[stepper]\nmax_speed_steps_s = 1e12\n", "stepper.max_speed_steps_s"),
    ("[stepper]\nmicrosteps_per_rev = 24\ngear_ratio = 0.5\n", "steps per degree"),
    ("[loop]\nperiod_s = 1e-9\n", "loop.period_s"),
    ("[camera]\nwidth_px = 100000000\n", "camera.width_px"),
    ("[geometry]\nplate_radius_mm = 1e9\n", "geometry.plate_radius_mm"),
    ("[ball]\nrolling_resistance = 3.0\n", "ball.rolling_resistance"),
    ("[plate]\nlevel_offset_roll_deg = 4.0\nlevel_offset_pitch_deg = 4.0\n", "off level together"),
    ("[plate]\nlevel_sigma_deg = -0.01\n", "plate.level_sigma_deg"),
    ("[plate]\nlevel_sigma_deg = 6.0\n", "plate.level_sigma_deg"),
    ("[camera]\nlatency_sigma_frames = -2.0\n", "camera.latency_sigma_frames"),
    ("[ball]\ngain_sigma = 1.5\n", "ball.gain_sigma"),
    ("[identified]\nrecording = 3\n", "identified.recording"),
]


@pytest.mark.parametrize("text,key", IMPOSSIBLE)
def test_a_rig_no_real_rig_can_be_is_refused(tmp_path, text, key):
    f = tmp_path / "odd.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_rig(f)


def test_the_issues_rig_files_fail_fast_in_one_line(tmp_path):
    """config show and balance --sim: exit 2, one line, no hang (in this process: that a real
    ``python -m ballplate`` exits 2 on a refused rig file is the bad-input table's)."""
    import time

    from cli_in_process import run_main

    for i, (text, key) in enumerate(IMPOSSIBLE[:5]):
        f = tmp_path / f"odd{i}.toml"
        f.write_text(text)
        for cmd in (["config", "show"], ["balance", "--sim", "--duration", "1"]):
            t0 = time.monotonic()
            code, _, err = run_main([*cmd, "--rig", str(f)])
            assert code == 2, (text, cmd, err)
            assert err.count("\n") == 1 and key in err
            assert time.monotonic() - t0 < 30


@pytest.mark.parametrize("text", ["[stepper]\nmax_accel_steps_s2 = 10\n", "[camera]\nfps = 1000\n",
                                  "[camera]\nlatency_frames = 10\n", "[stepper]\nmicrosteps_per_rev = 24\n"
                                  "gear_ratio = 7.5\n"])
def test_the_edges_of_the_ranges_still_run(tmp_path, text):
    from ballplate.evaluation.simulate import run_sim

    f = tmp_path / "edge.toml"
    f.write_text(text)
    res = run_sim(load_rig(f), duration=0.5)
    assert res.metrics["frames"] > 0
