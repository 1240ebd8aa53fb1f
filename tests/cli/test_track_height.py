"""``ballplate track --height``: the CSV's ``z_mm`` is the ball centre's height above the plate,
measured from its apparent size, on rendered frames of a ball at known heights; a mapping or a
source that cannot give a height is one line, exit 2, and nothing written."""

import csv
import json
import shutil
from pathlib import Path

import cv2
import pytest

from ballplate.cli import main
from ballplate.core.config import load_rig
from ballplate.vision.render import RigRenderer

ROOT = Path(__file__).resolve().parents[2]
RUN1 = ROOT / "datasets" / "run1"
LIFTS_M = (0.0, 0.005, 0.02, 0.04, 0.08)  # the ball's bottom above the plate's top surface
# the tracker's sub-pixel diameter is good to about a third of a pixel on these frames
DIAMETER_PX = 0.35


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _height_per_px(rig, lift_m, radius_px):
    """mm of height one pixel of diameter is worth at this lift (pinhole: D_px = f 2R / range, so
    d range / d D_px = range / D_px), the camera's optical axis down onto the level plate."""
    camera_above_surface = rig.camera.height_mm  # the camera's height above the plate's top surface
    range_mm = camera_above_surface - (lift_m * 1000.0 + rig.ball.radius * 1000.0)
    return range_mm / (2.0 * radius_px)


def _blocks_only(dst, blocks=True):
    """A copy of run1 without its frames (its recorded blocks, or with ``blocks`` False the pixels alone)."""
    shutil.copytree(RUN1, dst, ignore=shutil.ignore_patterns("*.jpg"))
    meta = json.loads((dst / "meta.json").read_text())
    meta.pop("frames_dir", None)
    (dst / "meta.json").write_text(json.dumps(meta))
    rows = [json.loads(line) for line in (dst / "frames.jsonl").read_text().splitlines() if line.strip()]
    for row in rows:
        row.pop("image", None)
        if not blocks:
            row.pop("blocks", None)
    (dst / "frames.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return dst


def test_track_height_measures_a_ball_at_known_heights(tmp_path, capsys):
    rig = load_rig()
    renderer = RigRenderer(rig)
    folder = tmp_path / "frames"
    folder.mkdir()
    truths = []
    for k, lift in enumerate(LIFTS_M):
        frame, truth = renderer.render((0.03, -0.02), None, None, height=lift)
        cv2.imwrite(str(folder / f"f{k:03d}.png"), frame)
        truths.append((lift, truth["radius_px"]))
    out = tmp_path / "z.csv"
    assert main(["track", "--replay", str(folder), "--height", "--mapping", "camera", "--out", str(out),
                 "--no-progress", "--no-estimator"]) == 0
    rows = _rows(out)
    assert list(rows[0]) == ["frame", "t_s", "detected", "u_px", "v_px", "x_mm", "y_mm", "z_mm", "rejected"]
    assert len(rows) == len(LIFTS_M)
    for row, (lift, radius_px) in zip(rows, truths):
        centre_mm = lift * 1000.0 + rig.ball.radius * 1000.0
        tol = DIAMETER_PX * _height_per_px(rig, lift, radius_px)
        assert float(row["z_mm"]) == pytest.approx(centre_mm, abs=tol), (lift, row["z_mm"], tol)
    # heights grow with the lift: the size, not the position, carries them
    zs = [float(r["z_mm"]) for r in rows]
    assert zs == sorted(zs) and zs[-1] - zs[0] > 60.0


def test_track_without_height_keeps_its_columns(tmp_path, capsys):
    out = tmp_path / "c.csv"
    assert main(["track", "--replay", str(RUN1), "--frames", "3", "--out", str(out), "--no-progress"]) == 0
    assert list(_rows(out)[0]) == ["frame", "t_s", "detected", "u_px", "v_px", "x_mm", "y_mm", "rejected"]


def test_track_height_refuses_a_source_without_sizes(tmp_path, capsys):
    ds = _blocks_only(tmp_path / "pixels", blocks=False)
    out = tmp_path / "never.csv"
    assert main(["track", "--replay", str(ds), "--height", "--mapping", "camera", "--out", str(out),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gives no ball size" in err[0]
    assert not out.exists()
