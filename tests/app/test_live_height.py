"""``balance --live`` measures and estimates the ball's height where the camera gives its size and
the mapping has a camera (as ``balance --sim`` does); the sketch's linear map stays flat. Against the
virtual rig with the ball dropped from 60 mm: the estimate flies while the true ball is in the air,
counts impacts, and is back on the plate once the true ball rolls."""

import io

import pytest

from ballplate.app.balance import BalanceOptions, balance
from ballplate.calibration.calibfile import CalibrationData, CameraSection
from ballplate.control.estimator_3d import estimated_hops
from ballplate.core.config import G, load_rig
from ballplate.emulation.virtual_rig import VirtualRig
from ballplate.geometry.camera import PinholeCamera

H = 0.06


@pytest.fixture
def nominal_calibration(tmp_path):
    """The virtual rig's camera is the rig's nominal one: calibrate it exactly."""
    cam = PinholeCamera.nominal(load_rig())
    path = tmp_path / "calibration.toml"
    CalibrationData(board="nominal", source="test", camera=CameraSection(cam.width, cam.height, cam.K,
                                                                         cam.dist, 0.0)).write(path)
    return path


def _dropped_live_run(tmp_path, **options):
    rig = load_rig()
    with VirtualRig(rig, start_xy=(0.0, 0.0), start_z=H, path=str(tmp_path / "tty"), out=io.StringIO()) as vr:
        report = balance(BalanceOptions(mode="live", port=vr.path, duration_s=2.0, progress=False, **options))
        impacts = vr.sim.impacts
    return report.result.records, impacts


def test_live_with_a_camera_mapping_estimates_the_height(tmp_path, nominal_calibration):
    records, impacts = _dropped_live_run(tmp_path, calibration=str(nominal_calibration))
    e = load_rig().ball.restitution
    assert len(impacts) >= 3 and impacts[0].approach == pytest.approx((2 * G * H) ** 0.5, rel=0.02)
    states = [r.est for r in records if r.est is not None and r.est.valid]
    n, apexes = estimated_hops(states)
    assert n >= 1 and apexes, "the estimate never left the plate"
    # the first hop the loop sees is at most the drop itself, and well above a rolling ball's noise
    assert 0.005 < max(apexes) <= H + 0.015  # 0.015: one pixel of Pixy2 width in height at this range
    assert max(apexes) >= e ** 4 * H - 0.015
    # the true ball rolls from its last impact on (a rebound below the rest speed): by 1.5 s so does
    # the estimate, within a pixel's worth of height
    settled = [s for r, s in zip(records, (r.est for r in records)) if r.t > 1.5 and s is not None and s.valid]
    assert settled and all(s.mode == "rolling" and abs(s.z) < 0.015 for s in settled)


def test_live_with_the_paper_linear_map_stays_flat(tmp_path):
    records, impacts = _dropped_live_run(tmp_path, mapping="paper-linear", uncalibrated=True)
    assert len(impacts) >= 3  # the ball did bounce
    states = [r.est for r in records if r.est is not None and r.est.valid]
    assert states and all(s.mode != "flight" and s.z == 0.0 for s in states)
