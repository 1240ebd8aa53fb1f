"""The true plant apart from the config: parsing, each difference's effect, random plants, seeds kept apart."""

import math
from pathlib import Path

import numpy as np
import pytest

from ballplate.calibration.rig_file import load_rig
from ballplate.core.errors import ConfigError
from ballplate.sim import SimPixy2, SimRig
from ballplate.sim.actuator import SimActuator
from ballplate.sim.plant import (HELD_OUT_SEEDS, PLANT_RANGES, TUNING_SEEDS, Plant, load_plant, plant_from_dict,
                                 random_plant)
from ballplate.vision.locate import BallLocator

RIG = load_rig()


def write(tmp_path, text: str) -> str:
    path = tmp_path / "plant.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("text,needle", [
    ("[plant]\nrol_offset_deg = 1\n", "unknown key 'plant.rol_offset_deg'"),
    ("[plant]\nroll_offset_deg = 9\n", "plant.roll_offset_deg: must be in [-5, 5]"),
    ("[plant]\nlatency_frames = -1\n", "plant.latency_frames: must be in"),
    ("[plant]\ntransport_delay_ms = 'soon'\n", "expected a finite number"),
    ("[plant]\nbacklash_steps = [1, 2]\n", "expected a number or three"),
    ("[plant]\ncamera_offset_mm = 3\n", "expected [dx, dy]"),
    ("[plant]\nhollow = 1\n", "plant.hollow: expected true or false"),
    ("[plant]\ndropout_rate = 1.0\n", "plant.dropout_rate: must be in [0, 0.99]"),
    ("[rig]\nx = 1\n", "a plant file has one [plant] table"),
    ("[plant\n", "not valid TOML"),
])
def test_a_bad_plant_file_is_one_error_naming_the_key(tmp_path, text, needle):
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        load_plant(write(tmp_path, text))


def test_named_plants_and_a_good_file(tmp_path):
    assert load_plant(None) == Plant() and load_plant("default") == Plant()
    ideal = load_plant("ideal")
    assert ideal.transport_delay_ms == 0 and ideal.latency_jitter_ms == 0
    assert load_plant("random:12") == random_plant(12)
    with pytest.raises(ConfigError, match="random:SEED"):
        load_plant("random:x")
    p = load_plant(write(tmp_path, "[plant]\nroll_offset_deg = 0.3\nbacklash_steps = [1, 2, 3]\n"
                                   "camera_offset_mm = [1.5, -2]\nhollow = true\n"))
    assert p.backlash == (1.0, 2.0, 3.0) and p.camera_offset_mm == (1.5, -2) and p.hollow is True
    assert "roll_offset_deg=0.3" in p.describe() and p.name == "plant"


def test_transport_delay_holds_every_command_back():
    sim = SimRig(RIG, seed=0, start_xy=(0.0, 0.0), plant=Plant(transport_delay_ms=8.0, latency_jitter_ms=0.0))
    act = SimActuator(RIG, sim)
    home = sim.home_steps
    target = [home[0] + 200, home[1], home[2]]
    act.send(target)
    sim.advance_to(0.0079)
    assert sim.targets == tuple(home)  # not yet: the command is still on its way
    sim.advance_to(0.0081)
    assert sim.targets == tuple(target)


def test_latency_jitter_spreads_the_frame_age_within_its_clip():
    sim = SimRig(RIG, seed=4, start_xy=(0.05, 0.0), plant=Plant(latency_jitter_ms=2.0))
    cam = SimPixy2(sim, seed=1)
    ages = []
    for _ in range(300):
        obs = cam.read()
        ages.append(obs.received_t - obs.t)
    ages = np.array(ages[2:]) * 1000.0
    period_ms = RIG.camera.frame_period * 1000.0
    assert abs(np.mean(ages) - period_ms) < 0.4  # the plant's 1 frame, on average
    assert 1.6 < np.std(ages) < 2.4  # the jitter asked for
    assert np.max(np.abs(ages - period_ms)) <= 6.0 + 1e-9  # clipped at 3 sigma


def test_the_real_camera_is_where_the_plant_puts_it_and_the_config_does_not_know():
    from ballplate.calibration.mapper_choice import choose_mapper

    mapper = choose_mapper(RIG, mapping="camera").mapper
    seen = {}
    for name, plant in (("true", Plant(latency_jitter_ms=0, noise_px=0.0)),
                        ("moved", Plant(latency_jitter_ms=0, noise_px=0.0, camera_offset_mm=(0.0, 8.0)))):
        sim = SimRig(RIG, seed=0, start_xy=(0.0, 0.0), plant=plant)
        obs = BallLocator().locate(SimPixy2(sim).read())
        seen[name] = mapper.to_plate(*obs.pixel, (RIG.geometry.home_height, 0.0, 0.0))
    # a camera 8 mm toward +y sees the centred ball 8 mm toward -y (within the 1.7 mm pixel)
    assert abs(seen["true"][1]) < 0.0017
    assert seen["moved"][1] == pytest.approx(-0.008, abs=0.0017)


