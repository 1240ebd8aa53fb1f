"""Calibration files checked where they are read: what a real camera can be, refused in one line.

The files of the issue passed ``calibration show`` and crashed later (a singular
homography, fx = fy = 1e-300: ``balance --live`` crashed after the motors were enabled;
a homography scaled 1e6 put the estimate 148 m away). They are now refused at
``calibration show`` and before ``balance --live`` opens the port.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_in_process import run_main

from ballplate.calibration.calibfile import (CalibrationData, CameraSection, PlateSection, PointsSection,
                                             calibration_meta, load_calibration, read_calibration)
from ballplate.core.config import RigConfig
from ballplate.core.errors import CalibrationError
from ballplate.geometry.camera import PinholeCamera
from ballplate.geometry.mapping import PointMapper

RIG = RigConfig()
ROOT = Path(__file__).resolve().parents[2]


def nominal_camera() -> CameraSection:
    cam = PinholeCamera.nominal(RIG)
    return CameraSection(cam.width, cam.height, cam.K.copy(), cam.dist.copy(), 0.1)


def nominal_points() -> PointsSection:
    """A point calibration equivalent to the nominal camera at the ball's height, level: a homography."""
    cam = PinholeCamera.nominal(RIG)
    f = cam.K[0, 0]
    z = RIG.camera.height_mm / 1000.0 - RIG.ball.radius
    # the sketch's axis swap: plate x along image v, plate y along image u (camera yaw 0)
    H = np.array([[0.0, z / f, -z / f * cam.K[1, 2]], [z / f, 0.0, -z / f * cam.K[0, 2]], [0.0, 0.0, 1.0]])
    return PointsSection("homography", H, 0.0, (cam.K[0, 2], cam.K[1, 2]), 1.0, 2.0, 9, 316, 208)


def write(tmp_path, name, camera=None, points=None, plate=None) -> Path:
    return CalibrationData(board="test", source="test", camera=camera, points=points, plate=plate).write(
        tmp_path / name)


def test_the_nominal_calibrations_pass(tmp_path):
    read_calibration(write(tmp_path, "cam.toml", camera=nominal_camera()))
    p = write(tmp_path, "pts.toml", points=nominal_points())
    mapper = PointMapper(read_calibration(p).points)
    x, y = mapper.to_plate(158.0, 104.0 + 50.0)
    assert abs(y) < 1e-9 and 0.05 < x < 0.12  # 50 px down the image is about 80 mm along +x


def test_a_runs_meta_names_its_calibration_file_and_holds_its_content(tmp_path):
    assert calibration_meta(None) is None
    path = write(tmp_path, "cam.toml", camera=nominal_camera())
    meta = calibration_meta(path)
    assert meta["path"] == str(path) and meta["board"] == "test"
    cam = PinholeCamera.nominal(RIG)
    assert (meta["camera"]["width"], meta["camera"]["height"]) == (cam.width, cam.height)
    assert meta["camera"]["matrix"][0][0] == pytest.approx(cam.K[0, 0])


@pytest.mark.parametrize("change,why", [
    (lambda K: K.__setitem__((0, 0), 1e-300) or K.__setitem__((1, 1), 1e-300), "not a focal length"),
    (lambda K: K.__setitem__((0, 0), 1e7), "not a focal length"),
    (lambda K: K.__setitem__((1, 1), K[0, 0] * 5), "square"),
    (lambda K: K.__setitem__((0, 2), 5000.0), "principal point"),
    (lambda K: K.__setitem__((0, 1), K[0, 0]), "skew"),
])
def test_implausible_intrinsics_are_refused(tmp_path, change, why):
    cam = nominal_camera()
    change(cam.K)
    path = write(tmp_path, "bad.toml", camera=cam)
    with pytest.raises(CalibrationError, match=why):
        read_calibration(path)


def test_wild_distortion_and_plate_pose_are_refused(tmp_path):
    cam = nominal_camera()
    cam.dist = np.array([1e6, 0, 0, 0, 0.0])
    with pytest.raises(CalibrationError, match="distortion"):
        read_calibration(write(tmp_path, "d.toml", camera=cam))
    plate = PlateSection(np.zeros(3), np.array([0.0, 0.0, 1e6]), 0.1)
    with pytest.raises(CalibrationError, match="not plausible"):
        read_calibration(write(tmp_path, "p.toml", camera=nominal_camera(), plate=plate))


