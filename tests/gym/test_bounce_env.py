"""The bounce environment: the API contract, the drop, the heave action, and the reward against the impact law."""

import math

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from ballplate.control.registry import make_controller  # noqa: E402
from ballplate.core.config import G, load_rig  # noqa: E402
from ballplate.gym import BOUNCE_ID, BounceEnv, EnvError, hop_reward  # noqa: E402
from ballplate.evaluation.bounce_bench import bounce_plant  # noqa: E402
from ballplate.evaluation.simulate import run_sim  # noqa: E402
from ballplate.gym.baseline import drive, main as baseline_main, pose_policy  # noqa: E402
from ballplate.sim.plant import HELD_OUT_SEEDS  # noqa: E402

RIG = load_rig("bounce")
HOME = RIG.geometry.home_height
HELD_OUT_0 = {"plant": "held-out", "index": 0}
# the first held-out plant whose Pixy2 bounce holds for 10 s (plant 0's decays after 1.4 s:
# python benchmarks/bench_bounce_oracle.py --estimate)
HELD_OUT_HOLDING = {"plant": "held-out", "index": 1}


def run(env, policy, options):
    """(total reward, hops as (t, true apex m, reward), last info, terminated) of one episode."""
    obs, info = env.reset(options=options)
    total, hops, done = 0.0, [], False
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.asarray(policy(obs, info), dtype=np.float32))
        assert env.observation_space.contains(obs)
        total += reward
        if "hop_apex" in info:
            hops.append((info["t"], info["hop_apex"], reward))
        done = terminated or truncated
    return total, hops, info, terminated


def level(obs, info):
    return 0.0, 0.0, HOME


def test_the_gymnasium_env_checker_passes():
    env = BounceEnv(RIG, duration_s=1.0)
    check_env(env, skip_render_check=True)
    env.close()


def test_the_id_is_registered_on_the_bounce_rig_with_a_heave_action():
    env = gymnasium.make(BOUNCE_ID, duration_s=0.5)
    inner = env.unwrapped
    assert isinstance(inner, BounceEnv) and inner.rig.name == "bounce" and inner.apex == pytest.approx(0.030)
    assert env.action_space.shape == (3,) and env.observation_space.shape == (9,)
    low, high = env.action_space.low, env.action_space.high
    assert low[2] < HOME < high[2]  # the heave stroke about the home height
    env.close()


def test_the_ball_is_dropped_from_the_apex_and_its_first_landing_follows_free_fall():
    """Dropped at rest from 30 mm onto the level plate: it lands after sqrt(2 h / g) (78 ms), the first
    hop's apex is the drop height, and the observation's z falls with it."""
    env = BounceEnv(RIG, duration_s=0.5)
    obs, info = env.reset(options={"noise_seed": 1})
    sim = env.loop.sim
    assert sim.state.z == pytest.approx(0.030 - 0.5 * G * sim.t ** 2, abs=2e-4)  # falling since t = 0
    zs, first = [], None
    while first is None:
        obs, reward, terminated, truncated, info = env.step(np.array(level(obs, info), dtype=np.float32))
        zs.append(obs[4])
        if "hop_apex" in info:
            first = (info["t"], info["hop_apex"], reward)
    env.close()
    t_fall = math.sqrt(2 * 0.030 / G)
    assert abs(first[0] - t_fall) <= 2 * RIG.control_period
    assert first[1] == pytest.approx(0.030, abs=1e-6)
    assert max(zs) > 0.015  # the estimator sees the ball in the air
    # the landing is near the centre: the reward is the apex term's full 1 less a small landing share
    assert 0.9 < first[2] <= 1.0


def test_the_bounce_controller_keeps_it_bouncing_and_earns_more_per_hop_than_a_level_plate():
    bounce = make_controller("bounce", RIG, RIG.control_period, {"apex_mm": 30.0})
    env = BounceEnv(RIG, duration_s=2.5, estimator_params=bounce.estimator_options())
    total, hops, info, terminated = run(env, pose_policy(bounce, HOME), HELD_OUT_HOLDING)
    env.close()
    assert not terminated and info["stop"] == "duration"
    late = [a for t, a, _ in hops if t > 2.0]
    assert late and min(late) > 0.015  # still hopping near the asked apex after 2 s
    idle_env = BounceEnv(RIG, duration_s=2.5)
    idle_total, idle_hops, _, idle_terminated = run(idle_env, level, HELD_OUT_HOLDING)
    idle_env.close()
    assert not idle_terminated
    # a level plate only loses height (restitution < 1): its hops decay and stop
    assert all(b[1] <= a[1] + 1e-4 for a, b in zip(idle_hops, idle_hops[1:]))
    assert all(t < 2.0 for t, _, _ in idle_hops)
    assert total / len(hops) > idle_total / len(idle_hops) + 0.2
    assert total > 2 * idle_total


