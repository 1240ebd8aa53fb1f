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
    settle_s: float = 1.5
    overshoot_pct: float = 5.0
    max_tilt_deg: float | None = None  # None: the rig's loop limit (the safety stage enforces it)


@dataclass
class Candidate:
    params: dict
    cost: float
    runs: list  # per seed: metrics dict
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


def evaluate(rig: RigConfig, name: str, params: dict, spec: Spec, seeds: int, step_m: float,
             duration: float | None = None, randomize: bool = True) -> Candidate:
    """Run the step on ``seeds`` (randomised) rigs; cost = worst settling time plus penalties."""
    from ballplate.app.simulate import run_sim

    duration = duration or max(3.0 * spec.settle_s, spec.settle_s + 2.0)
    rig = with_tilt_limit(rig, spec.max_tilt_deg)
    max_tilt = rig.loop.max_tilt_deg
    runs = []
    worst = 0.0
    passed = True
    for seed in range(seeds):
        res = run_sim(rig, name, params=params, duration=duration, start_xy=(step_m, 0.0),
                      seed=seed, randomize=randomize)
        m = dict(res.metrics)
        m["message"] = res.message
        runs.append(m)
        settle = m["settling_time_s"]
        over = m["overshoot_pct"] or 0.0
        lost = bool(m["ball_lost"]) or not res.ok
        cost = (settle if settle is not None else 2.0 * duration)
        cost += 0.1 * max(0.0, over - spec.overshoot_pct)
        cost += 0.5 * max(0.0, (m["max_tilt_deg"] or 0.0) - max_tilt)
        if lost:
            cost += 100.0
        worst = max(worst, cost)
        ok = (not lost and settle is not None and settle <= spec.settle_s
              and over < spec.overshoot_pct and (m["max_tilt_deg"] or 0.0) <= max_tilt + 1e-6)
        passed = passed and ok
    return Candidate(dict(params), worst, runs, passed)


def tune(rig: RigConfig, name: str, seeds: int = 3, budget: int = 24, spec: Spec = Spec(),
         step_m: float = 0.1, vary: list[str] | None = None, rng_seed: int = 0,
         progress: bool | None = None, randomize: bool = True) -> TuneResult:
    """Search ``name``'s parameters; returns the default's and the best candidate's scores."""
    import sys

    from tqdm import tqdm

    if seeds < 1:
        raise ControllerError(f"--seeds: need at least 1, got {seeds}")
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
    space = [p for p in space if p.default > 0]
    if not space:
        raise ControllerError(f"controller {name}: no positive parameters to tune")
    base = {p.name: p.default for p in cls.params}
    base.update(rig.controller.params if rig.controller.name == name else {})
    if progress is None:
        progress = sys.stderr.isatty()
    rng = np.random.default_rng(rng_seed)
    bar = tqdm(total=budget, desc=f"tune {name}", leave=False, disable=not progress)
    default = evaluate(rig, name, {}, spec, seeds, step_m, randomize=randomize)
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
            cand = evaluate(rig, name, trial, spec, seeds, step_m, randomize=randomize)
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
                      tuple(p.name for p in space), randomize)


def _fmt_runs(c: Candidate) -> tuple[str, str, str, str]:
    settles = [r["settling_time_s"] for r in c.runs]
    worst_settle = "never" if any(s is None for s in settles) else f"{max(settles):.2f}"
    over = max((r["overshoot_pct"] or 0.0) for r in c.runs)
    tilt = max((r["max_tilt_deg"] or 0.0) for r in c.runs)
    lost = sum(bool(r["ball_lost"]) for r in c.runs)
    return worst_settle, f"{over:.1f}", f"{tilt:.2f}", str(lost)


def format_table(res: TuneResult, markdown: bool = False) -> str:
    """Default vs tuned: worst settling, overshoot, tilt over the seeds, and the parameters."""
    head = ["", "worst settle s", "worst overshoot %", "max tilt deg", "lost", "meets spec", "cost"]
    rows = []
    for label, c in (("default", res.default), ("tuned", res.best)):
        s, o, t, l = _fmt_runs(c)
        rows.append([label, s, o, t, l, "yes" if c.passed else "no", f"{c.cost:.3f}"])
    lines = []
    kind = "randomised" if res.randomize else "nominal"
    title = (f"tune {res.controller} on rig {res.rig}: step {res.step_m * 1000:g} mm, {res.seeds} "
             f"{kind} seeds, spec settle <= {res.spec.settle_s:g} s, overshoot < "
             f"{res.spec.overshoot_pct:g} %")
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
