"""Search a controller's parameters in the simulator against a step-response spec.

Why in the simulator and over randomised rigs: a design that is only good on
the nominal model tends to fail on the real one (rolling resistance, a plate
that is not level, backlash, stepper limits). Each candidate is run on
``SimRig(randomize=True)`` for several seeds and scored by its worst seed, or on
random tuning plants by its median, p90 and worst settling.

The search is an Optuna study: the space comes from the controller's declared
:class:`~ballplate.control.base.Param` ranges (a log window around the start), a
trial whose first runs already make it worse than the best is pruned
(:func:`cost_bound`), and a study kept in a storage (``sqlite:///tune.db``)
resumes where it stopped.

Why CMA-ES by default: against the (1+1) evolution strategy this replaced and TPE,
on lqr-rg, tuning plants 1000-1007, 24 trials, sampler seeds 0-3, the best cost was
2.092 +- 0.119 (CMA-ES), 2.118 +- 0.122 (the old strategy), 2.185 +- 0.142 (TPE),
and on held-out plants 10000-10029 the tuned sets' median / p90 settling averaged
1.95 / 3.90 s, 2.00 / 4.36 s (one plant never settled) and 2.07 / 3.54 s. TPE spends
its first 10 trials at random, much of such a small budget. (None of the 8-plant
searches beat the defaults' held-out p90, 2.67 s: tune on more plants than that.)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ballplate.control.registry import get_controller
from ballplate.core.config import MIN_TILT_DEG, RigConfig
from ballplate.core.errors import ControllerError
from ballplate.evaluation.executor import SweepExecutor
from ballplate.evaluation.simulate import run_sim
from ballplate.sim.plant import TUNING_SEEDS, random_plant


@dataclass(frozen=True)
class Spec:
    """What a step must do. On random plants the settling time is judged as the held-out
    benchmark judges it: its median, 90th percentile and worst against their own limits."""

    settle_s: float = 1.5
    overshoot_pct: float = 5.0
    max_tilt_deg: float | None = None  # None: the rig's loop limit (the safety stage enforces it)
    p90_s: float = 2.0  # random plants only
    worst_s: float = 3.0  # random plants only
    seeds_settle_s: float | None = None  # the seed runs' worst, when it differs from settle_s


@dataclass
class Candidate:
    """One parameter set's score: its cost (lower is better), every run's metrics, whether it meets the spec."""

    params: dict
    cost: float
    runs: list  # per run: metrics dict (with "seed" and "plant")
    passed: bool


@dataclass
class TuneResult:
    """A search's outcome: the default's and the best candidate's scores, the cost history, what varied."""

    controller: str
    rig: str
    spec: Spec
    seeds: int
    step_m: float
    default: Candidate
    best: Candidate
    history: list = field(default_factory=list)  # (evaluation, cost)
    varied: tuple = ()
    randomize: bool = True
    plants: int = 0
    plant: str = "default"
    sampler: str = "cmaes"
    study: str | None = None  # the stored study's name, when there is one
    trials: int = 0  # finished trials in the study, this call's and earlier ones'
    pruned: int = 0  # stopped after their first runs (they could no longer beat the best)
    rejected: int = 0  # parameter sets the controller's design refused


def with_tilt_limit(rig: RigConfig, max_tilt_deg: float | None) -> RigConfig:
    """The rig with its loop tilt limit lowered to the spec's.

    Why the rig and not only the score: every controller designs against
    ``loop.max_tilt_deg`` (LQR's tilt weight, the governor's limits, PID's clamp)
    and the safety stage clamps there, so the search explores designs that live
    within the spec instead of penalising ones that cannot.
    """
    if max_tilt_deg is None:
        return rig
    if not (math.isfinite(max_tilt_deg) and MIN_TILT_DEG <= max_tilt_deg <= rig.loop.max_tilt_deg):
        raise ControllerError(f"--spec-tilt-deg: must be in [{MIN_TILT_DEG:g}, {rig.loop.max_tilt_deg:g}] deg "
                              f"(up to the rig's loop.max_tilt_deg), got {max_tilt_deg:g}")
    loop = dataclasses.replace(rig.loop, max_tilt_deg=float(max_tilt_deg))
    return dataclasses.replace(rig, loop=loop)


