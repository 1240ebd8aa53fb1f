"""Pixy2 point calibration: recorded blocks at marks -> fitted map, residuals, file, mapper."""

import csv

import numpy as np
import pytest

from ballplate.calibration.calibfile import load_calibration, read_calibration
from ballplate.calibration.points import DEFAULT_MARKS, average_marks, collect_live, fit_points, read_marks
from ballplate.cli import main
from ballplate.core.config import RigConfig
from ballplate.core.errors import CalibrationError
from ballplate.core.types import Observation
from ballplate.geometry.camera import PinholeCamera, plate_to_pixel
from ballplate.geometry.mapping import PointMapper

RIG = RigConfig()
HOME = (RIG.geometry.home_height, 0.0, 0.0)


def lens_camera():
    """The nominal Pixy2 with a real lens's barrel distortion, a little off centre and turned."""
    cam = PinholeCamera.nominal(RIG)
    cam.dist = np.array([-0.18, 0.05, 0.0, 0.0, 0.0])
    cam.c_b = cam.c_b + np.array([0.008, -0.005, 0.0])
    c, s = np.cos(0.05), np.sin(0.05)
    cam.R_bc = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ cam.R_bc
    return cam


def record(path, cam, marks, n=40, noise=0.4, seed=0):
    """What a Pixy2 reports with the ball on each mark: noisy centroids rounded to whole pixels."""
    rng = np.random.default_rng(seed)
    frame = 0
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "t_s", "u_px", "v_px", "mark"])
        for name, (x, y) in marks.items():
            uv = plate_to_pixel(cam, RIG, np.array([[x, y]]) / 1000.0, HOME, RIG.ball.radius)[0]
            for _ in range(n):
                u, v = np.floor(uv + rng.normal(0, noise, 2) + 0.5)
                if rng.random() < 0.05:  # a stray blob now and then
                    u, v = u + 40, v - 30
                w.writerow([frame, f"{frame / 60:.4f}", int(u), int(v), name])
                frame += 1
            w.writerow([frame, f"{frame / 60:.4f}", "", "", name])  # a frame with no ball
            frame += 1


def test_points_fit_from_recording(tmp_path, capsys):
    cam = lens_camera()
    rec = tmp_path / "points.csv"
    record(rec, cam, DEFAULT_MARKS)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--points", "--blocks", str(rec), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "9 of 9 marks" in text and "residual RMS" in text
    data = read_calibration(out)
    assert data.points.model == "homography+radial" and data.points.rms_mm < 0.6
    mapper = load_calibration(out, RIG).mapper()
    assert isinstance(mapper, PointMapper)
    # inside the ring of marks the fitted map is good to about a millimetre at level
    rng = np.random.default_rng(1)
    xy = rng.uniform(-90, 90, (200, 2)) / 1000.0
    xy = xy[np.hypot(*xy.T) < 0.1]
    px = plate_to_pixel(cam, RIG, xy, HOME, RIG.ball.radius)
    est = np.array([mapper.to_plate(u, v) for u, v in px])
    err = np.hypot(*(est - xy).T) * 1000
    assert err.max() < 1.5
    u, v = mapper.to_pixel(*xy[0])
    assert np.allclose(mapper.to_plate(u, v), xy[0], atol=1e-7)


def test_points_homography_only_with_few_marks(tmp_path):
    marks = {k: DEFAULT_MARKS[k] for k in ("centre", "x+", "x-", "y+", "y-")}
    rec = tmp_path / "points.csv"
    record(rec, PinholeCamera.nominal(RIG), marks, noise=0.0)
    from ballplate.calibration.points import read_blocks

    samples, size = read_blocks(rec)
    assert size is None
    sec = fit_points(average_marks(marks, samples), 316, 208)
    assert sec.model == "homography" and sec.rms_mm < 0.5


def test_points_bad_input(tmp_path, capsys):
    rec = tmp_path / "points.csv"
    marks = {k: DEFAULT_MARKS[k] for k in ("centre", "x+", "y+")}
    record(rec, PinholeCamera.nominal(RIG), marks)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--points", "--blocks", str(rec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "too few marks" in err[0] and not out.exists()
    bad = tmp_path / "marks.csv"
    bad.write_text("name,x_mm\nc,0\n")
    assert main(["calibrate", "--points", "--blocks", str(rec), "--marks", str(bad), "--out", str(out)]) == 2
    assert "name,x_mm,y_mm" in capsys.readouterr().err
    assert main(["calibrate", "--points", "--out", str(out)]) == 2
    assert "--blocks" in capsys.readouterr().err
    with pytest.raises(Exception, match="unknown marks"):
        average_marks({"centre": (0, 0)}, {"nowhere": [(1.0, 2.0)] * 5})
    assert read_marks(None) == DEFAULT_MARKS


class FakeSource:
    """A block source that sees the ball where the 'user' put it (the interactive path)."""

    def __init__(self, cam):
        self.cam, self.mark, self.k = cam, (0.0, 0.0), 0

    def read(self):
        self.k += 1
        if self.k % 7 == 0:
            return Observation(self.k / 60, self.k, None)
        uv = plate_to_pixel(self.cam, RIG, np.array([self.mark]) / 1000.0, HOME, RIG.ball.radius)[0]
        return Observation(self.k / 60, self.k, (float(np.round(uv[0])), float(np.round(uv[1]))))


def test_interactive_collection_prompts_per_mark():
    cam = PinholeCamera.nominal(RIG)
    src = FakeSource(cam)
    names = iter(DEFAULT_MARKS.items())
    prompts = []

    def ask(prompt):
        prompts.append(prompt)
        src.mark = next(names)[1]
        return ""

    samples = collect_live(src, DEFAULT_MARKS, 10, ask=ask, say=lambda s: None)
    assert len(prompts) == 9 and "mark 'centre'" in prompts[0]
    sec = fit_points(average_marks(DEFAULT_MARKS, samples), 316, 208)
    assert sec.marks == 9 and sec.rms_mm < 1.0


def test_points_from_a_recorded_dataset(tmp_path, capsys):
    from ballplate.sources.dataset_format import DatasetWriter

    cam = lens_camera()
    src = FakeSource(cam)
    ds = tmp_path / "marks-run"
    names = iter(DEFAULT_MARKS.items())

    def ask(prompt):
        src.mark = next(names)[1]

    with DatasetWriter(ds, {"source": "test", "width_px": 316, "height_px": 208, "synthetic": True}) as w:
        collect_live(src, DEFAULT_MARKS, 12, ask=ask, say=lambda s: None, writer=w)
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--points", "--blocks", str(ds), "--out", str(out)]) == 0
    assert "9 of 9 marks" in capsys.readouterr().out
    assert read_calibration(out).points.marks == 9
    empty = tmp_path / "nomarks"
    with DatasetWriter(empty, {"source": "test"}) as w:
        w.write_frame(Observation(0.0, 0, (1.0, 2.0)))
    assert main(["calibrate", "--points", "--blocks", str(empty), "--out", str(out)]) == 2
    assert "no rows with a 'mark' column" in capsys.readouterr().err


def test_the_marks_blocks_come_from_a_recording_or_a_port_and_too_few_samples_is_refused_first():
    from ballplate.calibration.points import mark_samples

    with pytest.raises(CalibrationError, match="--blocks FILE .* or --port PORT"):
        mark_samples(DEFAULT_MARKS, (316, 208))
    # refused before the port is opened: a port that does not exist is never reached
    with pytest.raises(CalibrationError, match="--samples: need at least 3"):
        mark_samples(DEFAULT_MARKS, (316, 208), port="/nonexistent/ttyPIXY", samples=2)
