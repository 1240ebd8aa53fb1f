"""The estimator's parameters in their own table: the estimator declares them, a controller names the
values it was tuned with apart from its own parameters, a rig file's [estimator] table and
``--estimator-param`` go over those, in that order."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from cli_in_process import run_main

from ballplate.calibration.rig_file import load_rig
from ballplate.control.estimator import ESTIMATOR_PARAMS
from ballplate.control.registry import builtin_controllers, make_controller, make_estimator
from ballplate.core.config import EstimatorConfig, RigConfig
from ballplate.core.errors import ConfigError, ControllerError

DECLARED = {p.name: p for p in ESTIMATOR_PARAMS}


def with_estimator(rig: RigConfig, **params) -> RigConfig:
    return replace(rig, estimator=EstimatorConfig(params=params))


def test_each_value_comes_from_the_first_that_sets_it():
    """--estimator-param > rig file [estimator] > the controller's tuned value > the estimator's default."""
    rig = RigConfig()
    ctl = make_controller("lqr-rg", rig, rig.control_period)
    est = make_estimator(rig, ctl)
    assert DECLARED["rolling_drag"].default == 0.0 and est.p["rolling_drag"] == 1.0  # tuned over the default
    assert est.p["gate"] == DECLARED["gate"].default == 13.8  # nobody sets it: the estimator's own
    filed = with_estimator(rig, rolling_drag=0.5, gate=20.0)
    ctl = make_controller("lqr-rg", filed, filed.control_period)
    est = make_estimator(filed, ctl)
    assert est.p["rolling_drag"] == 0.5 and est.p["gate"] == 20.0  # the file over the tuned value
    assert est.p["bias_process_accel"] == 0.4  # what the file leaves alone stays the controller's
    est = make_estimator(filed, ctl, {"rolling_drag": 2.0})
    assert est.p["rolling_drag"] == 2.0 and est.p["gate"] == 20.0  # the flag over the file
    # the horizon: the camera's latency plus the allowance, from the file, under an explicit latency
    est = make_estimator(with_estimator(rig, latency_extra_ms=10.0), ctl)
    assert est.latency_s == pytest.approx(rig.camera.latency_s + 0.010, rel=1e-12)
    assert make_estimator(with_estimator(rig, latency_extra_ms=10.0), ctl, latency_s=0.0).latency_s == 0.0


def test_the_process_noise_reaches_the_filter_from_the_rig_file():
    """The rig file's process noise is the filter's: q = sigma^2 dt, its white-acceleration density."""
    rig = with_estimator(RigConfig(), process_accel=0.3)
    est = make_estimator(rig, make_controller("lqr", rig, rig.control_period))
    assert est.q == pytest.approx(0.3 ** 2 * rig.control_period, rel=1e-12)


def test_a_former_controller_param_is_accepted_with_a_one_line_warning_into_the_estimator_table():
    rig = RigConfig()
    with pytest.warns(FutureWarning) as caught:
        ctl = make_controller("lqr", rig, rig.control_period, {"bias_drift": 0.02, "process_accel": 1.5})
    assert all("\n" not in str(w.message) and "--estimator-param" in str(w.message) for w in caught)
    assert "bias_drift" not in ctl.p and "process_accel" not in ctl.p
    est = make_estimator(rig, ctl)
    assert est.p["bias_accel"] == 0.02 and est.with_bias and est.p["process_accel"] == 1.5
    est = make_estimator(with_estimator(rig, process_accel=0.9), ctl)
    assert est.p["process_accel"] == 0.9  # as the controller's value: the rig file's table goes over it


def test_an_unknown_estimator_key_is_refused_in_one_line(tmp_path):
    rig = RigConfig()
    with pytest.raises(ControllerError, match=r"estimator: unknown parameter 'proces_accel'") as err:
        make_estimator(rig, make_controller("lqr", rig, rig.control_period), {"proces_accel": 1.0})
    assert "\n" not in str(err.value)
    path = tmp_path / "rig.toml"
    path.write_text('[estimator]\nparams = { proces_accel = 1.0 }\n')
    with pytest.raises(ConfigError, match=r"^estimator.params: unknown parameter 'proces_accel' \(known: ") as err:
        load_rig(path)
    assert "\n" not in str(err.value)
    path.write_text('[estimator]\nparams = { gate = 0.5 }\n')  # below the declared 1
    with pytest.raises(ConfigError, match=r"^estimator.params: parameter gate=0.5: out of range \[1, "):
        load_rig(path)
    path.write_text('[estimator]\nparams = { proces_accel = 1.0 }\n')
    code, _, err = run_main(["balance", "--rig", str(path), "--duration", "0.2"])  # in this process
    assert code == 2 and err.count("\n") == 1 and "proces_accel" in err, err


def test_no_controller_declares_an_estimator_value_among_its_own_parameters():
    for name, cls in builtin_controllers().items():
        own = {p.name for p in cls.params}
        assert not own & set(cls.estimator_params), name
        assert not own & set(cls.estimator_aliases), name
        assert set(cls.estimator_params) <= set(DECLARED), name  # by the estimator's own names
        for key, value in cls.estimator_params.items():
            DECLARED[key].check(value)  # inside the estimator's declared range
        assert set(cls.estimator_aliases.values()) <= set(DECLARED), name


def test_the_rig_files_estimator_table_round_trips(tmp_path):
    rig = with_estimator(RigConfig(), process_accel=0.45, rolling_drag=1.25, gate=9.0)
    path = tmp_path / "rig.toml"
    path.write_text(rig.to_toml())
    again = load_rig(path)
    assert again.estimator.params == {"process_accel": 0.45, "rolling_drag": 1.25, "gate": 9.0}
    assert again.to_dict() == rig.to_dict() | {"name": again.name}
    assert load_rig(None).estimator.params == {}


def test_a_measured_level_is_the_estimators_rule_and_off_by_its_own_default():
    """With ``measured_level_drift`` at the estimator's own -1 the measured level is not used (a filter
    without a controller keeps the prior it is given); at the controller's 0.001 it is."""
    rig = RigConfig()
    measured = replace(rig, plate=replace(rig.plate, level_sigma_deg=0.05))
    from ballplate.control.estimator import KalmanEstimator

    plain = KalmanEstimator(measured, measured.control_period, bias_accel=0.02, init_bias=0.3)
    assert plain.p["bias_accel"] == 0.02 and plain.p["init_bias"] == 0.3
    ruled = KalmanEstimator(measured, measured.control_period, bias_accel=0.02, init_bias=0.3,
                            measured_level_drift=0.001)
    kg = rig.ball.accel_gain * 9.81
    assert ruled.p["bias_accel"] == 0.001
    assert ruled.p["init_bias"] == pytest.approx(kg * math.sin(math.radians(0.05)), rel=1e-9)