def tunable_params(cls) -> list:
    """The parameters worth searching: the class's ``tunable`` list, else every positive one."""
    names = getattr(cls, "tunable", None)
    params = {p.name: p for p in cls.params}
    if names:
        unknown = [n for n in names if n not in params]
        if unknown:
            raise ControllerError(f"controller {cls.name}: tunable names unknown parameters {unknown}")
        return [params[n] for n in names]
    return [p for p in cls.params if p.default > 0 and p.high > p.default]


def estimator_space(cls) -> dict:
    """The estimator values a controller was tuned with, as searchable parameters: the estimator's
    declared range, unit and help, with the controller's value as the default."""
    from ballplate.control.estimator import ESTIMATOR_PARAMS

    declared = {p.name: p for p in ESTIMATOR_PARAMS}
    return {n: dataclasses.replace(declared[n], default=float(v))
            for n, v in cls.estimator_params.items() if n in declared}


def split_params(name: str, params: dict) -> tuple[dict, dict]:
    """A candidate's controller parameters and its estimator values (the controller's own names win)."""
    cls = get_controller(name)
    own = {p.name for p in cls.params}
    estimator = {k: v for k, v in params.items() if k not in own and k in estimator_space(cls)}
    return {k: v for k, v in params.items() if k not in estimator}, estimator


def _run_step(job) -> dict:
    """One step run (a module-level function so that a process pool can call it)."""
    rig, name, params, step_m, duration, seed, plant, randomize = job
    params, estimator = split_params(name, params)
    res = run_sim(rig, name, params=params, duration=duration, start_xy=(step_m, 0.0), seed=seed,
                  plant=plant, randomize=randomize, estimator_params=estimator or None)
    m = dict(res.metrics)
    m.update(message=res.message, failed=not res.ok, seed=seed,
             plant=plant.name if plant is not None else ("random:%d" % seed if randomize else "default"))
    return m


def run_steps(jobs: list, workers: int = 1, executor: SweepExecutor | None = None) -> list:
    """Every step run of ``jobs``, in order: on ``executor``, else in ``workers`` local processes (in this one
    when 1)."""
    if executor is not None:
        return executor.map(_run_step, jobs)
    with SweepExecutor(max(1, workers)) as own:
        return own.map(_run_step, jobs)


def _run_cost(m: dict, spec: Spec, duration: float, max_tilt: float) -> tuple[float, bool]:
    """One run's penalties (overshoot past the spec, tilt past the limit, 100 for a lost ball) and whether
    it meets the spec."""
    settle = m["settling_time_s"]
    over = m["overshoot_pct"] or 0.0
    lost = bool(m["ball_lost"]) or m["failed"]
    cost = 0.1 * max(0.0, over - spec.overshoot_pct) + 0.5 * max(0.0, (m["max_tilt_deg"] or 0.0) - max_tilt)
    if lost:
        cost += 100.0
    ok = (not lost and settle is not None and settle <= spec.settle_s and over < spec.overshoot_pct
          and (m["max_tilt_deg"] or 0.0) <= max_tilt + 1e-6)
    return cost, ok


def _seed_cost(runs: list, spec: Spec, duration: float, max_tilt: float) -> tuple[float, bool]:
    """The seed runs' cost (the worst run's settling plus its penalties) and whether all meet the spec."""
    never = 2.0 * duration
    worst = 0.0
    passed = True
    for m in runs:
        extra, ok = _run_cost(m, spec, duration, max_tilt)
        settle = m["settling_time_s"]
        worst = max(worst, (settle if settle is not None else never) + extra)
        passed = passed and ok and (spec.seeds_settle_s is None or (settle or never) <= spec.seeds_settle_s)
    return worst * (spec.settle_s / spec.seeds_settle_s if spec.seeds_settle_s else 1.0), passed


def _plants_cost(runs: list, spec: Spec, duration: float, max_tilt: float) -> tuple[float, bool]:
    """The random plants' cost (median, p90 and worst against their limits, plus penalties) and whether
    they meet the spec."""
    never = 2.0 * duration
    settles = np.array([m["settling_time_s"] if m["settling_time_s"] is not None else never for m in runs])
    extras = [_run_cost(m, spec, duration, max_tilt)[0] for m in runs]
    median = float(np.percentile(settles, 50, method="higher"))
    p90 = float(np.percentile(settles, 90, method="higher"))
    ratio = max(median / spec.settle_s, p90 / spec.p90_s, float(settles.max()) / spec.worst_s)
    cost = ratio * spec.settle_s + float(np.mean(extras)) + 100.0 * sum(e >= 100 for e in extras)
    return cost, ratio <= 1.0 and not any(e >= 100 for e in extras)


