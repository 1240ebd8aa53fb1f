"""The simulator's fast kinematics against the reference ones, and the randomised parameters."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ballplate.core.config import RigConfig
from ballplate.core.errors import WorkspaceError
from ballplate.geometry.fastkin import FastKinematics
from ballplate.geometry.kinematics import Kinematics
from ballplate.sim import RANDOM_RANGES, Plant, SimParams, SimPixy2, SimRig, random_plant
from ballplate.sim.plant import PLANT_RANGES

RIG = RigConfig()
KIN = Kinematics(RIG)
FK = FastKinematics(KIN)



def _well_inside(pose) -> bool:
    """Inside the workspace with a margin: at its edge a leg cannot close and the Jacobian is singular."""
    h, roll, pitch = pose
    tilt = math.hypot(roll, pitch)
    return tilt == 0.0 or tilt <= 0.9 * KIN.max_tilt(h, math.atan2(pitch, roll))


# heights and tilts the rig can reach (a random draw once found an unreachable corner)
poses = st.tuples(st.floats(0.02, 0.06), st.floats(-0.15, 0.15), st.floats(-0.15, 0.15)).filter(_well_inside)


@settings(max_examples=80, deadline=None)
@given(poses)
def test_ik_and_jacobian_match_reference(pose):
    """The scalar fast path against the one IK definition (the vectorised solve_batch)."""
    angles, jac = FK.ik_jac(*pose)
    assert angles == pytest.approx(list(KIN.solve_batch(*pose)["motor_angles"]), abs=1e-13)
    assert np.array(jac).reshape(3, 3) == pytest.approx(KIN.jacobian(*pose), abs=1e-7)


@settings(max_examples=80, deadline=None)
@given(poses)
def test_forward_round_trip_from_home(pose):
    angles, _ = FK.ik_jac(*pose)
    q, inv = FK.forward(angles, (KIN.home_height, 0.0, 0.0))
    assert q == pytest.approx(pose, abs=1e-10)
    # the inverse Jacobian returned is the one of the last iterate, < 1e-6 rad from the solution
    _, jac = FK.ik_jac(*q)
    prod = np.array(inv).reshape(3, 3) @ np.array(jac).reshape(3, 3)
    assert prod == pytest.approx(np.eye(3), abs=1e-4)


def test_warm_started_path_stays_exact():
    path = [(KIN.home_height + 0.01 * math.sin(i / 40), 0.1 * math.sin(i / 25), 0.1 * math.cos(i / 31))
            for i in range(400)]
    q, inv = FK.forward(FK.ik_jac(*path[0])[0], (KIN.home_height, 0, 0))
    prev = FK.ik_jac(*path[0])[0]
    for pose in path[1:]:
        th = FK.ik_jac(*pose)[0]
        q, inv = FK.forward(th, q, prev, inv)
        prev = th
        assert q == pytest.approx(pose, abs=1e-11)


def test_unreachable_leg_is_a_workspace_error():
    with pytest.raises(WorkspaceError):
        FK.ik_jac(0.3, 0.0, 0.0)


def test_pose_rates_follow_motor_rates():
    pose = (0.04, 0.05, -0.03)
    qdot = (0.01, 0.4, -0.3)
    h = 1e-6
    th_p = FK.ik_jac(*(p + h * d for p, d in zip(pose, qdot)))[0]
    th_m = FK.ik_jac(*(p - h * d for p, d in zip(pose, qdot)))[0]
    thdot = [(a - b) / (2 * h) for a, b in zip(th_p, th_m)]
    _, inv = FK.forward(FK.ik_jac(*pose)[0], pose)
    assert FK.rates(inv, thdot) == pytest.approx(qdot, rel=1e-6)


def test_nominal_params_are_the_rig():
    p = SimParams.nominal(RIG)
    assert p.rolling_resistance == RIG.ball.rolling_resistance
    assert p.max_accel_steps_s2 == RIG.stepper.max_accel_steps_s2
    assert p.backlash_steps == (0.0, 0.0, 0.0) and p.roll_offset == 0.0
    assert SimRig(RIG, seed=9).params == p  # the seed alone does not perturb anything


def test_randomized_params_follow_the_random_plant():
    for seed in range(20):
        p = SimParams.randomized(RIG, seed)
        plant = random_plant(seed)
        assert p == SimParams.randomized(RIG, seed)
        assert p.max_accel_steps_s2 == pytest.approx(RIG.stepper.max_accel_steps_s2 * plant.accel_scale)
        assert p.rolling_resistance == pytest.approx(RIG.ball.rolling_resistance * plant.rolling_scale)
        assert math.degrees(p.roll_offset) == pytest.approx(plant.roll_offset_deg)
        assert p.backlash_steps == plant.backlash and p.latency_frames == plant.latency_frames
        assert p.transport_delay_s == pytest.approx(plant.transport_delay_ms / 1000.0)
    assert RANDOM_RANGES is PLANT_RANGES
    d = SimParams.randomized(RIG, 0).to_dict()
    assert {"roll_offset_deg", "pitch_offset_deg", "ball_radius_mm", "transport_delay_ms"} <= set(d)


def test_randomized_rig_uses_its_params():
    sim = SimRig(RIG, seed=3, randomize=True, start_xy=(0.0, 0.0))
    p = sim.params
    # level offset: the plate is not quite level at home
    s = sim.state
    assert s.roll == pytest.approx(p.roll_offset, abs=1e-9)
    assert s.pitch == pytest.approx(p.pitch_offset, abs=1e-9)
    # latency: the camera exposes at t_k - latency_frames / fps, give or take the clipped jitter
    cam = SimPixy2(sim)
    cam.read()
    obs = cam.read()
    cap = min(3 * p.latency_jitter_s, 0.4 / RIG.camera.fps)
    assert abs(obs.t - (obs.received_t - p.latency_frames / RIG.camera.fps)) <= cap + 1e-12


def test_backlash_holds_the_plate_through_a_reversal():
    sim = SimRig(RIG, seed=0, start_xy=(0.0, 0.0), plant=Plant(backlash_steps=(8.0, 4.0, 6.0)))
    back = sim.params.backlash_steps
    home = sim.home_steps
    sim.set_step_targets((home[0] + 40, home[1], home[2]))
    sim.advance_to(0.3)
    up = sim.state.pitch
    # a reversal smaller than the dead band moves the motor but not the plate
    small = int(back[0] // 2)
    assert small >= 1
    sim.set_step_targets((home[0] + 40 - small, home[1], home[2]))
    sim.advance_to(0.6)
    assert sim.state.steps[0] == home[0] + 40 - small
    assert sim.state.pitch == up