def test_singular_and_scaled_homographies_are_refused(tmp_path):
    pts = nominal_points()
    pts.H = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]])  # rank 2
    with pytest.raises(CalibrationError, match="singular"):
        read_calibration(write(tmp_path, "s.toml", points=pts))
    pts = nominal_points()
    pts.H[:2] *= 1e6  # plate coordinates a million times too large
    with pytest.raises(CalibrationError, match="would span"):
        read_calibration(write(tmp_path, "big.toml", points=pts))
    pts = nominal_points()
    pts.H = pts.H * 1e6  # the same homography (it is defined up to scale): accepted
    read_calibration(write(tmp_path, "same.toml", points=pts))
    pts = nominal_points()
    pts.H[2] = [0.0, 0.02, -2.0]  # a horizon through the middle of the image
    with pytest.raises(CalibrationError, match="horizon"):
        read_calibration(write(tmp_path, "h.toml", points=pts))
    pts = nominal_points()
    pts.k1 = 1e-3  # folds the image corners back over
    with pytest.raises(CalibrationError, match="folds"):
        read_calibration(write(tmp_path, "k.toml", points=pts))


def test_a_point_fit_without_its_size_is_judged_at_the_rigs(tmp_path):
    pts = nominal_points()
    pts.width = pts.height = 0
    pts.H[:2] *= 1e6
    path = write(tmp_path, "nosize.toml", points=pts)
    read_calibration(path)  # nothing to judge the footprint by
    with pytest.raises(CalibrationError, match="would span"):
        load_calibration(path, RIG)


def test_cli_refuses_them_in_one_line_before_the_rig_is_touched(tmp_path):
    cam = nominal_camera()
    cam.K[0, 0] = cam.K[1, 1] = 1e-300
    path = write(tmp_path, "tiny.toml", camera=cam)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    show = subprocess.run([sys.executable, "-m", "ballplate", "calibration", "show", str(path)],
                          capture_output=True, text=True, env=env)
    assert show.returncode == 2 and len(show.stderr.strip().splitlines()) == 1, show.stderr
    assert "not a focal length" in show.stderr
    # the port does not exist: the calibration is refused first, so nothing is opened at all (through main() in
    # this process: tests/app/test_live_balance.py runs balance --live as a process)
    code, _, err = run_main(["balance", "--live", "--port", str(tmp_path / "nope"), "--calibration", str(path)])
    assert code == 2 and "not a focal length" in err and "Traceback" not in err


def test_a_calibration_named_by_the_environment_must_exist(tmp_path, monkeypatch):
    """$BALLPLATE_CALIBRATION with a typo is refused, not silently replaced by the nominal camera."""
    monkeypatch.setenv("BALLPLATE_CALIBRATION", str(tmp_path / "missing.toml"))
    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    code, out, err = run_main(["track", "--replay", "datasets/run1/frames", "--frames", "2"])
    assert code == 2, out + err
    assert err.strip().count("\n") == 0 and "missing.toml" in err and "does not exist" in err


@pytest.mark.parametrize("where", ["cwd", "env"])
def test_a_mapping_asked_for_by_name_is_not_overridden_by_a_calibration_found(tmp_path, monkeypatch, where):
    """``--mapping paper-linear`` (or ``camera``) means that mapping, even with a calibration file in a
    default place; only with no mapping named is the found file used."""
    from ballplate.calibration.mapper_choice import choose_mapper

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "cfg"))
    monkeypatch.delenv("BALLPLATE_CALIBRATION", raising=False)
    found = write(tmp_path, "calibration.toml" if where == "cwd" else "elsewhere.toml", camera=nominal_camera())
    if where == "env":
        monkeypatch.setenv("BALLPLATE_CALIBRATION", str(found))
    assert choose_mapper(RIG).kind == "calibration"
    assert choose_mapper(RIG, mapping="paper-linear").kind == "paper-linear"
    assert choose_mapper(RIG, mapping="camera").kind == "camera"
    assert choose_mapper(RIG, mapping="camera").calibration is None