# a run that has not been run yet, taken at its best: the cost only grows with each run's settling and penalties
_PERFECT_RUN = {"settling_time_s": 0.0, "overshoot_pct": 0.0, "max_tilt_deg": 0.0, "ball_lost": False,
                "failed": False}


def _score(runs: list, seeds: int, plants: int, spec: Spec, duration: float, max_tilt: float) -> tuple[float, bool]:
    """The cost of ``seeds`` seed runs then ``plants`` plant runs, and whether they meet the spec."""
    cost = 0.0
    passed = True
    if seeds:
        cost, passed = _seed_cost(runs[:seeds], spec, duration, max_tilt)
    if plants:
        plants_cost, plants_passed = _plants_cost(runs[seeds:], spec, duration, max_tilt)
        cost = max(cost, plants_cost)
        passed = passed and plants_passed
    return cost, passed


def cost_bound(done: list, seeds: int, plants: int, spec: Spec, duration: float, max_tilt: float) -> float:
    """The least cost the whole candidate can still get when only its first runs ``done`` are known.

    Why it is safe to prune on: the cost is a worst, percentiles and a count of lost balls, each of which
    can only grow with any run's settling time or penalty, so the runs still to come taken as perfect
    (settled at once, no penalty) give a lower bound; a candidate whose bound already reaches the best
    cost cannot become the best.
    """
    runs = list(done) + [_PERFECT_RUN] * (seeds + plants - len(done))
    return _score(runs, seeds, plants, spec, duration, max_tilt)[0]


def evaluate(rig: RigConfig, name: str, params: dict, spec: Spec, seeds: int, step_m: float,
             duration: float | None = None, randomize: bool = True, plant=None, plants: int = 0,
             workers: int = 1, check_after: int = 0, on_partial=None,
             executor: SweepExecutor | None = None) -> Candidate:
    """Score ``params`` on a 100 mm (``step_m``) step.

    Two kinds of runs, either or both:

    * ``seeds`` runs on one plant, noise seeds 0..seeds-1: the given ``plant`` (default:
      the default plant), or with ``randomize`` a random plant per seed. Cost: the worst
      run's settling time plus penalties (overshoot past the spec, tilt past the limit,
      100 per lost ball).
    * ``plants`` random plants from :data:`ballplate.sim.plant.TUNING_SEEDS` (never the
      benchmark's held-out ones). Cost: the worst of median / settle_s, p90 / p90_s and
      worst / worst_s, in units of settle_s, plus the same penalties.

    With both, the cost is the larger of the two. With ``on_partial``, the first
    ``check_after`` runs (seed runs first) are run alone and ``on_partial(runs_done, bound)``
    is called with their :func:`cost_bound` before the rest: it may raise to stop here.
    The runs go to ``executor`` when given (a pool or a cluster kept across candidates), else to
    ``workers`` local processes.
    """
    duration = duration or max(3.0 * spec.settle_s, spec.settle_s + 2.0)
    rig = with_tilt_limit(rig, spec.max_tilt_deg)
    max_tilt = rig.loop.max_tilt_deg
    jobs = [(rig, name, params, step_m, duration, seed, None if randomize else plant, randomize)
            for seed in range(seeds)]
    jobs += [(rig, name, params, step_m, duration, seed, random_plant(seed), False)
             for seed in TUNING_SEEDS[:plants]]
    if on_partial is not None and 0 < check_after < len(jobs):
        runs = run_steps(jobs[:check_after], workers, executor)
        on_partial(len(runs), cost_bound(runs, seeds, plants, spec, duration, max_tilt))
        runs += run_steps(jobs[check_after:], workers, executor)
    else:
        runs = run_steps(jobs, workers, executor)
    cost, passed = _score(runs, seeds, plants, spec, duration, max_tilt)
    return Candidate(dict(params), cost, runs, passed)


