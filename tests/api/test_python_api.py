"""The README's Python API runs as written and prints what the README says it prints."""

import inspect
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _api_blocks() -> tuple[str, str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1].split("\n## ", 1)[0]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    printed = re.search(r"\nprints\n\n```\n(.*?)```", section, re.S).group(1)
    return code, printed


def test_the_readme_example_runs_and_prints_what_the_readme_says():
    code, printed = _api_blocks()
    assert "ballplate.cli" not in code and "main(" not in code  # no command line involved
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout == printed


def test_every_public_function_and_class_of_the_api_is_documented_numpydoc_style():
    import ballplate.api as api

    for name in api.__all__:
        obj = getattr(api, name)
        doc = inspect.getdoc(obj) or ""
        assert doc, name
        if inspect.isfunction(obj):
            assert "Parameters\n----------" in doc and "Returns\n-------" in doc, name
        elif name.endswith("Options") or name.endswith("Report"):
            assert "Attributes\n----------" in doc, name


@pytest.mark.parametrize("options,needle", [
    (dict(mode="sim", port="/dev/ttyACM0"), "--port applies to --live only"),
    (dict(mode="sim", calibration="cal.toml"), "--calibration applies to --live only"),
    (dict(mode="sim", uncalibrated=True), "--uncalibrated applies to --live only"),
    (dict(mode="sim", pixy2="/dev/ttyUSB0"), "--pixy2 applies to --live only"),
    (dict(mode="live", port="/dev/null", seed=3), "--seed applies to --sim only"),
    (dict(mode="live", port="/dev/null", start_mm=(10.0, 0.0)), "--start-mm applies to --sim only"),
    (dict(mode="live", port="/dev/null", randomize=True), "--randomize applies to --sim only"),
    (dict(mode="live"), "--live needs --port"),
    (dict(mode="warp"), "mode 'warp'"),
])
def test_a_setting_of_the_other_mode_is_refused_not_ignored(options, needle):
    from ballplate.api import BalanceOptions, BallplateError, balance

    with pytest.raises(BallplateError, match=re.escape(needle)):
        balance(BalanceOptions(**options))
