"""Observations carry the ball's height (z_mm) when the camera gives its size; otherwise a one-line refusal."""

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError
from ballplate.geometry.ball_range import range_per_pixel
from ballplate.geometry.camera import PinholeCamera
from ballplate.geometry.mapping import CameraMapper, PaperLinearMapper
from ballplate.sim import SimPixy2, SimRig
from ballplate.sim.opencv_camera import SimOpenCVCamera
from ballplate.sources.dataset import DatasetSource
from ballplate.vision.height import BallHeight
from ballplate.vision.locate import BallLocator
from ballplate.vision.tracker import BallTracker

RIG = RigConfig()
QUIET = RIG.replace(camera=dataclasses.replace(RIG.camera, noise_px=0.0))
RUN1 = Path(__file__).resolve().parents[2] / "datasets" / "run1"
LENS_TO_PLATE = RIG.camera.height_mm / 1000.0


def _rig(lift: float) -> SimRig:
    sim = SimRig(QUIET, start_xy=(0.04, -0.03))
    sim.ball_height = lift  # what a plant that models flight exposes
    return sim


@pytest.mark.parametrize("lift", [0.0, 0.02, 0.05, 0.08])
def test_pixy2_blocks_give_the_height_within_a_pixel_of_width(lift):
    locator = BallLocator(height=BallHeight(CameraMapper(QUIET)))
    cam = SimPixy2(_rig(lift))
    r = QUIET.ball.radius
    floor_mm = 1000.0 * range_per_pixel(PinholeCamera.nominal(QUIET), r, LENS_TO_PLATE - r - lift)
    for _ in range(5):
        obs = locator.locate(cam.read())
        assert abs(obs.z_mm - 1000.0 * (r + lift)) <= floor_mm, (obs.z_mm, floor_mm)


@pytest.mark.parametrize("lift", [0.0, 0.05])
def test_rendered_frames_give_the_height_to_a_few_mm(lift):
    """Sub-pixel size from the tracker: at 316x208 a few mm, where a whole pixel is 15-18 mm."""
    sim = _rig(lift)
    locator = BallLocator(BallTracker(), height=BallHeight(CameraMapper(sim.rig)))
    cam = SimOpenCVCamera(sim)
    errs = [locator.locate(cam.read()).z_mm - 1000.0 * (QUIET.ball.radius + lift) for _ in range(4)]
    assert max(abs(e) for e in errs) < 5.0, errs


def test_no_ball_no_height():
    sim = SimRig(QUIET, start_xy=(0.04, -0.03))
    obs = SimPixy2(sim).frame_of(0.0, 0.0, (RIG.geometry.home_height, 0.0, 0.0))
    obs.blocks = []
    assert BallLocator(height=BallHeight(CameraMapper(QUIET))).locate(obs).z_mm is None


def _pixels_only(tmp_path: Path) -> Path:
    """run1's first frames as a recording of pixels alone: no images, no blocks."""
    out = tmp_path / "pixels"
    out.mkdir()
    meta = json.loads((RUN1 / "meta.json").read_text())
    meta["frames_dir"] = None
    (out / "meta.json").write_text(json.dumps(meta))
    rows = []
    for line in (RUN1 / "frames.jsonl").read_text().splitlines()[:20]:
        row = json.loads(line)
        row.pop("blocks", None)
        row.pop("image", None)
        rows.append(json.dumps(row))
    (out / "frames.jsonl").write_text("\n".join(rows) + "\n")
    return out


def test_a_source_without_sizes_is_refused_in_one_line(tmp_path):
    assert DatasetSource(RUN1).gives_size
    source = DatasetSource(_pixels_only(tmp_path))
    assert not source.gives_size
    with pytest.raises(BallplateError) as err:
        BallHeight(CameraMapper(RIG), source)
    assert "gives no ball size" in str(err.value) and "\n" not in str(err.value)


def test_a_mapping_without_a_camera_is_refused_in_one_line():
    with pytest.raises(BallplateError) as err:
        BallHeight(PaperLinearMapper(RIG))
    assert "has no camera" in str(err.value) and "\n" not in str(err.value)


def test_a_pixel_without_a_size_is_refused_when_measured():
    obs = SimPixy2(SimRig(QUIET)).frame_of(0.0, 0.0, (RIG.geometry.home_height, 0.0, 0.0))
    obs.pixel, obs.blocks = (158.0, 104.0), []
    with pytest.raises(BallplateError, match="no ball size"):
        BallHeight(CameraMapper(RIG)).measure(obs)


def test_the_replayed_blocks_give_the_size_again():
    """A recorded pixel with its block: the replay's size is that block's, less its end pixel."""
    source = DatasetSource(RUN1, load_frames=False)
    locator = BallLocator(height=BallHeight(CameraMapper(RIG), source))
    with source:
        obs = locator.locate(source.read())
    (block,) = obs.blocks
    assert obs.size == (block.width - 1.0, block.height - 1.0)
    assert abs(obs.z_mm - 1000.0 * RIG.ball.radius) < 20.0


def test_the_resting_ball_measures_a_detectors_edge_bias_exactly():
    """Exact sphere images whose diameters a detector cut 0.6 px short: the ball at rest on the
    tilted plate gives the 0.6 px back, and with it the lifted ball's height is exact again."""
    from ballplate.core.types import Observation
    from ballplate.geometry.camera import plate_frame
    from ballplate.vision.height import rest_size_offset
    from sphere_images import sphere_image

    cam = PinholeCamera.nominal(RIG)
    mapper = CameraMapper(RIG, cam)
    r = RIG.ball.radius
    rng = np.random.default_rng(9)

    def seen(xy, lift, pose):
        R, origin = plate_frame(RIG, pose)
        u, v, w, h = sphere_image(cam, origin + R @ np.array([xy[0], xy[1], r + lift]), r)
        return Observation(t=0.0, frame_index=0, pixel=(u, v), size=(w - 0.6, h - 0.6))

    poses = [(RIG.geometry.home_height, rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)) for _ in range(5)]
    rest = [seen((rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)), 0.0, p) for p in poses]
    offset = rest_size_offset(mapper, rest, r, poses)
    assert offset == pytest.approx(0.6, abs=1e-5)
    stage = BallHeight(mapper, size_offset_px=offset)
    obs = seen((0.05, -0.07), 0.065, poses[0])
    assert stage.measure(obs, poses[0])[2] == pytest.approx(r + 0.065, abs=1e-6)
    assert obs.z_mm == pytest.approx(1000.0 * (r + 0.065), abs=1e-3)
