"""Search a controller's parameters in the simulator against a step-response spec.

Why in the simulator and over randomised rigs: a design that is only good on
the nominal model tends to fail on the real one (rolling resistance, a plate
that is not level, backlash, stepper limits). Each candidate is run on
``SimRig(randomize=True)`` for several seeds and scored by its worst seed.

The search is a (1+1) evolution strategy in log-parameter space with a
shrinking step: simple, derivative-free (the metrics are quantised to frames)
and cheap enough to run on a laptop in a minute.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ballplate.control.registry import get_controller
from ballplate.core.config import MIN_TILT_DEG, RigConfig
from ballplate.core.errors import ControllerError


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
    params: dict
    cost: float
    runs: list  # per run: metrics dict (with "seed" and "plant")
    passed: bool


@dataclass
class TuneResult:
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


def _run_step(job) -> dict:
    """One step run (a module-level function so that a process pool can call it)."""
    from ballplate.app.simulate import run_sim

    rig, name, params, step_m, duration, seed, plant, randomize = job
    res = run_sim(rig, name, params=params, duration=duration, start_xy=(step_m, 0.0), seed=seed,
                  plant=plant, randomize=randomize)
    m = dict(res.metrics)
    m.update(message=res.message, failed=not res.ok, seed=seed,
             plant=plant.name if plant is not None else ("random:%d" % seed if randomize else "default"))
    return m


def _map(jobs: list, workers: int) -> list:
    if workers <= 1 or len(jobs) < 2:
        return [_run_step(j) for j in jobs]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(_run_step, jobs))


def _run_cost(m: dict, spec: Spec, duration: float, max_tilt: float) -> tuple[float, bool]:
    settle = m["settling_time_s"]
    over = m["overshoot_pct"] or 0.0
    lost = bool(m["ball_lost"]) or m["failed"]
    cost = 0.1 * max(0.0, over - spec.overshoot_pct) + 0.5 * max(0.0, (m["max_tilt_deg"] or 0.0) - max_tilt)
    if lost:
        cost += 100.0
    ok = (not lost and settle is not None and settle <= spec.settle_s and over < spec.overshoot_pct
          and (m["max_tilt_deg"] or 0.0) <= max_tilt + 1e-6)
    return cost, ok


def evaluate(rig: RigConfig, name: str, params: dict, spec: Spec, seeds: int, step_m: float,
             duration: float | None = None, randomize: bool = True, plant=None, plants: int = 0,
             workers: int = 1) -> Candidate:
    """Score ``params`` on a 100 mm (``step_m``) step.

    Two kinds of runs, either or both:

    * ``seeds`` runs on one plant, noise seeds 0..seeds-1: the given ``plant`` (default:
      the default plant), or with ``randomize`` a random plant per seed. Cost: the worst
      run's settling time plus penalties (overshoot past the spec, tilt past the limit,
      100 per lost ball).
    * ``plants`` random plants from :data:`ballplate.sim.plant.TUNING_SEEDS` (never the
      benchmark's held-out ones). Cost: the worst of median / settle_s, p90 / p90_s and
      worst / worst_s, in units of settle_s, plus the same penalties.

    With both, the cost is the larger of the two.
    """
    from ballplate.sim.plant import TUNING_SEEDS, random_plant

    duration = duration or max(3.0 * spec.settle_s, spec.settle_s + 2.0)
    rig = with_tilt_limit(rig, spec.max_tilt_deg)
    max_tilt = rig.loop.max_tilt_deg
    jobs = [(rig, name, params, step_m, duration, seed, None if randomize else plant, randomize)
            for seed in range(seeds)]
    jobs += [(rig, name, params, step_m, duration, seed, random_plant(seed), False)
             for seed in TUNING_SEEDS[:plants]]
    runs = _map(jobs, workers)
    never = 2.0 * duration
    cost = 0.0
    passed = True
    if seeds:
        worst = 0.0
        for m in runs[:seeds]:
            extra, ok = _run_cost(m, spec, duration, max_tilt)
            settle = m["settling_time_s"]
            worst = max(worst, (settle if settle is not None else never) + extra)
            passed = passed and ok and (spec.seeds_settle_s is None or (settle or never) <= spec.seeds_settle_s)
        cost = worst * (spec.settle_s / spec.seeds_settle_s if spec.seeds_settle_s else 1.0)
    if plants:
        group = runs[seeds:]
        settles = np.array([m["settling_time_s"] if m["settling_time_s"] is not None else never for m in group])
        extras = [_run_cost(m, spec, duration, max_tilt)[0] for m in group]
        med = float(np.percentile(settles, 50, method="higher"))
        p90 = float(np.percentile(settles, 90, method="higher"))
        ratio = max(med / spec.settle_s, p90 / spec.p90_s, float(settles.max()) / spec.worst_s)
        cost = max(cost, ratio * spec.settle_s + float(np.mean(extras)) + 100.0 * sum(e >= 100 for e in extras))
        passed = passed and ratio <= 1.0 and not any(e >= 100 for e in extras)
    return Candidate(dict(params), cost, runs, passed)


def tune(rig: RigConfig, name: str, seeds: int = 3, budget: int = 24, spec: Spec = Spec(),
         step_m: float = 0.1, vary: list[str] | None = None, rng_seed: int = 0,
         progress: bool | None = None, randomize: bool = True, plant=None, plants: int = 0,
         workers: int = 1, start: dict | None = None, duration: float | None = None) -> TuneResult:
    """Search ``name``'s parameters; returns the default's and the best candidate's scores.

    ``seeds``/``randomize``/``plant`` and ``plants`` choose the runs each candidate is scored
    on (:func:`evaluate`); ``start`` overrides the defaults the search starts from;
    ``workers`` runs them in that many processes; ``duration`` is each run's length (default
    3 x the settling spec; the benchmark runs 6 s, and a late excursion out of the band counts).
    """
    import sys

    from tqdm import tqdm

    if seeds < 0 or plants < 0 or seeds + plants < 1:
        raise ControllerError(f"--seeds/--plants: need at least 1 run, got {seeds} seeds and {plants} plants")
    if budget < 1:
        raise ControllerError(f"--budget: need at least 1 candidate, got {budget}")
    if not (0 < step_m < rig.geometry.plate_radius):
        raise ControllerError(f"--step-mm: must be inside the plate, got {step_m * 1000:g} mm")
    rig = with_tilt_limit(rig, spec.max_tilt_deg)
    cls = get_controller(name)
    all_params = {p.name: p for p in cls.params}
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
    base = {p.name: p.default for p in cls.params}
    base.update(rig.controller.params if rig.controller.name == name else {})
    base.update(start or {})
    for p in space:
        if not float(base[p.name]) > 0:
            raise ControllerError(f"controller {name}: {p.name} must start above 0 to be searched")
    if progress is None:
        progress = sys.stderr.isatty()
    rng = np.random.default_rng(rng_seed)
    bar = tqdm(total=budget, desc=f"tune {name}", leave=False, disable=not progress)
    kw = dict(randomize=randomize, plant=plant, plants=plants, workers=workers, duration=duration)
    default = evaluate(rig, name, dict(start or {}), spec, seeds, step_m, **kw)
    bar.update(1)
    best = default
    best_log = np.array([math.log(float(base[p.name])) for p in space])
    history = [(1, default.cost)]
    sigma = 0.5
    for i in range(1, budget):
        trial_log = best_log + rng.normal(0.0, sigma, len(space))
        trial = {}
        for p, lv in zip(space, trial_log):
            trial[p.name] = float(min(max(math.exp(lv), max(p.low, 1e-12)), p.high))
        try:
            cand = evaluate(rig, name, {**(start or {}), **trial}, spec, seeds, step_m, **kw)
        except ControllerError:
            cand = None  # a weight set the design rejects: just a bad candidate
        if cand is not None and cand.cost < best.cost:
            best = cand
            best_log = np.array([math.log(trial[p.name]) for p in space])
            sigma = min(0.8, sigma * 1.5)
        else:
            sigma = max(0.05, sigma * 0.85)
        history.append((i + 1, best.cost))
        bar.update(1)
    bar.close()
    return TuneResult(name, rig.name, spec, seeds, step_m, default, best, history,
                      tuple(p.name for p in space), randomize, plants,
                      plant.name if plant is not None else "default")


def _fmt_runs(runs: list) -> tuple[str, str, str, str, str]:
    settles = [r["settling_time_s"] for r in runs]
    known = np.array([v if v is not None else np.inf for v in settles])
    worst = "never" if not np.isfinite(known).all() else f"{known.max():.2f}"
    med = np.percentile(known, 50, method="higher")
    spread = f"{med:.2f}" if np.isfinite(med) else "never"
    over = max((r["overshoot_pct"] or 0.0) for r in runs)
    tilt = max((r["max_tilt_deg"] or 0.0) for r in runs)
    lost = sum(bool(r["ball_lost"]) for r in runs)
    return spread, worst, f"{over:.1f}", f"{tilt:.2f}", str(lost)


def _tuning_seeds_text(n: int) -> str:
    from ballplate.sim.plant import TUNING_SEEDS

    return f"{TUNING_SEEDS[0]}-{TUNING_SEEDS[0] + n - 1}"


def format_table(res: TuneResult, markdown: bool = False) -> str:
    """Default vs tuned: settling (median and worst), overshoot, tilt over the runs, and the parameters."""
    head = ["", "runs", "median settle s", "worst settle s", "worst overshoot %", "max tilt deg", "lost",
            "meets spec", "cost"]
    rows = []
    for label, c in (("default", res.default), ("tuned", res.best)):
        groups = [(f"{res.seeds} {'randomised' if res.randomize else 'noise'} seeds", c.runs[:res.seeds]),
                  (f"{res.plants} tuning plants", c.runs[res.seeds:])]
        for i, (what, runs) in enumerate(g for g in groups if g[1]):
            rows.append([label if i == 0 else "", what, *_fmt_runs(runs),
                         ("yes" if c.passed else "no") if i == 0 else "", f"{c.cost:.3f}" if i == 0 else ""])
    lines = []
    title = (f"tune {res.controller} on rig {res.rig}, plant {res.plant}: step {res.step_m * 1000:g} mm, "
             f"spec settle <= {res.spec.settle_s:g} s, overshoot < {res.spec.overshoot_pct:g} %")
    if res.plants:
        title += (f"; on the tuning plants (seeds {_tuning_seeds_text(res.plants)}) median <= {res.spec.settle_s:g} s, "
                  f"p90 <= {res.spec.p90_s:g} s, worst <= {res.spec.worst_s:g} s")
    if res.spec.max_tilt_deg is not None:
        title += f", tilt <= {res.spec.max_tilt_deg:g} deg"
    if markdown:
        lines += [f"**{title}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
    else:
        widths = [max(len(str(r[i])) for r in rows + [head]) for i in range(len(head))]
        lines.append(title)
        lines.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
        lines += ["  ".join(str(v).ljust(w) for v, w in zip(r, widths)) for r in rows]
    lines.append("")
    lines.append("parameter".ljust(16) + "default".rjust(12) + "tuned".rjust(12))
    defaults = {p.name: p.default for p in get_controller(res.controller).params}
    for name in res.varied:
        lines.append(f"{name:<16}{defaults[name]:>12.4g}{res.best.params.get(name, defaults[name]):>12.4g}")
    if res.best.params:
        lines.append("")
        lines.append("use: " + " ".join(f"--param {k}={v:.4g}" for k, v in res.best.params.items()))
    if res.spec.max_tilt_deg is not None:
        lines.append(f"with the rig's tilt limit lowered to the spec: [loop] max_tilt_deg = "
                     f"{res.spec.max_tilt_deg:g} in the rig file (the parameters were tuned for it)")
    return "\n".join(lines)