def _search_space(rig: RigConfig, name: str, vary: list[str] | None, start: dict | None) -> tuple[list, dict]:
    """The parameters to search and the values the search starts from (defaults, the rig's, ``start``)."""
    cls = get_controller(name)
    all_params = {**estimator_space(cls), **{p.name: p for p in cls.params}}
    if vary:
        unknown = [v for v in vary if v not in all_params]
        if unknown:
            raise ControllerError(f"controller {name}: unknown parameter(s) {', '.join(unknown)} "
                                  f"(known: {', '.join(all_params)})")
        space = [all_params[v] for v in vary]
    else:
        space = tunable_params(cls)
    if not space:
        raise ControllerError(f"controller {name}: no positive parameters to tune")
    base = {n: p.default for n, p in all_params.items()}
    base.update({k: v for k, v in rig.estimator.params.items() if k in base})
    base.update(rig.controller.params if rig.controller.name == name else {})
    base.update(start or {})
    for p in space:
        if not float(base[p.name]) > 0:
            raise ControllerError(f"controller {name}: {p.name} must start above 0 to be searched")
    return space, base


SAMPLERS = ("cmaes", "tpe")
# how far from its starting value each parameter is searched (a factor, either way), within its declared range:
# a budget of tens of trials can refine a design, not map decades of weights
SEARCH_WINDOW = 4.0


def search_distributions(space: list, base: dict, window: float = SEARCH_WINDOW) -> dict:
    """Optuna's distribution of each searched parameter: ``base / window .. base * window`` cut to the
    parameter's declared range, on a log scale unless the parameter declares ``log = False`` (every
    searched parameter starts above 0, and the weights and gains matter by ratio)."""
    from optuna.distributions import FloatDistribution

    dists = {}
    for p in space:
        v = float(base[p.name])
        if not p.low <= v <= p.high:
            raise ControllerError(f"parameter {p.name}={v:g}: out of range [{p.low:g}, {p.high:g}]")
        low, high = max(p.low, v / window), min(p.high, v * window)
        dists[p.name] = FloatDistribution(low, high, log=bool(getattr(p, "log", True)))
    return dists


def _check_tune_inputs(rig: RigConfig, seeds: int, plants: int, budget: int, step_m: float,
                       sampler: str, study: str | None, storage: str | None, prune_after: int | None) -> None:
    if seeds < 0 or plants < 0 or seeds + plants < 1:
        raise ControllerError(f"--seeds/--plants: need at least 1 run, got {seeds} seeds and {plants} plants")
    if budget < 1:
        raise ControllerError(f"--budget: need at least 1 candidate, got {budget}")
    if not (0 < step_m < rig.geometry.plate_radius):
        raise ControllerError(f"--step-mm: must be inside the plate, got {step_m * 1000:g} mm")
    if sampler not in SAMPLERS:
        raise ControllerError(f"--sampler: one of {', '.join(SAMPLERS)}, got {sampler!r}")
    import importlib.util

    if sampler == "cmaes" and importlib.util.find_spec("cmaes") is None:
        raise ControllerError("--sampler cmaes: the cmaes package is missing (scripts/install.sh installs it; "
                              "--sampler tpe needs nothing more)")
    if prune_after is not None and prune_after < 0:
        raise ControllerError(f"--prune-after: runs, 0 or more, got {prune_after}")
    if (study is None) != (storage is None):
        raise ControllerError("--study and --storage go together: a study is resumed from a storage by its name")
    if study is not None and not study.strip():
        raise ControllerError("--study: needs a name")


def _open_storage(url: str):
    """The Optuna storage at ``url`` (a database URL such as ``sqlite:///tune.db``), or a one-line error."""
    import optuna

    try:
        return optuna.storages.RDBStorage(url)
    except Exception as exc:  # sqlalchemy's and optuna's own errors alike: the URL cannot be opened
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ControllerError(f"--storage {url}: cannot open it as a database ({reason[:160]})") from None


