"""``design --tune`` on Optuna: the space from the Params, the pruning bound, resumed and reproducible studies."""

from dataclasses import dataclass

import optuna
import pytest

from ballplate.cli import main
from ballplate.control.base import Param
from ballplate.core.config import load_rig
from ballplate.core.errors import ControllerError
from ballplate.evaluation import tuning

RIG = load_rig("default")
SPEC = tuning.Spec()  # settle 1.5 s, p90 2 s, worst 3 s
DURATION = 4.5  # the default run: 3 x settle; a run that never settles counts 2 x 4.5 = 9 s


def run(settle, lost=False):
    return {"settling_time_s": settle, "overshoot_pct": 0.0, "max_tilt_deg": 1.0, "ball_lost": lost,
            "failed": False}


def test_space_is_a_log_window_around_the_start_cut_to_each_declared_range():
    space, base = tuning._search_space(RIG, "lqr-rg", None, None)
    dists = tuning.search_distributions(space, base)
    assert list(dists) == ["pos_mm", "vel_mm_s", "accel_frac", "int_mm_s", "rg_margin"]
    declared = {p.name: p for p in tuning.get_controller("lqr-rg").params}
    pos = dists["pos_mm"]  # in [0.01, 1e4]: the window alone, a factor 4 either way
    assert declared["pos_mm"].low < declared["pos_mm"].default / 4
    assert pos.log and pos.low == pytest.approx(declared["pos_mm"].default / 4)
    assert pos.high == pytest.approx(declared["pos_mm"].default * 4)
    margin = dists["rg_margin"]  # 0.383 in [0.05, 1]: the window cut at the range's top
    assert declared["rg_margin"].default == 0.383
    assert margin.log and margin.low == pytest.approx(0.383 / 4) and margin.high == 1.0


def test_a_parameter_declared_linear_gets_a_linear_distribution():
    @dataclass(frozen=True)
    class LinearParam(Param):
        log: bool = False

    dists = tuning.search_distributions([LinearParam("b", 0.5, "", 0.0, 1.0)], {"b": 0.5})
    assert not dists["b"].log and (dists["b"].low, dists["b"].high) == (0.125, 1.0)
    with pytest.raises(ControllerError, match="out of range"):
        tuning.search_distributions([Param("b", 0.5, "", 0.0, 1.0)], {"b": 2.0})


def test_cost_bound_counts_the_slow_plants_already_run():
    # 4 plants, the first never settles: sorted [0, 0, 0, 9] -> p90 (the 4th) 9 s / 2 s = 4.5 settle specs
    assert tuning.cost_bound([run(None)], 0, 4, SPEC, DURATION, 10.0) == pytest.approx(4.5 * 1.5)
    # a lost ball: its 100 penalty in the mean (100 / 4) and once more as a count
    assert tuning.cost_bound([run(None, lost=True)], 0, 4, SPEC, DURATION, 10.0) == pytest.approx(
        4.5 * 1.5 + 25 + 100)
    # 8 plants: the median (the 5th of 8) is bounded once 4 plants are slow, not while 3 are
    assert tuning.cost_bound([run(3.0)] * 4, 0, 8, SPEC, DURATION, 10.0) == pytest.approx(3.0 / 1.5 * 1.5)
    assert tuning.cost_bound([run(3.0)] * 3, 0, 8, SPEC, DURATION, 10.0) == pytest.approx(3.0 / 2.0 * 1.5)
    # seed runs: their worst, the runs to come cannot lower it
    assert tuning.cost_bound([run(2.0)], 3, 0, SPEC, DURATION, 10.0) == pytest.approx(2.0)


def test_cost_bound_never_exceeds_the_cost_of_the_whole_candidate():
    done = [run(1.2), run(None)]
    for rest in ([run(0.5)] * 3, [run(None)] * 3, [run(1.0, lost=True)] * 3):
        full = tuning._score(done + rest, 1, 4, SPEC, DURATION, 10.0)[0]
        assert tuning.cost_bound(done, 1, 4, SPEC, DURATION, 10.0) <= full + 1e-12


