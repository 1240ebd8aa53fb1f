"""The firmware's envelope and per-frame cap with the plate heaving, on the host and in the firmware's C++.

Held to the exact kinematics (forward and inverse), never to the envelope's own map:
a pure heave of the whole stroke passes both sides and one past the stroke's band is
refused; every pose the host may command over the stroke (tilt up to the limit, a plate
5 deg off level) passes; nothing either side accepts tilts more than the limit plus the
margin or moves the height more than the band; and a heave at the loop's speed limit
goes through the per-frame cap untouched, frame after frame.
"""

import math

import numpy as np
import pytest

from ballplate.core.config import from_dict, load_rig
from ballplate.core.types import PoseCommand, TiltCommand
from ballplate.geometry.kinematics import Kinematics, rotation
from ballplate.emulation import corelib
from ballplate.link.envelope import (HARD_MAX_TILT_DEG, HEAVE_STROKE_MM, HEIGHT_BAND_MM, HEIGHT_MARGIN_MM,
                                     MARGIN_DEG, Envelope)
from ballplate.pipeline.safety import Safety

RIG = load_rig()
KIN = Kinematics(RIG)
ENV = Envelope.from_rig(RIG)
H0 = RIG.geometry.home_height
HOME = np.array(ENV.nominal_home)


def _both(home, steps, cdeg=1000) -> bool:
    """The host's mirror and the firmware's C++ agree, and say this."""
    host, fw = ENV.accepts(home, steps, cdeg), corelib.envelope_accepts(home, steps, cdeg)
    assert host == fw, (list(home), list(steps), cdeg)
    return host


def _tilt_deg(a, b) -> float:
    na, nb = rotation(a[1], a[2])[:, 2], rotation(b[1], b[2])[:, 2]
    return math.degrees(math.acos(min(1.0, float(na @ nb))))


def _homes():
    out = [(H0, 0.0, 0.0)]
    for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        o = math.radians(5.0)
        out.append((H0, -o * math.cos(a), -o * math.sin(a)))
    return [(pose, KIN.solve(*pose).steps) for pose in out]


def test_the_compiled_stroke_ends_are_the_exact_pure_heaves():
    for end, sign in ((ENV.heave_top, 1.0), (ENV.heave_bottom, -1.0)):
        assert list(end) == list(KIN.solve(H0 + sign * HEAVE_STROKE_MM / 1000.0, 0.0, 0.0).steps)
        assert end[0] == end[1] == end[2]
    assert HEIGHT_BAND_MM == HEAVE_STROKE_MM + HEIGHT_MARGIN_MM


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_pure_heave_of_the_stroke_passes_both_sides_and_one_past_the_band_is_refused(sign):
    accepted = [mm for mm in np.arange(0.0, 20.01, 0.25)
                if _both(HOME, KIN.solve(H0 + sign * mm / 1000.0, 0.0, 0.0).steps)]
    # every heave up to the stroke passes, and the first refused one lies within 0.25 mm of the band
    assert accepted == list(np.arange(0.0, accepted[-1] + 0.01, 0.25))
    assert HEAVE_STROKE_MM <= accepted[-1] and abs(accepted[-1] - HEIGHT_BAND_MM) <= 0.25 + 1e-9
    assert not _both(HOME, KIN.solve(H0 + sign * (HEIGHT_BAND_MM + 0.5) / 1000.0, 0.0, 0.0).steps)


@pytest.mark.parametrize("limit_deg", [10.0, HARD_MAX_TILT_DEG])
def test_every_pose_the_host_may_command_over_the_stroke_is_accepted(limit_deg):
    refused, checked = [], 0
    for pose, home in _homes():
        for dh in np.linspace(-HEAVE_STROKE_MM, HEAVE_STROKE_MM, 7) / 1000.0:
            for t in np.linspace(0.0, limit_deg, 5):
                for a in np.linspace(0, 2 * np.pi, 16, endpoint=False):
                    roll = pose[1] + math.radians(t) * math.cos(a)
                    pitch = pose[2] + math.radians(t) * math.sin(a)
                    steps = KIN.solve(H0 + dh, roll, pitch, clamp=True).steps  # the safety stage's clamp
                    checked += 1
                    if not _both(home, steps, int(limit_deg * 100)):
                        refused.append((pose, dh, t, a))
    assert checked == 9 * 7 * 5 * 16 and not refused, refused[:5]