def test_level_error_and_ball_kind_reach_the_physics():
    sim = SimRig(RIG, seed=0, start_xy=(0.0, 0.0), plant=Plant(roll_offset_deg=0.4, pitch_offset_deg=-0.2,
                                                                  hollow=True))
    s = sim.state
    assert math.degrees(s.roll) == pytest.approx(0.4, abs=1e-6)
    assert math.degrees(s.pitch) == pytest.approx(-0.2, abs=1e-6)
    assert sim.params.inertia_factor == pytest.approx(2 / 3)


def test_random_plants_stay_in_their_documented_ranges_and_vary():
    seen = [random_plant(s) for s in range(60)]
    assert seen[3] == random_plant(3)
    for p in seen:
        for key in ("roll_offset_deg", "pitch_offset_deg", "latency_frames", "latency_jitter_ms",
                    "transport_delay_ms", "camera_yaw_deg", "camera_height_error_mm", "noise_px",
                    "dropout_rate", "false_blob_rate"):
            lo, hi = PLANT_RANGES[key]
            assert lo <= getattr(p, key) <= hi, key
        assert PLANT_RANGES["accel_scale"][0] <= p.accel_scale <= PLANT_RANGES["accel_scale"][1]
        assert all(0.0 <= b <= 10.0 for b in p.backlash)
        assert 0.5 <= p.rolling_scale <= 2.0
        assert p.max_accel(RIG) == pytest.approx(RIG.stepper.max_accel_steps_s2 * p.accel_scale)
    assert 5 <= sum(p.hollow for p in seen) <= 25  # 1 in 4
    assert len({round(p.roll_offset_deg, 9) for p in seen}) == 60


def test_seed_ranges_are_kept_apart_and_no_test_uses_a_held_out_seed():
    assert not set(TUNING_SEEDS) & set(HELD_OUT_SEEDS)
    assert max(TUNING_SEEDS) < min(HELD_OUT_SEEDS)
    import re

    for path in Path(__file__).resolve().parents[1].rglob("test_*.py"):
        for m in re.finditer(r"(seeds?\s*=\s*|random_plant\(|random:|range\()(\d+)", path.read_text()):
            assert int(m.group(2)) not in HELD_OUT_SEEDS, (path.name, m.group(0))


def test_balance_takes_a_plant_file_and_refuses_it_on_the_live_rig(tmp_path, capsys):
    from ballplate.cli import main

    good = write(tmp_path, "[plant]\nroll_offset_deg = 0.5\n")
    assert main(["balance", "--plant", good, "--duration", "2", "--metrics", str(tmp_path / "m.json")]) in (0, 1)
    import json

    m = json.loads((tmp_path / "m.json").read_text())
    assert m["plant"] == "plant" and "roll_offset_deg=0.5" in m["plant_differences"]
    assert main(["balance", "--live", "--port", "x", "--plant", good]) == 2
    assert "--plant applies to --sim only" in capsys.readouterr().err
    assert main(["balance", "--randomize", "--plant", good]) == 2
    assert plant_from_dict({}) == Plant(name="plant")


@pytest.mark.parametrize("key, value", [("max_accel_steps_s2", 2000.0), ("max_speed_steps_s", 300.0)])
def test_a_plant_stepper_limit_is_the_one_the_simulated_motors_obey(key, value):
    """A motor started from rest toward a far target: at 2000 steps/s^2 it covers a t^2 / 2 until its
    speed limit; held to 300 steps/s it cruises at 300 steps/s (the rig's own limits are far from both)."""
    plant = Plant(transport_delay_ms=0.0, latency_jitter_ms=0.0, **{key: value})
    assert getattr(RIG.stepper, key) > 3 * value  # the rig's own limit would show as a far larger motion
    sim = SimRig(RIG, seed=0, start_xy=(0.0, 0.0), plant=plant)
    home = sim.home_steps
    sim.set_step_targets([home[0] + 600, home[1], home[2]])
    t0 = sim.t
    if key == "max_accel_steps_s2":
        t = 0.05  # 2.5 steps, 100 steps/s: under the rig's speed limit
        sim.advance_to(t0 + t)
        expected = 0.5 * value * t * t
    else:
        accel = RIG.stepper.max_accel_steps_s2
        t = value / accel + 0.5  # up to speed, then cruising for 0.5 s
        sim.advance_to(t0 + t)
        expected = value * value / (2 * accel) + value * 0.5
    moved = sim.state.steps[0] - home[0]
    assert abs(moved - expected) <= 1.0, (moved, expected)
