"""Signature files are checked where they are read: every malformed one is one ConfigError line."""

import json

import pytest

from ballplate.core.errors import ConfigError
from ballplate.vision.signatures import load_signature, parse_signature, save_signature, NAMED

GOOD = {"format": "ballplate-signature", "version": 1, "name": "ball", "hsv_lower": [4, 120, 90],
        "hsv_upper": [22, 255, 255]}


def test_a_taught_signature_round_trips(tmp_path):
    path = tmp_path / "sig.json"
    save_signature(NAMED["orange"], path)
    assert load_signature(path) == NAMED["orange"]
    assert parse_signature(str(path)) == NAMED["orange"]


@pytest.mark.parametrize("change,why", [
    ({"hsv_lower": "123"}, "three integers"),  # used to read as (1, 2, 3)
    ({"hsv_lower": [4.7, 120, 90]}, "three integers"),  # used to truncate to 4
    ({"hsv_lower": [True, 120, 90]}, "three integers"),
    ({"hsv_lower": [1e309, 120, 90]}, "three integers"),  # inf: used to raise OverflowError
    ({"hsv_lower": [4, 120]}, "three integers"),
    ({"hsv_upper": None}, "three integers"),
    ({"hsv_lower": [200, 120, 90]}, "hue must be 0-179"),
    ({"hsv_lower": [4, 255, 90], "hsv_upper": [22, 100, 255]}, "lower S,V above"),
    ({"name": 5}, "name"),
    ({"version": 7}, "version 7"),
    ({"format": "other"}, "not a ballplate signature"),
])
def test_malformed_signature_files_are_one_line(tmp_path, change, why):
    path = tmp_path / "sig.json"
    path.write_text(json.dumps({**GOOD, **change}).replace("Infinity", "1e309"))
    with pytest.raises(ConfigError, match=why) as exc:
        load_signature(path)
    assert "\n" not in str(exc.value)


def test_unreadable_and_absurd_files(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(ConfigError, match="not a readable signature file"):
        load_signature(deep)
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (2 << 20))
    with pytest.raises(ConfigError, match="is not a signature file"):
        load_signature(big)
    with pytest.raises(ConfigError, match="not a readable signature file"):
        load_signature(tmp_path)
