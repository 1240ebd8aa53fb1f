"""A tuning's result as a table (``design --tune``'s report): the default against the tuned candidate,
and the parameters found, as text or Markdown.

The search itself is :func:`ballplate.evaluation.tuning.tune`.
"""

from __future__ import annotations

import numpy as np

from ballplate.control.registry import get_controller
from ballplate.evaluation.tuning import TuneResult, estimator_space, split_params
from ballplate.sim.plant import TUNING_SEEDS


def _run_cells(runs: list) -> tuple[str, str, str, str, str]:
    """Median and worst settling, worst overshoot, max tilt and balls lost over ``runs``, as table cells."""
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
    return f"{TUNING_SEEDS[0]}-{TUNING_SEEDS[0] + n - 1}"


def _study_line(res: TuneResult) -> str:
    """How the search went: its trials (pruned and rejected among them), its sampler, its stored study."""
    where = f"study {res.study}" if res.study else "study in memory"
    return (f"{where}: {res.trials} trials ({res.pruned} pruned after their first runs, {res.rejected} rejected "
            f"by the design), sampler {res.sampler}")


def format_table(res: TuneResult, markdown: bool = False) -> str:
    """Default vs tuned: settling (median and worst), overshoot, tilt over the runs, and the parameters."""
    head = ["", "runs", "median settle s", "worst settle s", "worst overshoot %", "max tilt deg", "lost",
            "meets spec", "cost"]
    rows = []
    for label, c in (("default", res.default), ("tuned", res.best)):
        groups = [(f"{res.seeds} {'randomised' if res.randomize else 'noise'} seeds", c.runs[:res.seeds]),
                  (f"{res.plants} tuning plants", c.runs[res.seeds:])]
        for i, (what, runs) in enumerate(g for g in groups if g[1]):
            rows.append([label if i == 0 else "", what, *_run_cells(runs),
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
    lines.append(_study_line(res))
    lines.append("")
    lines.append("parameter".ljust(16) + "default".rjust(12) + "tuned".rjust(12))
    cls = get_controller(res.controller)
    defaults = {**{n: p.default for n, p in estimator_space(cls).items()}, **{p.name: p.default for p in cls.params}}
    for name in res.varied:
        lines.append(f"{name:<16}{defaults[name]:>12.4g}{res.best.params.get(name, defaults[name]):>12.4g}")
    if res.best.params:
        own, estimator = split_params(res.controller, res.best.params)
        lines.append("")
        lines.append("use: " + " ".join([f"--param {k}={v:.4g}" for k, v in own.items()]
                                        + [f"--estimator-param {k}={v:.4g}" for k, v in estimator.items()]))
    if res.spec.max_tilt_deg is not None:
        lines.append(f"with the rig's tilt limit lowered to the spec: [loop] max_tilt_deg = "
                     f"{res.spec.max_tilt_deg:g} in the rig file (the parameters were tuned for it)")
    return "\n".join(lines)
