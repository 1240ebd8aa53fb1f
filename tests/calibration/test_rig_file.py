"""The rig file: what a run changed, saved into it with its comments, or nothing written at all."""

import math
import tomllib
from pathlib import Path

import pytest

from ballplate.calibration.rig_file import (already_identified, backup_path, changed_values, load_rig, rig_from_text,
                                            save_level_offsets, save_rig_text)
from ballplate.core.errors import ConfigError

RIG = """\
# the bench rig, built 2026-12-01
profile = "default"

[plate]  # the acrylic disc
level_sigma_deg = 0.0  # not measured yet

[ball]
diameter_mm = 40.0  # a steel ball
"""


def test_changed_values_are_the_keys_whose_values_differ():
    old = {"name": "a", "plate": {"level_offset_roll_deg": 0.0, "radius_mm": 150.0},
           "camera": {"latency_frames": 1.3, "fps": 60}}
    new = {"name": "b", "plate": {"level_offset_roll_deg": 0.25, "radius_mm": 150.0},
           "camera": {"latency_frames": 1.3, "fps": 60}, "identified": {"run": "x", "deep": {"k": 1}}}
    assert changed_values(old, new) == {"plate": {"level_offset_roll_deg": 0.25},
                                        "identified": {"run": "x"}, "identified.deep": {"k": 1}}


def test_the_backup_sits_beside_the_file():
    assert backup_path(Path("/x/my-rig.toml")) == Path("/x/my-rig.toml.bak")


def test_level_offsets_are_saved_with_every_comment_kept(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(RIG)
    save_level_offsets(path, 0.25, -0.5)
    text = path.read_text()
    assert "# the bench rig, built 2026-12-01" in text and "diameter_mm = 40.0  # a steel ball" in text
    plate = load_rig(str(path)).plate
    assert (plate.level_offset_roll_deg, plate.level_offset_pitch_deg) == (0.25, -0.5)
    assert plate.level_offset == pytest.approx((math.radians(0.25), math.radians(-0.5)))
    assert not backup_path(path).exists()


def test_a_text_that_breaks_the_rig_is_refused_with_nothing_written(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(RIG)
    broken = RIG.replace("diameter_mm = 40.0", "diameter_mm = -3.0")
    with pytest.raises(ConfigError, match="would not make a valid rig file"):
        save_rig_text(path, broken, old_text=RIG)
    assert path.read_text() == RIG and not backup_path(path).exists()


def test_the_old_text_is_kept_when_asked(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(RIG)
    new = RIG + "\n[camera]\nlatency_frames = 1.5\n"
    assert save_rig_text(path, new, old_text=RIG) == backup_path(path)
    assert backup_path(path).read_text() == RIG and path.read_text() == new
    assert rig_from_text(new, path).camera.latency_frames == 1.5


def test_a_levelled_or_identified_file_says_so():
    assert already_identified(RIG, rig_from_text(RIG, "rig.toml")) == ""
    levelled = RIG.replace("level_sigma_deg = 0.0", "level_offset_roll_deg = 0.2")
    assert "level offsets (0.2, 0)" in already_identified(levelled, rig_from_text(levelled, "rig.toml"))
    identified = RIG + '\n[identified]\nrecording = "run1"\n'
    assert tomllib.loads(identified)["identified"]["recording"] == "run1"
    assert already_identified(identified, rig_from_text(identified, "rig.toml")) == "an [identified] table"
