"""The rig-file editor changes the two level offsets and nothing else: comments, order and other keys stay."""

import tomllib

from ballplate.core.rigfile_edit import set_level_offsets

RIG = """\
# my rig, built 2026-12-01
profile = "default"  # the paper's geometry

[plate]   # the acrylic one
# measured with a spirit level
level_offset_roll_deg = 0.5
radius_mm = 150
level_offset_pitch_deg = -0.25

[camera]
fps = 60  # Pixy2
"""


def test_existing_offsets_are_replaced_and_every_other_line_kept():
    out = set_level_offsets(RIG, 1.2346, -0.5)
    want = RIG.replace("level_offset_roll_deg = 0.5", "level_offset_roll_deg = 1.235") \
              .replace("level_offset_pitch_deg = -0.25", "level_offset_pitch_deg = -0.500")
    assert out == want
    parsed = tomllib.loads(out)
    assert parsed["plate"] == {"level_offset_roll_deg": 1.235, "radius_mm": 150, "level_offset_pitch_deg": -0.5}
    assert parsed["camera"] == {"fps": 60} and parsed["profile"] == "default"


def test_missing_offsets_go_into_the_existing_plate_table():
    text = "[plate]\nradius_mm = 150\n\n[ball]\n# steel\nlevel_offset_roll_deg_note = 1\n"
    out = set_level_offsets(text, -2.0, 3.0)
    parsed = tomllib.loads(out)
    assert parsed["plate"] == {"level_offset_roll_deg": -2.0, "level_offset_pitch_deg": 3.0, "radius_mm": 150}
    assert parsed["ball"] == {"level_offset_roll_deg_note": 1}  # a key that only starts like ours is not ours
    assert out.endswith("[ball]\n# steel\nlevel_offset_roll_deg_note = 1\n")


def test_a_key_of_the_same_name_in_another_table_is_left_alone():
    text = "[other]\nlevel_offset_roll_deg = 9.0\n\n[plate]\nlevel_offset_roll_deg = 1.0\n"
    parsed = tomllib.loads(set_level_offsets(text, 0.25, 0.75))
    assert parsed["other"] == {"level_offset_roll_deg": 9.0}
    assert parsed["plate"] == {"level_offset_roll_deg": 0.25, "level_offset_pitch_deg": 0.75}


def test_a_file_without_a_plate_table_gets_one_at_the_end():
    text = "# only a comment\nprofile = \"default\"\n"
    out = set_level_offsets(text, 0.1, -0.1)
    assert out.startswith(text)
    assert out[len(text):] == "\n[plate]\nlevel_offset_roll_deg = 0.100\nlevel_offset_pitch_deg = -0.100\n"
    assert tomllib.loads(out)["plate"] == {"level_offset_roll_deg": 0.1, "level_offset_pitch_deg": -0.1}


def test_an_empty_file_becomes_just_the_plate_table():
    assert set_level_offsets("", 0.0, 0.0) == "[plate]\nlevel_offset_roll_deg = 0.000\nlevel_offset_pitch_deg = 0.000\n"


def test_editing_twice_is_editing_once():
    once = set_level_offsets(RIG, 0.75, 0.125)
    assert set_level_offsets(once, 0.75, 0.125) == once


def test_a_replaced_key_keeps_its_trailing_comment_and_other_tables_are_made():
    from ballplate.core.rigfile_edit import set_values

    text = "[camera]\nlatency_frames = 1.3  # guessed\nname = \"a # not a comment\"\n"
    out = set_values(text, {"camera": {"latency_frames": 1.62, "name": "b"}, "ball": {"hollow": True}})
    assert out.splitlines()[:3] == ["[camera]", "latency_frames = 1.62  # guessed", 'name = "b"']
    assert tomllib.loads(out) == {"camera": {"latency_frames": 1.62, "name": "b"}, "ball": {"hollow": True}}
