"""Sources: image folders, videos, datasets and cameras, their bounds and their bad input."""

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from ballplate.core.errors import DatasetError, DeviceError
from ballplate.core.types import Observation
from ballplate.sources.base import Source
from ballplate.sources.dataset import DatasetSource
from ballplate.sources.dataset_format import DatasetWriter
from ballplate.sources.images import ImageFolderSource, read_image
from ballplate.sources.open import open_source
from ballplate.sources.video import CameraSource, VideoSource

FOOTAGE = Path(__file__).resolve().parents[2] / "datasets" / "real-footage"
CLIP = FOOTAGE / "clip_3200-4299.mp4"


def _folder(tmp_path, n=6):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in range(n):
        img = np.full((20, 30, 3), 10 * i, np.uint8)
        cv2.imwrite(str(folder / f"f{i:02d}.{'png' if i % 2 else 'jpg'}"), img)
    (folder / "notes.txt").write_text("not an image")
    return folder


def test_image_folder_in_name_order_with_bad_files_skipped(tmp_path):
    folder = _folder(tmp_path)
    data = (folder / "f03.png").read_bytes()
    (folder / "f03.png").write_bytes(data[: len(data) // 2])  # truncated PNG
    jpg = (folder / "f04.jpg").read_bytes()
    (folder / "f04.jpg").write_bytes(jpg[:-40])  # truncated JPEG: OpenCV would half-decode it
    (folder / "f05.png").write_bytes(b"garbage")
    warnings = []
    with ImageFolderSource(folder, fps=10, warn=warnings.append) as src:
        obs = list(src)
    assert isinstance(src, Source)
    assert [o.frame_index for o in obs] == [0, 1, 2]
    assert [o.t for o in obs] == [0.0, 0.1, 0.2]
    assert int(obs[2].frame[0, 0, 0]) in range(18, 23) and obs[0].pixel is None
    assert src.skipped == 3 and len(warnings) == 3 and "f03.png" in warnings[0]


def test_bounds_frames_and_duration(tmp_path):
    folder = _folder(tmp_path)
    assert len(list(ImageFolderSource(folder, frames=2))) == 2
    assert len(list(ImageFolderSource(folder, fps=10, duration=0.25))) == 3  # t = 0, 0.1, 0.2
    with pytest.raises(DatasetError):
        ImageFolderSource(folder, frames=-1)


def test_missing_and_empty_paths_are_dataset_errors(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        open_source(replay=tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="no PNG or JPEG"):
        open_source(replay=tmp_path / "empty")
    with pytest.raises(DatasetError, match="exactly one"):
        open_source()
    bogus = tmp_path / "video.mp4"
    bogus.write_bytes(b"\x00" * 1000)
    with pytest.raises(DatasetError, match="not a readable video"):
        with open_source(replay=bogus):
            pass
    with pytest.raises(DatasetError, match="single image"):
        open_source(replay=FOOTAGE / "2018-12-19-220215.jpg")


def test_video_source_reads_the_real_clip_with_its_rate():
    with open_source(replay=CLIP, frames=50) as src:
        assert isinstance(src, VideoSource)
        obs = list(src)
    assert len(obs) == 50 and src.fps == pytest.approx(11.0)
    assert obs[11].t == pytest.approx(1.0) and obs[0].frame.shape == (480, 640, 3)


def test_truncated_video_skips_and_counts_instead_of_failing(tmp_path):
    cut = tmp_path / "cut.avi"
    writer = cv2.VideoWriter(str(cut), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (64, 48))
    for i in range(40):
        writer.write(np.full((48, 64, 3), i * 5, np.uint8))
    writer.release()
    data = cut.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])  # the file ends in the middle of its frames
    warnings = []
    with open_source(replay=cut, warn=warnings.append) as src:
        n = len(list(src))
    assert 0 < n < 40
    assert warnings  # told, not silent


def test_dataset_source_replays_frames_or_blocks(tmp_path):
    frame = cv2.imread(str(FOOTAGE / "2018-12-19-220215.jpg"))
    with DatasetWriter(tmp_path / "with", {"fps": 25.0}, save_frames="jpg") as w:
        for i in range(4):
            w.write_frame(Observation(t=i / 25, frame_index=i, pixel=(1.0, 2.0), frame=frame))
    (tmp_path / "with" / "frames" / "000002.jpg").write_bytes(b"\xff\xd8broken")
    warnings = []
    with open_source(replay=tmp_path / "with", warn=warnings.append) as src:
        assert isinstance(src, DatasetSource) and src.has_frames and src.fps == 25.0
        obs = list(src)
    assert [o.frame_index for o in obs] == [0, 1, 3] and src.skipped == 1
    assert obs[0].frame.shape == (480, 640, 3) and obs[0].pixel is None  # re-tracked downstream
    with DatasetWriter(tmp_path / "blocks", {"fps": 60.0}) as w:
        w.write_frame(Observation(t=0.0, frame_index=0, pixel=(3.0, 4.0)))
    obs = list(open_source(replay=tmp_path / "blocks"))
    assert obs[0].pixel == (3.0, 4.0) and obs[0].frame is None


def test_read_image_none_for_missing_or_broken(tmp_path):
    assert read_image(tmp_path / "none.png") is None
    shutil.copy(FOOTAGE / "2018-12-19-220215.jpg", tmp_path / "ok.jpg")
    assert read_image(tmp_path / "ok.jpg").shape == (480, 640, 3)


def test_camera_that_does_not_exist_is_a_device_error():
    # no camera device exists in this sandbox or CI; index 97 will not exist anywhere
    with pytest.raises(DeviceError, match="--camera 97"):
        CameraSource(97).open()
