"""``design --tune``: the search in the simulator, its scoring, and its table."""

import pytest

from ballplate.cli import main
from ballplate.config import load_rig
from ballplate.control import tune
from ballplate.errors import ControllerError

RIG = load_rig("default")


def test_scoring_penalises_a_controller_that_never_settles():
    good = tune.evaluate(RIG, "lqr", {}, tune.Spec(), seeds=1, step_m=0.1, randomize=False)
    bad = tune.evaluate(RIG, "pid", {"kp": 0.0, "ki": 0.0, "kd": 0.5}, tune.Spec(), seeds=1,
                        step_m=0.1, randomize=False)
    assert good.passed and good.cost < 1.5
    assert not bad.passed and bad.cost > 2 * 4.5 - 1e-9


def test_search_never_returns_worse_than_the_default():
    res = tune.tune(RIG, "lqr", seeds=1, budget=3, randomize=False, progress=False)
    assert res.best.cost <= res.default.cost
    assert set(res.varied) == set(tune.get_controller("lqr").tunable)
    text = tune.format_table(res)
    assert "default" in text and "tuned" in text and "pos_mm" in text
    md = tune.format_table(res, markdown=True)
    assert "| default |" in md


def test_bad_requests():
    with pytest.raises(ControllerError, match="unknown parameter"):
        tune.tune(RIG, "lqr", budget=1, vary=["nope"], progress=False)
    with pytest.raises(ControllerError, match="seeds"):
        tune.tune(RIG, "lqr", seeds=0, progress=False)
    with pytest.raises(ControllerError, match="unknown controller"):
        tune.tune(RIG, "nope", progress=False)


def test_cli_tune_writes_markdown(tmp_path, capsys):
    out = tmp_path / "tune.md"
    assert main(["design", "--tune", "--controller", "lqr", "--budget", "2", "--seeds", "1",
                 "--nominal", "--vary", "pos_mm,vel_mm_s", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "tune lqr on rig default" in printed
    assert "| default |" in out.read_text()
    assert main(["design", "--tune", "--spec-settle-s", "-1"]) == 2
