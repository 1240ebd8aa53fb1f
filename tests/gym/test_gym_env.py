"""The Gymnasium environment: the API contract, seeding, and the same physics as ``balance --sim``."""

import math
import threading

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ballplate.control.bounds import STEP_M  # noqa: E402
from ballplate.control.registry import make_controller  # noqa: E402
from ballplate.core.config import load_rig  # noqa: E402
from ballplate.core.types import TiltCommand  # noqa: E402
from ballplate.evaluation.simulate import run_sim  # noqa: E402
from ballplate.gym.baseline import controller_policy, drive, main as baseline_main  # noqa: E402
from ballplate.gym import BALANCE_ID, BALANCE_RANDOM_PLANTS_ID, BalanceEnv, EnvError, step_reward  # noqa: E402
from ballplate.sim.plant import HELD_OUT_SEEDS, random_plant  # noqa: E402

RIG = load_rig()


@pytest.fixture
def env():
    e = BalanceEnv(RIG, duration_s=2.0)
    yield e
    e.close()


def test_the_gymnasium_env_checker_passes(env):
    check_env(env, skip_render_check=True)


def test_the_same_seed_gives_the_same_episode_and_another_seed_another(env):
    def episode(seed):
        obs, info = env.reset(seed=seed, options={"plant": "random"})
        seen = [obs]
        for k in range(20):
            seen.append(env.step(np.array([0.01, -0.02 * (k % 3)], dtype=np.float32))[0])
        return np.array(seen), info

    a, info_a = episode(5)
    b, info_b = episode(5)
    c, info_c = episode(6)
    assert np.array_equal(a, b) and info_a["plant"] == info_b["plant"] and info_a["start"] == info_b["start"]
    assert info_c["start"] != info_a["start"] and not np.array_equal(a, c)


def test_lqr_through_the_env_is_balance_sim_frame_for_frame():
    """The env's loop is the simulator run by the pipeline: a held-out plant, the LQR deciding every
    step from the env's estimate, gives run_sim's truth, commands and steps exactly."""
    seed = HELD_OUT_SEEDS[0]
    reference = run_sim(RIG, "lqr", duration=1.0, start_xy=(STEP_M, 0.0), seed=seed, plant=random_plant(seed))
    lqr = make_controller("lqr", RIG, RIG.control_period)
    env = BalanceEnv(RIG, duration_s=1.0, estimator_params=lqr.estimator_options())
    episode = drive(env, controller_policy(lqr), {"plant": "held-out", "index": 0})
    records = env.unwrapped.loop.pipeline.records
    env.close()
    assert episode.stop == "duration" and episode.steps == len(records)
    assert len(records) == len(reference.records) > 50
    for mine, theirs in zip(records, reference.records):
        assert mine.truth == theirs.truth
        assert mine.tilt == theirs.tilt and mine.steps == theirs.steps
        assert mine.est == theirs.est


def test_lqr_driving_the_env_settles_the_ball_and_earns_the_full_reward():
    lqr = make_controller("lqr", RIG, RIG.control_period)
    env = BalanceEnv(RIG, duration_s=4.0, estimator_params=lqr.estimator_options())
    policy = controller_policy(lqr)
    obs, info = env.reset(options={"start": (0.1, -0.05), "noise_seed": 3})
    rewards, terminated, truncated = [], False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        rewards.append(reward)
    truth = env.unwrapped.loop.sim.state
    env.close()
    assert truncated and not terminated and len(rewards) == 240
    assert math.hypot(truth.x, truth.y) < 0.005  # settled within 5 mm of the centre after 4 s
    # at 5 mm from the centre, still: 1 - 0.9 (5/R)^2 > 0.998; the last second's rewards are all near 1
    assert min(rewards[-60:]) > 0.99 and rewards[0] < min(rewards[-60:])


