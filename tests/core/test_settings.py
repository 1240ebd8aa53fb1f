"""Settings declared once: the flags, the mode checks and the range checks all come from the field."""

import argparse
from dataclasses import dataclass

import pytest

from ballplate.core.errors import BallplateError
from ballplate.core.settings import add_flags, check_modes, check_values, declared, mode_fields, setting


@dataclass
class Job:
    name: str | None = setting(None, flag="--name", help="a name")
    count: int | None = setting(None, flag="--count", metavar="N", low=1, high=9, help="how many")
    rate_hz: float | None = setting(None, flag="--rate", unit="Hz", low=0.0, low_open=True,
                                    rule="must be positive", mode="fast", help="the rate")
    items: list = setting(default_factory=list, flag="--item", repeat=True, mode="slow", help="repeatable")
    loud: bool = setting(False, flag="--loud", mode="slow", help="a switch")
    shape: str | None = setting(None, flag="--shape", choices=("round", "square"), help="one of two")
    internal: object | None = None


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="job")
    add_flags(p, Job, groups={"fast": "fast mode", "slow": "slow mode"})
    return p


def test_flags_are_built_from_the_declarations_in_order_and_grouped_by_mode():
    p = parser()
    text = p.format_help().split("options:")[1]  # the descriptions, not the usage line
    assert text.index("--name") < text.index("--count") < text.index("--shape")
    assert "fast mode:\n  --rate RATE_HZ" in text
    assert text.index("slow mode:") < text.index("--item") < text.index("--loud")
    args = p.parse_args(["--count", "3", "--rate", "2.5", "--item", "a", "--item", "b", "--loud"])
    assert (args.count, args.rate_hz, args.items, args.loud, args.name) == (3, 2.5, ["a", "b"], True, None)
    with pytest.raises(SystemExit):
        p.parse_args(["--shape", "oval"])
    assert [f.name for f, _ in declared(Job)] == ["name", "count", "rate_hz", "items", "loud", "shape"]


def test_a_setting_of_another_mode_is_refused_with_its_flag():
    modes = {"fast": "--fast", "slow": "--slow"}
    check_modes(Job(rate_hz=1.0), "fast", modes)
    with pytest.raises(BallplateError, match=r"^--loud applies to --slow only$"):
        check_modes(Job(loud=True), "fast", modes)
    with pytest.raises(BallplateError, match=r"^--rate applies to --fast only$"):
        check_modes(Job(rate_hz=1.0), "slow", modes)
    assert mode_fields(Job, "slow") == {"items": "--item", "loud": "--loud"}


def test_values_are_checked_against_the_declared_range_and_choices():
    check_values(Job(count=1))
    check_values(Job(count=9))
    with pytest.raises(BallplateError, match=r"^--count 10: must be in \[1, 9\]$"):
        check_values(Job(count=10))
    with pytest.raises(BallplateError, match=r"^--shape oval: expected round or square$"):
        check_values(Job(shape="oval"))
    with pytest.raises(BallplateError, match=r"^--rate 0.0: must be positive$"):
        check_values(Job(rate_hz=0.0), "fast")
    with pytest.raises(BallplateError, match=r"^--rate nan: must be positive$"):
        check_values(Job(rate_hz=float("nan")), "fast")
    check_values(Job(rate_hz=0.0))  # a setting of one mode is checked with that mode only


def test_balance_options_declare_their_modes_on_the_fields():
    from ballplate.app.balance import LIVE_ONLY, SIM_ONLY

    assert SIM_ONLY == {"start_mm": "--start-mm", "seed": "--seed", "pushes": "--push",
                        "randomize": "--randomize", "sim_camera": "--sim-camera", "plant": "--plant"}
    assert LIVE_ONLY == {"port": "--port", "baud": "--baud", "calibration": "--calibration",
                         "uncalibrated": "--uncalibrated", "pixy2": "--pixy2", "pixy2_baud": "--pixy2-baud",
                         "camera": "--camera"}