def test_the_controllers_listing_shows_the_estimator_table_apart(capsys):
    import json

    from ballplate.cli import main

    assert main(["controllers", "lqr-rg", "--json"]) == 0
    (doc,) = json.loads(capsys.readouterr().out)
    own = {p["name"] for p in doc["params"]}
    tuned = {p["name"]: p for p in doc["estimator_params"]}
    assert not own & set(tuned) and tuned["bias_accel"]["value"] == 0.01
    assert tuned["rolling_drag"]["high"] == DECLARED["rolling_drag"].high  # the estimator's declared range
    assert main(["controllers", "pid"]) == 0
    assert "estimator values" not in capsys.readouterr().out  # a controller with no tuned filter: no table


def test_balance_takes_estimator_params_over_the_rig_files_table(tmp_path, capsys):
    import json

    from ballplate.cli import main

    def rms(*argv) -> float:
        out = tmp_path / "m.json"
        assert main(["balance", "--duration", "1.0", "--controller", "lqr", "--metrics", str(out), *argv]) == 0
        return json.loads(out.read_text())["rms_error_mm"]

    rig = tmp_path / "rig.toml"
    rig.write_text("[estimator]\nparams = { process_accel = 5.0 }\n")
    plain, filed = rms(), rms("--rig", str(rig))
    assert filed != plain  # the file's table reached the filter
    assert rms("--rig", str(rig), "--estimator-param", "process_accel=0.6") == plain  # the flag over the file
    assert main(["balance", "--duration", "1.0", "--estimator-param", "proces_accel=1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown parameter 'proces_accel'" in err
