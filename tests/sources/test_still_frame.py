"""One still frame of an image or a video file, or a one-line reason why there is none."""

import numpy as np
import pytest

from ballplate.core.errors import DatasetError
from ballplate.sources.video import is_video, read_still


def test_videos_are_told_from_images_by_their_suffix():
    assert is_video("clip.MP4") and is_video("a/b.webm")
    assert not is_video("frame.png") and not is_video("frame.jpg")


def test_an_image_is_read_as_it_was_written(tmp_path):
    cv2 = pytest.importorskip("cv2")
    img = np.zeros((12, 20, 3), np.uint8)
    img[3:6, 5:9] = (10, 200, 30)
    cv2.imwrite(str(tmp_path / "f.png"), img)
    assert np.array_equal(read_still(tmp_path / "f.png"), img)  # PNG is lossless


def test_an_unreadable_image_or_video_is_one_line(tmp_path):
    (tmp_path / "cut.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(DatasetError, match="not a readable image"):
        read_still(tmp_path / "cut.png")
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all")
    with pytest.raises(DatasetError, match="junk.mp4"):
        read_still(tmp_path / "junk.mp4", 3)