def _trials(url, study):
    return optuna.load_study(study_name=study, storage=url).get_trials()


def test_a_stored_study_resumes_and_continues_the_trial_count(tmp_path):
    url = f"sqlite:///{tmp_path / 'tune.db'}"
    kw = dict(seeds=1, randomize=False, progress=False, study="lqr", storage=url)
    first = tuning.tune(RIG, "lqr", budget=2, **kw)
    before = [t.params for t in _trials(url, "lqr")]
    again = tuning.tune(RIG, "lqr", budget=3, **kw)
    trials = _trials(url, "lqr")
    assert (first.trials, again.trials) == (2, 3)
    assert [t.number for t in trials] == [0, 1, 2] and [t.params for t in trials[:2]] == before
    assert again.default.cost == first.default.cost and again.best.cost <= first.best.cost
    assert tuning.tune(RIG, "lqr", budget=3, **kw).trials == 3  # the budget reached: nothing more runs


def test_a_seed_gives_the_same_search_twice(tmp_path):
    url = f"sqlite:///{tmp_path / 'tune.db'}"
    kw = dict(seeds=1, randomize=False, progress=False, storage=url, budget=2)  # the default, then a sampled one
    a = tuning.tune(RIG, "lqr", rng_seed=7, study="a", **kw)
    b = tuning.tune(RIG, "lqr", rng_seed=7, study="b", **kw)
    c = tuning.tune(RIG, "lqr", rng_seed=8, study="c", **kw)
    assert a.best.params == b.best.params and a.best.cost == b.best.cost and a.history == b.history
    params = {s: [t.params for t in _trials(url, s)] for s in "abc"}
    assert params["a"] == params["b"] and params["a"][1] != params["c"][1]  # trial 0 is the default in all


def test_pruning_stops_a_trial_whose_first_plant_is_hopeless(tmp_path):
    url = f"sqlite:///{tmp_path / 'tune.db'}"
    kw = dict(seeds=0, plants=4, vary=["rg_margin"], progress=False, study="p", storage=url, prune_after=1)
    tuning.tune(RIG, "lqr-rg", budget=1, **kw)
    # the governor allowed a tenth of each limit: the 100 mm step takes far longer than the 4.5 s run
    optuna.load_study(study_name="p", storage=url).enqueue_trial({"rg_margin": 0.383 / 4})
    res = tuning.tune(RIG, "lqr-rg", budget=2, **kw)
    default, slow = _trials(url, "p")
    assert slow.state == optuna.trial.TrialState.PRUNED and slow.user_attrs["runs_done"] == 1
    assert slow.intermediate_values[1] >= default.value and res.pruned == 1
    assert res.best.cost == default.value and len(res.best.runs) == 4


def test_bad_study_or_storage_is_one_line(tmp_path, capsys):
    base = ["design", "--tune", "--controller", "lqr", "--budget", "1", "--seeds", "1", "--nominal"]
    db = f"sqlite:///{tmp_path / 'tune.db'}"
    cases = [(["--storage", "nope://x", "--study", "a"], "--storage nope://x"),
             (["--storage", f"sqlite:///{tmp_path / 'no' / 'dir.db'}", "--study", "a"], "cannot open"),
             (["--study", "a"], "go together"),
             (["--storage", db], "go together"),
             (["--storage", db, "--study", " "], "--study:"),
             (["--prune-after", "-1"], "--prune-after")]
    for extra, message in cases:
        assert main(base + extra) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1, err
    assert main(base + ["--storage", db, "--study", "s"]) == 0
    capsys.readouterr()
    assert main(base + ["--storage", db, "--study", "s", "--seeds", "2"]) == 2  # the same name, other settings
    err = capsys.readouterr().err.strip()
    assert "seeds differ" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "no").exists()


def test_cmaes_without_its_package_is_refused_before_any_run(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda n, *a: None if n == "cmaes" else real(n, *a))
    with pytest.raises(ControllerError, match="cmaes package is missing"):
        tuning.tune(RIG, "lqr", seeds=1, budget=1, sampler="cmaes", progress=False)

