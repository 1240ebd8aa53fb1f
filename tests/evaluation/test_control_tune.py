"""``design --tune``: the search in the simulator, its scoring, and its table."""

import pytest

from ballplate.evaluation.tuning_table import format_table
from ballplate.evaluation import tuning as tune
from ballplate.cli import main
from ballplate.core.config import load_rig
from ballplate.core.errors import ControllerError

RIG = load_rig("default")


def test_scoring_penalises_a_controller_that_never_settles():
    good = tune.evaluate(RIG, "lqr", {}, tune.Spec(), seeds=1, step_m=0.1, randomize=False)
    bad = tune.evaluate(RIG, "pid", {"kp": 0.0, "ki": 0.0, "kd": 0.5}, tune.Spec(), seeds=1,
                        step_m=0.1, randomize=False)
    assert good.passed and good.cost < 1.5
    assert not bad.passed and bad.cost > 2 * 4.5 - 1e-9


@pytest.mark.parametrize("sampler", ["cmaes", "tpe"])
def test_search_never_returns_worse_than_the_default(sampler):
    res = tune.tune(RIG, "lqr", seeds=1, budget=3, randomize=False, progress=False, sampler=sampler)
    assert res.trials == 3 and res.history[0] == (1, res.default.cost) and res.sampler == sampler
    assert res.best.cost <= res.default.cost
    assert set(res.varied) == set(tune.get_controller("lqr").tunable)
    text = format_table(res)
    assert "default" in text and "tuned" in text and "pos_mm" in text
    md = format_table(res, markdown=True)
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


def test_tilt_spec_lowers_the_rig_limit_the_controllers_design_against():
    wide = tune.evaluate(RIG, "lqr-rg", {}, tune.Spec(), seeds=1, step_m=0.1, randomize=False)
    limit = round(0.6 * wide.runs[0]["max_tilt_deg"], 2)  # well below what it uses unconstrained
    cand = tune.evaluate(RIG, "lqr-rg", {}, tune.Spec(max_tilt_deg=limit), seeds=1, step_m=0.1,
                         randomize=False)
    # within the spec, and it costs time: the time-optimal move scales with 1/sqrt(tilt)
    assert cand.runs[0]["max_tilt_deg"] <= limit + 1e-6
    slow = cand.runs[0]["settling_time_s"]
    assert slow is None or slow > wide.runs[0]["settling_time_s"]  # None: not even within the run
    # a pid whose own clamp is wider than the spec is still held to it by the safety stage
    pid = tune.evaluate(RIG, "pid", {"max_tilt_deg": 9.0}, tune.Spec(max_tilt_deg=3.0), seeds=1,
                        step_m=0.1, randomize=False)
    assert pid.runs[0]["max_tilt_deg"] <= 3.0 + 1e-6
    res = tune.tune(RIG, "lqr-rg", seeds=1, budget=1, spec=tune.Spec(max_tilt_deg=3.0),
                    randomize=False, progress=False)
    text = format_table(res)
    assert "tilt <= 3 deg" in text and "max_tilt_deg = 3" in text


@pytest.mark.parametrize("bad", [0.0, -2.0, float("nan"), 10.5, 1e-300, 0.05])
def test_tilt_spec_outside_the_rig_limit_is_refused(bad):
    with pytest.raises(ControllerError, match="--spec-tilt-deg"):
        tune.tune(RIG, "lqr", seeds=1, budget=1, spec=tune.Spec(max_tilt_deg=bad), progress=False)


def test_the_estimator_values_a_controller_was_tuned_with_stay_searchable():
    """``--vary bias_accel`` searches lqr-rg's estimator table: from its tuned 0.01 (not the estimator's 0),
    inside the estimator's declared range, and the value reaches the estimator, not the controller."""
    space, base = tune._search_space(RIG, "lqr-rg", ["pos_mm", "bias_accel"], None)
    assert [p.name for p in space] == ["pos_mm", "bias_accel"]
    assert base["bias_accel"] == 0.01 and space[1].low == 0.0 and space[1].high == 10.0 and space[1].unit == "m/s^2"
    own, estimator = tune.split_params("lqr-rg", {"pos_mm": 6.0, "bias_accel": 0.02})
    assert own == {"pos_mm": 6.0} and estimator == {"bias_accel": 0.02}
    assert "bias_accel" not in {p.name for p in tune.get_controller("lqr-rg").params}
    off = tune.evaluate(RIG, "lqr-rg", {"bias_accel": 0.0}, tune.Spec(), seeds=1, step_m=0.1, randomize=False)
    on = tune.evaluate(RIG, "lqr-rg", {}, tune.Spec(), seeds=1, step_m=0.1, randomize=False)
    assert off.runs[0]["rms_error_mm"] != on.runs[0]["rms_error_mm"]  # a different filter ran