def test_nothing_accepted_tilts_past_the_margin_or_moves_past_the_band():
    """From home and from both ends of the stroke, the farthest accepted target along 150 step-space rays."""
    rng = np.random.default_rng(11)
    worst_tilt = worst_dh = 0.0
    for (pose, home) in _homes()[::4]:
        for centre_dh in (-HEAVE_STROKE_MM, 0.0, HEAVE_STROKE_MM):
            centre = KIN.solve(H0 + centre_dh / 1000.0, pose[1], pose[2]).steps
            dirs = rng.normal(size=(150, 3))
            dirs /= np.linalg.norm(dirs, axis=1)[:, None]
            for d in dirs:
                lo, hi = 0.0, 3000.0
                for _ in range(15):
                    mid = 0.5 * (lo + hi)
                    if corelib.envelope_accepts(home, np.rint(centre + mid * d), 1000):
                        lo = mid
                    else:
                        hi = mid
                steps = np.rint(centre + lo * d)
                assert _both(home, steps)
                got = KIN.forward(KIN.steps_to_angles(steps), guess=(H0 + centre_dh / 1000.0, pose[1], pose[2]))
                worst_tilt = max(worst_tilt, _tilt_deg(got, pose))
                worst_dh = max(worst_dh, abs(got[0] - pose[0]) * 1000.0)
    print(f"farthest accepted over the stroke: {worst_tilt:.2f} deg (limit 10 + margin {MARGIN_DEG:g}), "
          f"height {worst_dh:.2f} mm (band {HEIGHT_BAND_MM:g})")
    assert worst_tilt <= 10.0 + MARGIN_DEG + 0.1
    assert HEIGHT_BAND_MM - 0.5 < worst_dh <= HEIGHT_BAND_MM + 0.25


def test_the_mirror_decides_as_the_firmware_near_the_stroke_ends():
    rng = np.random.default_rng(5)
    for centre in (ENV.heave_top, ENV.heave_bottom):
        for _ in range(3000):
            steps = np.array(centre) + rng.integers(-90, 90, 3)
            _both(HOME, steps, int(rng.choice([300, 1000, 1200])))


@pytest.mark.parametrize("profile", ["default", "paper"])
def test_a_heave_at_the_speed_limit_passes_the_per_frame_cap_untouched(profile):
    """The safety stage's steps for a full stroke at the loop's heave speed, frame by frame: never capped, never refused."""
    rig = from_dict({"loop": {"max_heave_mm": HEAVE_STROKE_MM}}, base=load_rig(profile))
    kin = Kinematics(rig)
    dt = rig.control_period
    safety = Safety(rig, kin, dt)
    env = Envelope.from_rig(rig)
    home = kin.solve(rig.geometry.home_height, 0.0, 0.0).steps
    top, bottom = rig.geometry.home_height + HEAVE_STROKE_MM / 1000.0, rig.geometry.home_height - HEAVE_STROKE_MM / 1000.0
    prev, frames = home, 0
    for target in (top, bottom, None):
        for _ in range(int(2 * HEAVE_STROKE_MM / (rig.loop.max_heave_speed_mm_s * dt)) + 3):
            res = safety.check(PoseCommand(0.0, 0.0, target) if target is not None else TiltCommand(0.0, 0.0))
            out, capped = Envelope.cap(prev, res.steps, int(rig.stepper.max_speed_steps_s))
            assert not capped and list(out) == list(res.steps)
            assert env.accepts(home, res.steps, int(rig.loop.max_tilt_deg * 100))
            assert corelib.envelope_accepts(home, res.steps, int(rig.loop.max_tilt_deg * 100))  # the same geometry
            prev, frames = res.steps, frames + 1
        if target is not None:
            assert res.tilt.heave == pytest.approx(target, abs=1e-15)  # it got there
    assert list(prev) == list(home)


def test_another_geometry_gets_its_own_envelope_that_admits_its_stroke():
    rig = from_dict({"geometry": {"crank_mm": 62.0, "base_radius_mm": 135.0}})
    kin, env = Kinematics(rig), Envelope.from_rig(rig)
    home = kin.solve(rig.geometry.home_height, 0.0, 0.0).steps
    for sign in (1.0, -1.0):
        assert env.accepts(home, kin.solve(rig.geometry.home_height + sign * HEAVE_STROKE_MM / 1000.0, 0, 0).steps, 1000)
        assert not env.accepts(home, kin.solve(rig.geometry.home_height + sign * (HEIGHT_BAND_MM + 0.5) / 1000.0,
                                               0, 0).steps, 1000)
    assert env.hash != ENV.hash and env.tilt_gain >= 1.0


def test_a_rig_whose_travel_ends_inside_the_stroke_still_gets_its_envelope():
    """Motors stopping at 40 deg: the stroke's compiled top is where the level plate reaches it, still accepted."""
    rig = from_dict({"stepper": {"max_angle_deg": 40.0}})
    kin, env = Kinematics(rig), Envelope.from_rig(rig)
    assert max(env.heave_top) <= max(env.high) and env.heave_top[0] == env.heave_top[1] == env.heave_top[2]
    top = kin.forward(kin.steps_to_angles(env.heave_top), guess=(H0 + 0.012, 0.0, 0.0))
    assert 10.0 < (top[0] - H0) * 1000.0 < HEAVE_STROKE_MM
    home = kin.solve(H0, 0.0, 0.0).steps
    assert env.accepts(home, env.heave_top, 1000) and env.accepts(home, env.heave_bottom, 1000)
