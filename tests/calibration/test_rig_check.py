"""``rig check``'s checks on their own: the line each prints, the verdict of a run, the Pixy2 rate test."""

from types import SimpleNamespace

import pytest

from ballplate.calibration.rig_check import PIXY_OK, CheckItem, CheckReport, pixy_item
from ballplate.core import config as rigconfig


def test_a_failed_check_prints_its_fix_on_an_indented_line():
    item = CheckItem("motor B", False, "turns the wrong way", "swap the coil wires")
    assert item.line() == "motor B   FAIL turns the wrong way\n               fix: swap the coil wires"
    assert CheckItem("ball", None, "no camera, no ball").line() == "ball      skip no camera, no ball"


def test_a_run_passes_only_when_every_check_passed_a_skipped_one_included():
    report = CheckReport([CheckItem("firmware", True, "v1"), CheckItem("limits", True, "ok")])
    assert report.ok and report.exit_code == 0
    report.items.append(CheckItem("motor A", None, "not checked"))
    assert not report.ok and report.exit_code == 1
    assert report.item("limits").seen == "ok"


@pytest.mark.parametrize("flags, word", [(0, "clear"), (PIXY_OK, "set")])
def test_the_pixy2_passes_at_half_the_cameras_rate_and_names_the_cable_below(flags, word):
    rig = rigconfig.load_rig("default")
    fps = rig.camera.fps
    session = SimpleNamespace(link=SimpleNamespace(status={"flags": flags}))
    opts = SimpleNamespace(pixy_seconds=1.5)
    assert pixy_item(session, rig, opts, int(0.75 * fps), 0.5 * fps).ok is True
    low = pixy_item(session, rig, opts, 3, 0.5 * fps - 0.1)
    assert low.ok is False and f"PIXY_OK flag is {word}" in low.seen
    assert "ICSP" in low.fix and low.data == {"rate": 0.5 * fps - 0.1}