def test_a_plate_held_at_full_tilt_loses_the_ball_no_sooner_than_free_rolling_allows(env):
    _, info = env.reset(options={"start": (0.0, 0.0), "noise_seed": 1, "plant": "ideal"})
    full = float(env.max_tilt)
    n, reward = 0, None
    while True:
        _, reward, terminated, truncated, info = env.step(np.array([0.0, 10 * full]))  # safety clips it
        n += 1
        if terminated or truncated:
            break
    assert terminated and not truncated and info["stop"] == "ball lost" and reward == 0.0
    # the rim at R, reached at the earliest under k g sin(max tilt) from t = 0; the plate's slew and the
    # loop's latency only delay it
    a = RIG.ball.accel_gain * 9.81 * math.sin(full)
    t_free = math.sqrt(2 * RIG.geometry.plate_radius / a)
    assert t_free <= info["t"] <= t_free + 0.3


def test_the_reward_is_its_documented_closed_form():
    r, m = 0.1, math.radians(10)
    assert step_reward(0.0, TiltCommand(0.0, 0.0), r, m) == 1.0
    assert step_reward(r, TiltCommand(m, 0.0), r, m) == pytest.approx(0.0)
    assert step_reward(r / 2, TiltCommand(0.0, m / 2), r, m) == pytest.approx(1 - 0.9 / 4 - 0.1 / 4)
    assert step_reward(2 * r, TiltCommand(0.0, 0.0), r, m) == pytest.approx(0.1)  # capped at the rim


def test_held_out_plants_are_a_reset_option(env):
    _, info = env.reset(options={"plant": "held-out", "index": 3})
    assert info["plant"] == f"random:{HELD_OUT_SEEDS[3]}" and info["noise_seed"] == HELD_OUT_SEEDS[3]
    assert info["start"] == (STEP_M, 0.0)
    assert env.unwrapped.loop.sim.plant == random_plant(HELD_OUT_SEEDS[3])


def test_the_registered_ids_make_the_env():
    balance = gymnasium.make(BALANCE_ID, duration_s=1.0)
    random_plants = gymnasium.make(BALANCE_RANDOM_PLANTS_ID, duration_s=1.0)
    _, info = balance.reset(seed=0)
    assert info["plant"] == "default"
    names = {random_plants.reset(seed=s)[1]["plant"] for s in range(3)}
    assert len(names) == 3 and all(n.startswith("random:1") for n in names)  # tuning seeds are 1000-1999
    balance.close()
    random_plants.close()


def test_close_ends_the_loop_thread(env):
    env.reset(seed=1)
    thread = env.unwrapped.loop._thread
    assert thread.is_alive()
    env.close()
    thread.join(5)
    assert not thread.is_alive()
    assert not any(t is thread for t in threading.enumerate())


@pytest.mark.parametrize("options, text", [
    ({"plant": "held-out", "index": -1}, "integer index"),
    ({"plant": "held-out"}, "integer index"),
    ({"plant": "moon"}, "plant must be"),
    ({"index": 2}, "'index' is for plant 'held-out'"),
    ({"start": (1.0, 0.0)}, "not on the plate"),
    ({"start": "x"}, "start must be"),
    ({"noise_seed": -4}, "noise_seed"),
    ({"gravity": 3}, "unknown reset option 'gravity'"),
])
def test_bad_reset_options_are_one_line_errors(env, options, text):
    with pytest.raises(EnvError, match=text):
        env.reset(options=options)


def test_bad_actions_and_steps_out_of_turn_are_one_line_errors(env):
    with pytest.raises(EnvError, match="reset"):
        env.step([0.0, 0.0])
    env.reset(seed=0)
    with pytest.raises(EnvError, match="shape"):
        env.step([0.0, 0.0, 0.0])
    with pytest.raises(EnvError, match="duration_s"):
        BalanceEnv(RIG, duration_s=0)
    with pytest.raises(EnvError, match="camera"):
        BalanceEnv(RIG, camera="webcam")