def test_the_bounce_controller_through_the_env_is_balance_sim_bounce_frame_for_frame():
    """The env's loop is run_sim's with the drop and the height stage: the bounce controller deciding
    every step from the env's 3D estimate gives run_sim's truth, estimates and commands exactly."""
    seed = HELD_OUT_SEEDS[0]
    reference = run_sim(RIG, "bounce", {"apex_mm": 30.0}, duration=1.0, start_xy=(0.0, 0.0), seed=seed,
                        plant=bounce_plant(seed), start_z=0.030)
    bounce = make_controller("bounce", RIG, RIG.control_period, {"apex_mm": 30.0})
    env = BounceEnv(RIG, duration_s=1.0, estimator_params=bounce.estimator_options())
    episode = drive(env, pose_policy(bounce, HOME), HELD_OUT_0)
    records = env.loop.pipeline.records
    env.close()
    assert episode.stop == "duration" and episode.hops >= 5 and len(records) == len(reference.records) > 50
    for mine, theirs in zip(records, reference.records):
        assert mine.truth == theirs.truth and mine.est == theirs.est
        assert mine.tilt == theirs.tilt and mine.steps == theirs.steps


def test_the_baseline_prints_the_bounce_controller_beside_the_level_plate(capsys):
    assert baseline_main(["--env", "bounce", "--plants", "1", "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert "bounce" in out and "level" in out and "a hop" in out


def test_random_plants_carry_a_ping_pong_restitution_and_a_seed_repeats_the_episode():
    env = BounceEnv(RIG, duration_s=0.5)

    def episode(seed):
        obs, info = env.reset(seed=seed, options={"plant": "random"})
        seen = [obs] + [env.step(np.array([0.0, 0.0, HOME + 0.002 * (k % 2)], dtype=np.float32))[0]
                        for k in range(15)]
        return np.array(seen), env.loop.sim.plant

    a, plant_a = episode(4)
    b, plant_b = episode(4)
    c, plant_c = episode(5)
    env.close()
    assert np.array_equal(a, b) and plant_a == plant_b and not np.array_equal(a, c)
    assert plant_a.restitution != plant_c.restitution
    assert plant_a.restitution == bounce_plant(int(plant_a.name.split(":")[-1])).restitution


def test_hop_reward_against_its_definition():
    assert hop_reward(0.030, 0.030, 0.0, 0.15) == 1.0
    assert hop_reward(0.015, 0.030, 0.0, 0.15) == pytest.approx(0.5)
    assert hop_reward(0.090, 0.030, 0.0, 0.15) == pytest.approx(0.0)  # the apex share saturates at 1
    assert hop_reward(0.030, 0.030, 0.075, 0.15) == pytest.approx(0.5)
    assert hop_reward(0.0, 0.030, 1.0, 0.15) == pytest.approx(-1.0)


def test_a_ball_lost_is_penalised_and_ends_the_episode():
    env = BounceEnv(RIG, duration_s=3.0)
    r = env.radius
    tilt = env.max_tilt
    total, hops, info, terminated = run(env, lambda o, i: (tilt, 0.0, HOME), {"start": (0.5 * r, 0.0),
                                                                               "noise_seed": 2})
    env.close()
    assert terminated and info["stop"] == "ball lost" and total < -5.0


@pytest.mark.parametrize("bad", [0.0, -5.0, float("nan"), 1e6, True])
def test_an_apex_out_of_reach_is_refused_in_one_line(bad):
    with pytest.raises(EnvError, match="apex_mm"):
        BounceEnv(RIG, apex_mm=bad)


def test_an_action_of_the_wrong_shape_is_refused():
    env = BounceEnv(RIG, duration_s=0.5)
    env.reset(options={"noise_seed": 1})
    with pytest.raises(EnvError, match=r"\[roll, pitch, heave\]"):
        env.step(np.zeros(2, dtype=np.float32))
    env.close()
