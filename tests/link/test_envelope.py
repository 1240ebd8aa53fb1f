"""The firmware's compiled-in envelope against the exact kinematics, and the host's mirror of it.

The firmware checks targets with a linear map compiled from the rig geometry; these
tests hold it to what it promises with the real inverse and forward kinematics: every
command the host may send is accepted (tilt up to the limit, a plate up to 5 deg off
level), and nothing it accepts tilts the plate more than the limit plus the margin.
"""

import importlib.util
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ballplate.core.config import from_dict, load_rig
from ballplate.emulation import corelib
from ballplate.geometry.kinematics import Kinematics, rotation
from ballplate.link.envelope import HARD_MAX_TILT_DEG, HEIGHT_BAND_MM, MARGIN_DEG, Envelope

CODEGEN = Path(__file__).resolve().parents[2] / "scripts" / "protocol_codegen.py"

RIG = load_rig()
KIN = Kinematics(RIG)
ENV = Envelope.from_rig(RIG)
H0 = RIG.geometry.home_height


def _normal(roll, pitch):
    return rotation(roll, pitch) @ np.array([0.0, 0.0, 1.0])


def _tilt_between(a, b) -> float:
    """Angle (deg) between the plate normals of two poses (height, roll, pitch)."""
    return math.degrees(math.acos(min(1.0, float(_normal(a[1], a[2]) @ _normal(b[1], b[2])))))


def _homes():
    """Level poses of plates up to 5 deg off level, in eight directions, and their home targets."""
    out = [((H0, 0.0, 0.0), KIN.solve(H0, 0.0, 0.0).steps)]
    for a in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        o = math.radians(5.0)
        pose = (H0, -o * math.cos(a), -o * math.sin(a))
        out.append((pose, KIN.solve(*pose).steps))
    return out


def test_the_compiled_envelope_is_this_module_and_the_header_is_current():
    assert corelib.envelope_hash() == ENV.hash
    spec = importlib.util.spec_from_file_location("protocol_codegen", CODEGEN)
    codegen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(codegen)
    assert codegen.default_envelope_path().read_text() == codegen.envelope_text("default")
    # the paper profile differs only in speeds: the same envelope; another geometry: another hash
    assert Envelope.from_rig(load_rig("paper")).hash == ENV.hash
    assert Envelope.from_rig(from_dict({"geometry": {"crank_mm": 62.0}})).hash != ENV.hash


def test_the_hosts_mirror_decides_exactly_as_the_firmware():
    rng = np.random.default_rng(7)
    checked = 0
    for _, home in _homes()[:3]:
        for cdeg in (100, 1000, 1200):
            for _ in range(3000):
                steps = home + rng.integers(-1400, 1400, 3)
                assert ENV.accepts(home, steps, cdeg) == corelib.envelope_accepts(home, steps, cdeg), (home, steps)
                checked += 1
    for _ in range(2000):
        home = np.array(ENV.nominal_home) + rng.integers(-120, 120, 3)
        assert ENV.home_ok(home) == corelib.envelope_home_ok(home)
    assert checked == 27000


@pytest.mark.parametrize("limit_deg", [10.0, HARD_MAX_TILT_DEG])
def test_every_command_the_host_may_send_is_accepted(limit_deg):
    refused = []
    for pose, home in _homes():
        assert corelib.envelope_home_ok(home)
        for t in np.linspace(0.0, limit_deg, 7):
            for a in np.linspace(0, 2 * np.pi, 24, endpoint=False):
                roll = pose[1] + math.radians(t) * math.cos(a)
                pitch = pose[2] + math.radians(t) * math.sin(a)
                steps = KIN.solve(H0, roll, pitch, clamp=True).steps
                if not corelib.envelope_accepts(home, steps, int(limit_deg * 100)):
                    refused.append((pose, t, a))
    assert not refused, refused[:5]


def test_nothing_accepted_tilts_more_than_the_limit_plus_the_margin():
    """Along 200 directions of step space from each home, the farthest accepted target."""
    rng = np.random.default_rng(3)
    worst_tilt = worst_dh = 0.0
    for pose, home in _homes()[::2]:
        dirs = rng.normal(size=(200, 3))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        for d in dirs:
            lo, hi = 0.0, 3000.0
            for _ in range(16):
                mid = 0.5 * (lo + hi)
                if corelib.envelope_accepts(home, np.rint(home + mid * d), 1000):
                    lo = mid
                else:
                    hi = mid
            steps = np.rint(home + lo * d)
            assert corelib.envelope_accepts(home, steps, 1000)
            got = KIN.forward(KIN.steps_to_angles(steps), guess=pose)
            worst_tilt = max(worst_tilt, _tilt_between(got, pose))
            worst_dh = max(worst_dh, abs(got[0] - pose[0]) * 1000)
    print(f"farthest accepted: {worst_tilt:.2f} deg from home (limit 10 + margin {MARGIN_DEG:g}), "
          f"height {worst_dh:.2f} mm")
    assert 10.0 + MARGIN_DEG - 0.5 < worst_tilt <= 10.0 + MARGIN_DEG + 0.1
    assert worst_dh <= HEIGHT_BAND_MM + 0.25  # the heave band, and the map's height error (tests/link/test_heave_envelope.py)


def test_what_the_old_travel_box_let_through_is_refused():
    """Protocol v1 clamped each axis to the travel: that box admits 39 deg, one axis at an end 13-21 deg."""
    home = ENV.nominal_home
    for axis in range(3):
        for end in (ENV.low[axis], ENV.high[axis]):
            steps = list(home)
            steps[axis] = end
            assert not corelib.envelope_accepts(home, steps, 1000)
    assert not corelib.envelope_accepts(home, [10**9, -10**9, 0], 1000)
    assert not corelib.envelope_accepts(home, [2**31 - 1, -2**31, 2**31 - 1], 1200)
    corners = [(a, b, c) for a in (ENV.low[0], ENV.high[0]) for b in (ENV.low[1], ENV.high[1])
               for c in (ENV.low[2], ENV.high[2])]
    assert not any(corelib.envelope_accepts(home, c, 1200) for c in corners)


def test_the_cap_scales_the_step_as_a_whole():
    prev = np.array(ENV.nominal_home)
    target = prev + np.array([984, -492, -492])
    out, capped = Envelope.cap(prev, target, 6000)  # 900 steps per frame at 6000 steps/s
    assert capped and list(out - prev) == [900, -450, -450]
    out, capped = Envelope.cap(prev, prev + np.array([-7, 3, 0]), 6000)
    assert not capped and list(out - prev) == [-7, 3, 0]


def test_codegen_builds_the_envelope_for_another_rig(tmp_path):
    rig = tmp_path / "long.toml"
    rig.write_text("[geometry]\ncrank_mm = 62.0\n")
    out = tmp_path / "envelope_gen.h"
    proc = subprocess.run([sys.executable, str(CODEGEN), "--rig", str(rig),
                           "--envelope-out", str(out), "--out", str(tmp_path / "p.h"),
                           "--doc-out", str(tmp_path / "PROTOCOL.md")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    assert "for the rig geometry 'long'" in text
    assert f"0x{Envelope.from_rig(from_dict({'geometry': {'crank_mm': 62.0}})).hash:08x}" in text
    bad = subprocess.run([sys.executable, str(CODEGEN), "--rig", str(tmp_path / "none.toml"),
                          "--check"], capture_output=True, text=True)
    assert bad.returncode == 2 and "no such file" in bad.stderr and "Traceback" not in bad.stderr