def test_a_non_finite_action_is_a_fault_of_the_safety_stage_that_ends_the_episode(env):
    env.reset(seed=2)
    _, reward, terminated, truncated, info = env.step([math.nan, 0.0])
    assert terminated and not truncated and info["stop"] == "fault"
    assert env.unwrapped.loop.pipeline.last_tilt == TiltCommand(0.0, 0.0)  # levelled


def test_pixels_pass_the_env_checker_and_show_the_ball_where_it_is():
    env = BalanceEnv(RIG, duration_s=1.0, observation="pixels")
    check_env(env, skip_render_check=True)
    frame, info = env.reset(seed=0, options={"start": (0.05, -0.03), "noise_seed": 1, "plant": "ideal"})
    assert frame.shape == (RIG.camera.height_px, RIG.camera.width_px, 3) and frame.dtype == np.uint8
    # the ball is the blue blob: its centroid, mapped to the plate, is where the ball was put (at rest)
    r, b = frame[..., 0].astype(int), frame[..., 2].astype(int)
    rows, cols = np.nonzero((b > 150) & (r < 100))
    assert len(rows) > 20
    loop = env.unwrapped.loop
    x, y = loop.pipeline.mapper.to_plate(cols.mean(), rows.mean(), loop.pipeline.commanded_pose(0.0))
    assert math.hypot(x - 0.05, y + 0.03) < 0.003  # 2 px (1.6 mm a pixel here); measured 1.2 mm
    frame2 = env.step([0.0, 0.0])[0]
    assert frame2.shape == frame.shape and frame2 is not frame
    env.close()


def test_pixels_need_the_opencv_camera():
    with pytest.raises(EnvError, match="opencv"):
        BalanceEnv(RIG, observation="pixels", camera="pixy2")
    with pytest.raises(EnvError, match="unknown observation"):
        BalanceEnv(RIG, observation="depth")


def test_the_baseline_refuses_bad_input_in_one_line(capsys):
    assert baseline_main(["--plants", "0"]) == 2
    assert baseline_main(["--controller", "nope", "--plants", "1", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("error: ") for line in err)


def test_a_feed_that_degrades_ends_the_episode_as_the_health_stage_ends_a_run():
    """A camera that misses 90 % of the frames: the loop levels the plate by itself after 0.5 s unseen
    (no decision asked, so a step spans several frames), then the health stage stops the run."""
    from ballplate.sim.plant import Plant

    env = BalanceEnv(RIG, duration_s=5.0)
    _, info = env.reset(seed=0, options={"plant": Plant(dropout_rate=0.9), "start": (0.02, 0.0)})
    times, done = [info["t"]], False
    while not done:
        _, _, terminated, truncated, info = env.step([0.0, 0.0])
        done = terminated or truncated
        times.append(info["t"])
    env.close()
    assert terminated and not truncated and info["stop"] == "feed degraded"
    assert max(np.diff(times)) > 1.5 / RIG.camera.fps


def test_the_observation_carries_the_reference_of_the_loop_s_trajectory():
    from ballplate.control.trajectories import Circle, Hold

    lqr = make_controller("lqr", RIG, RIG.control_period)
    env = BalanceEnv(RIG, duration_s=3.0, trajectory=Hold(0.05, 0.02), estimator_params=lqr.estimator_options())
    episode = drive(env, controller_policy(lqr), {"start": (-0.05, 0.0), "noise_seed": 4})
    assert episode.stop == "duration" and episode.final_error_m < 0.005  # held at (50, 20) mm, not the centre
    env.close()
    env = BalanceEnv(RIG, duration_s=1.0, trajectory=Circle(0.06, 4.0))
    obs, _ = env.reset(seed=0)
    refs = [obs[4:]] + [env.step([0.0, 0.0])[0][4:] for _ in range(30)]
    env.close()
    assert np.allclose(np.hypot(*np.array(refs).T), 0.06)  # on the 60 mm circle
    angles = np.unwrap(np.arctan2(*np.array(refs).T[::-1]))
    assert np.all(np.diff(angles) > 0)  # going round anticlockwise, as the circle does
