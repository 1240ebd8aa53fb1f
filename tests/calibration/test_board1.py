"""The rendered board1 set (known camera, lens and plate pose): calibration must recover the truth.

Targets: focal lengths within 0.5 %, principal point within 1 px, plate pose
within 1 mm and 0.1 deg; then the tilt-aware mapping built from the result is
under 0.5 mm over the plate, level and at the tilt limit, where the paper's
linear map errs by centimetres.
"""

import math
import shutil
import subprocess
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.calibration.boards import BoardSpec
from ballplate.calibration.calibfile import load_calibration, rodrigues
from ballplate.calibration.mapping_eval import mapping_errors
from ballplate.calibration.render import board1_camera
from ballplate.calibration.run import run_board
from ballplate.calibration.views import open_views
from ballplate.core.config import RigConfig
from ballplate.core.errors import CalibrationError
from ballplate.geometry.mapping import CameraMapper, PaperLinearMapper

DATA = Path(__file__).resolve().parents[2] / "datasets" / "board1"
TRUTH = tomllib.loads((DATA / "truth.toml").read_text())
RIG = RigConfig()


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("b1") / "calibration.toml"
    spec = BoardSpec.parse(TRUTH["board"])
    run = run_board(spec, open_views(DATA / "intrinsics"), "intrinsics", open_views(DATA / "plate"), "plate",
                    out, offset_mm=tuple(TRUTH["board_offset_mm"]), thickness_mm=TRUTH["board_thickness_mm"],
                    lift=RIG.ball.radius, progress=False, keep_images=True)
    return run, out


def test_intrinsics_within_targets(result):
    run, _ = result
    K = run.intrinsics.K
    Kt = np.array(TRUTH["camera"]["matrix"])
    assert abs(K[0, 0] / Kt[0, 0] - 1) < 0.005 and abs(K[1, 1] / Kt[1, 1] - 1) < 0.005
    assert abs(K[0, 2] - Kt[0, 2]) < 1.0 and abs(K[1, 2] - Kt[1, 2]) < 1.0
    assert run.intrinsics.rms_px < 0.1
    # the view whose board is cut by the frame edge is named, and so is the one with a mis-found corner
    assert any(r.name == "view19.png" and "no 9x6 chessboard" in r.reason for r in run.views.rejections)
    assert [n for n, _ in run.intrinsics.rejected] == ["view02.png"]


def test_plate_pose_within_targets(result):
    run, _ = result
    p = run.data.plate
    R_err = rodrigues(p.rvec).T @ rodrigues(TRUTH["plate"]["rvec"])
    angle = math.degrees(math.acos(min(1.0, (np.trace(R_err) - 1) / 2)))
    assert angle < 0.1
    assert np.linalg.norm(p.tvec * 1000 - np.array(TRUTH["plate"]["tvec_mm"])) < 1.0
    d = p.derived
    assert d["axis_swap"] is True  # image v runs along plate x, as the sketch's m_y -> x swap says
    assert abs(d["plate_x_image_deg"] - 90) < 10 and 1.4 < d["mm_per_px"] < 1.7


def test_loaded_camera_matches_the_true_camera_in_the_base_frame(result):
    _, out = result
    cal = load_calibration(out, RIG)
    cam, truth = cal.camera, board1_camera(RIG)
    assert np.linalg.norm(cam.c_b - truth.c_b) * 1000 < 1.0
    R = cam.R_bc.T @ truth.R_bc
    assert math.degrees(math.acos(min(1.0, (np.trace(R) - 1) / 2))) < 0.1
    assert isinstance(cal.mapper(), CameraMapper)


def test_tilt_aware_mapping_beats_the_linear_map(result):
    _, out = result
    cal = load_calibration(out, RIG)
    rows = mapping_errors(RIG, board1_camera(RIG), {"paper": PaperLinearMapper(RIG), "ours": cal.mapper()},
                          step_mm=25.0)
    ours = [r for r in rows if r.mapper == "ours"]
    paper = [r for r in rows if r.mapper == "paper"]
    assert len(ours) == 4 and all(r.points > 100 for r in ours)
    assert all(r.max_mm < 0.5 for r in ours)
    assert all(r.mean_mm > 5.0 for r in paper)


def test_loader_rejects_another_camera_size(result, tmp_path):
    _, out = result
    rig = RigConfig().replace(camera=RigConfig().camera.__class__(width_px=640, height_px=400))
    with pytest.raises(CalibrationError, match="316x208 camera but the rig's camera is 640x400"):
        load_calibration(out, rig)


def test_report_and_rerun(result, tmp_path):
    from ballplate.calibration.report import write_report, write_rerun

    run, _ = result
    spec = BoardSpec.parse(TRUTH["board"])
    files = write_report(run, spec, RIG, tmp_path / "rep")
    names = {f.name for f in files}
    assert {"errors.png", "coverage.png", "preview.png", "view19.png", "plate00.png"} <= names
    prev = cv2.imread(str(tmp_path / "rep" / "preview.png"))
    assert prev is not None and prev.shape[1] >= 316
    rrd = write_rerun(run, tmp_path / "cal.rrd")
    exe = shutil.which("rerun")
    assert exe, "the rerun CLI comes with rerun-sdk"
    proc = subprocess.run([exe, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_calibrated_mapping_against_the_simulated_camera(result):
    """The simulator's own projector (sim/projection.py) with board1's true camera is the truth here."""
    from ballplate.geometry.projection import BallProjector

    _, out = result
    mapper = load_calibration(out, RIG).mapper()
    proj = BallProjector(board1_camera(RIG), RIG)
    rng = np.random.default_rng(7)
    tilt = math.radians(RIG.loop.max_tilt_deg)
    worst, n = 0.0, 0
    for _ in range(400):
        x, y = rng.uniform(-0.2, 0.2, 2)
        a = rng.uniform(0, 2 * math.pi)
        t = tilt * math.sqrt(rng.uniform())
        pose = (RIG.geometry.home_height + rng.uniform(-0.005, 0.005), t * math.cos(a), t * math.sin(a))
        u, v, _, _ = proj.project(x, y, RIG.ball.radius, *pose)
        if not (0 <= u <= 315 and 0 <= v <= 207):
            continue
        ex, ey = mapper.to_plate(u, v, pose)
        worst = max(worst, math.hypot(ex - x, ey - y))
        n += 1
    assert n > 150 and worst * 1000 < 0.5