class _BoundPruner:
    """Prunes a trial whose cost bound (:func:`cost_bound`, its last report) reaches the best finished cost."""

    def prune(self, study, trial) -> bool:
        step = trial.last_step
        best = [t.value for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE"]
        return step is not None and bool(best) and trial.intermediate_values[step] >= min(best)


def _plain(value):
    """``value`` with numpy scalars as Python numbers and tuples as lists: what a storage keeps as JSON."""
    import json

    return json.loads(json.dumps(value, default=lambda o: o.item() if hasattr(o, "item") else str(o)))


def _candidate(trial) -> Candidate:
    """The Candidate a finished trial recorded."""
    a = trial.user_attrs
    return Candidate(dict(a["params"]), float(trial.value), list(a["runs"]), bool(a["passed"]))


def _make_sampler(kind: str, seed: int):
    import optuna

    if kind == "cmaes":  # its mean starts at the window's centre: the start, where no range cuts the window
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    return optuna.samplers.TPESampler(seed=seed)


def _open_study(setup: dict, sampler, study_name: str | None, storage_url: str | None):
    """A new study, or the stored one of that name when it was made with the same ``setup``."""
    import optuna

    storage = _open_storage(storage_url) if storage_url else None
    study = optuna.create_study(study_name=study_name, storage=storage, sampler=sampler, pruner=_BoundPruner(),
                                direction="minimize", load_if_exists=True)
    stored = study.user_attrs.get("setup")
    if stored is None:
        if study.trials:
            raise ControllerError(f"--study {study_name}: that study in {storage_url} was not made by design --tune")
        study.set_user_attr("setup", setup)
    elif stored != setup:
        differ = sorted(k for k in set(stored) | set(setup) if stored.get(k) != setup.get(k))
        raise ControllerError(f"--study {study_name}: stored with other settings ({', '.join(differ)} differ); "
                              f"use a new --study name or the same settings")
    return study


def _finished(study) -> list:
    return [t for t in study.get_trials(deepcopy=False) if t.state.is_finished()]


def _defaults(study) -> list:
    """The study's finished runs of the start values (its first trial, unless a stop interrupted it)."""
    return [t for t in _finished(study) if t.user_attrs.get("default") and t.state.name == "COMPLETE"]


def tune(rig: RigConfig, name: str, seeds: int = 3, budget: int = 24, spec: Spec = Spec(),
         step_m: float = 0.1, vary: list[str] | None = None, rng_seed: int = 0,
         progress: bool | None = None, randomize: bool = True, plant=None, plants: int = 0,
         workers: int = 1, start: dict | None = None, duration: float | None = None,
         sampler: str = "cmaes", study: str | None = None, storage: str | None = None,
         prune_after: int | None = None, cluster: str | None = None) -> TuneResult:
    """Search ``name``'s parameters against ``spec`` in the simulator.

    Parameters
    ----------
    rig : RigConfig
    name : str
        The controller.
    seeds, randomize, plant, plants
        The runs each candidate is scored on (:func:`evaluate`).
    budget, rng_seed
        Trials in the study (the default, its first, included), and the sampler's seed.
    spec : Spec
    step_m : float
        The step from rest.
    vary : list of str, optional
        The parameters to search (default: the controller's tunable set).
    start : dict, optional
        Overrides the defaults the search starts from (and is centred on).
    workers : int
        Local processes to run the candidates' runs in.
    cluster : str, optional
        A Dask scheduler's address (``tcp://host:8786``): the runs go to its workers instead
        (:class:`~ballplate.evaluation.executor.SweepExecutor`; the same trials and costs).
    duration : float, optional
        Each run's length (default 3 x the settling spec; the benchmark runs 6 s, and a
        late excursion out of the band counts).
    sampler : str
        ``"cmaes"`` (Optuna's CMA-ES) or ``"tpe"``.
    study, storage : str, optional
        A study name and a database URL (``sqlite:///tune.db``): the study is kept there and a
        second call with the same settings resumes it, up to ``budget`` trials in all.
    prune_after : int, optional
        Runs (seed runs first) after which a trial that can no longer beat the best is stopped
        (default: a quarter of its runs; 0: never).
    progress : bool, optional
        A progress bar (default: when stderr is a terminal).

    Returns
    -------
    TuneResult
        The default's and the best candidate's scores.
    """
    import sys
    import warnings

    import optuna
    from tqdm import tqdm

    _check_tune_inputs(rig, seeds, plants, budget, step_m, sampler, study, storage, prune_after)
    rig = with_tilt_limit(rig, spec.max_tilt_deg)
    space, base = _search_space(rig, name, vary, start)
    dists = search_distributions(space, base)
    check_after = (seeds + plants) // 4 if prune_after is None else prune_after
    setup = _plain({"controller": name, "rig": rig.name, "space": {n: [d.low, d.high, d.log] for n, d in dists.items()},
                    "spec": dataclasses.asdict(spec), "seeds": seeds, "plants": plants, "step_m": step_m,
                    "randomize": randomize, "plant": plant.name if plant is not None else "default",
                    "duration": duration, "start": start or {}, "sampler": sampler, "seed": rng_seed,
                    "prune_after": check_after})
    executor = SweepExecutor(max(1, workers), cluster)
    if cluster:
        executor.connect()  # before the study: an unreachable cluster writes nothing
    options = dict(randomize=randomize, plant=plant, plants=plants, duration=duration, executor=executor)
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.ERROR)  # trials are reported in the table, not logged
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            st = _open_study(setup, None, study, storage)
            done = len(_finished(st))
            # seeded by the trials already run, so that a resumed study is reproducible too
            st.sampler = _make_sampler(sampler, rng_seed + done)
            created = not st.trials
            default_params = {n: float(base[n]) for n in dists}

            def objective(trial) -> float:
                params = {n: trial.suggest_float(n, d.low, d.high, log=d.log) for n, d in dists.items()}
                is_default = params == default_params
                trial.set_user_attr("default", is_default)

                def on_partial(runs_done: int, bound: float) -> None:
                    trial.report(bound, runs_done)
                    if trial.should_prune():
                        trial.set_user_attr("runs_done", runs_done)
                        raise optuna.TrialPruned()

                try:
                    cand = evaluate(rig, name, {**(start or {}), **params}, spec, seeds, step_m,
                                    check_after=check_after, on_partial=on_partial, **options)
                except ControllerError as exc:
                    if is_default:
                        raise  # the default itself: the request is wrong, not the candidate
                    trial.set_user_attr("rejected", str(exc))  # a weight set the design rejects
                    raise optuna.TrialPruned() from None
                trial.set_user_attr("params", _plain(cand.params))
                trial.set_user_attr("runs", _plain(cand.runs))
                trial.set_user_attr("passed", cand.passed)
                return cand.cost

            waiting = st.get_trials(deepcopy=False, states=(optuna.trial.TrialState.WAITING,))
            if not _defaults(st) and not waiting:  # a new study, or one stopped before its default finished
                st.enqueue_trial(default_params)
            if progress is None:
                progress = sys.stderr.isatty()
            todo = max(budget - done, 0 if _defaults(st) else 1)  # the default is always run and kept
            bar = tqdm(total=todo, desc=f"tune {name}", leave=False, disable=not progress)
            try:
                st.optimize(objective, n_trials=todo, callbacks=[lambda s, t: bar.update(1)])
            except ControllerError:
                if created and storage:
                    optuna.delete_study(study_name=study, storage=storage)  # nothing half-written
                raise
            finally:
                bar.close()
    finally:
        optuna.logging.set_verbosity(verbosity)
        executor.close()
    return _result(st, rig, name, spec, seeds, step_m, space, randomize, plants, plant, sampler, study)


def _result(st, rig, name, spec, seeds, step_m, space, randomize, plants, plant, sampler, study) -> TuneResult:
    """The study's outcome as a TuneResult: its first trial (the default) and its best one."""
    trials = sorted(_finished(st), key=lambda t: t.number)
    complete = [t for t in trials if t.state.name == "COMPLETE"]
    default = _candidate(_defaults(st)[0])
    best = _candidate(min(complete, key=lambda t: (t.value, t.number)))
    history, low = [], math.inf
    for i, t in enumerate(trials):
        if t.state.name == "COMPLETE":
            low = min(low, t.value)
        history.append((i + 1, low))
    pruned = sum(t.state.name == "PRUNED" and "rejected" not in t.user_attrs for t in trials)
    rejected = sum("rejected" in t.user_attrs for t in trials)
    return TuneResult(name, rig.name, spec, seeds, step_m, default, best, history,
                      tuple(p.name for p in space), randomize, plants,
                      plant.name if plant is not None else "default",
                      sampler=sampler, study=study, trials=len(trials), pruned=pruned, rejected=rejected)
