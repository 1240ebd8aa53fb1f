"""The paper's controller design, recomputed with python-control, and checked number by number.

Why: the paper states a plant (eqs 30-33), its ZOH discretisation (eq 35), a
discrete PID (eq 36), one closed loop (eq 37) and the step metrics of two
tunes. Recomputing each from the one before tells which printed numbers follow
from the printed equations and which do not.

Units of the design model: ball position in metres, plate tilt in radians,
``x_dd = (5/7) g alpha`` (eq 30). The sketch's gains act on millimetres and
output ``moveTo`` units (tilt_deg = out * 7/(5 g)), so one sketch gain equals
``SKETCH_TO_DESIGN`` design-model gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ballplate.core.config import G
from ballplate.core.errors import BallplateError
from ballplate.core.files import atomic_path

PAPER_SAMPLE_TIME_S = 0.2  # section IV: "a sample time of 0.2 seconds was used"
SKETCH_SAMPLE_TIME_S = 0.020  # the sketch: sampleTime = 20 ms
SKETCH_GAINS = (0.072, 0.0025, 0.07)  # kp, ki, kd as programmed
# mm -> m (x1000) and moveTo units -> deg (7/(5g)) -> rad
SKETCH_TO_DESIGN = 1000.0 * 7.0 / (5.0 * G) * math.pi / 180.0
EQ35_COEFF = 3.5  # eq 35: G(z) = 3.5 T^2 (z + 1) / (z - 1)^2
EQ37_NUM = (0.07708, -0.05606, -0.07694, 0.0562)
EQ37_DEN = (1.077, -3.056, 2.923, -0.9438)

# Section IV / Figure 15, as printed.
PAPER_TUNES = {
    "fast": {"rise_s": 1.4, "settling_s": 8.6, "overshoot_pct": 22.57, "peak": 1.2257,
             "peak_time_s": 4.0, "settling_min": 0.9048, "settling_max": 1.2257},
    "slow": {"rise_s": 1.0, "settling_s": 12.8, "overshoot_pct": 44.52, "peak": 1.4452,
             "peak_time_s": 2.4, "settling_min": 0.8386, "settling_max": 1.4452},
}
METRIC_LABELS = {
    "rise_s": "rise time 10-90% (s)", "settling_s": "settling time 2% (s)",
    "overshoot_pct": "overshoot (%)", "peak": "peak amplitude", "peak_time_s": "peak time (s)",
    "settling_min": "settling min", "settling_max": "settling max",
}


def _ct():
    import control

    return control


def plant_continuous(accel_gain: float = 5.0 / 7.0):
    """Eqs 32/33: X(s)/A(s) = k g / s^2 (k = 5/7 for the solid ball)."""
    return _ct().tf([accel_gain * G], [1.0, 0.0, 0.0])


def plant_zoh(sample_time: float, accel_gain: float = 5.0 / 7.0):
    """Eq 35 computed: the ZOH discretisation of eq 32."""
    return _ct().c2d(plant_continuous(accel_gain), sample_time, method="zoh")


def plant_eq35(sample_time: float):
    """Eq 35 as printed: 3.5 T^2 (z + 1) / (z - 1)^2 (5g/7 rounded to 7)."""
    c = EQ35_COEFF * sample_time ** 2
    return _ct().tf([c, c], [1.0, -2.0, 1.0], sample_time)


def pid_eq36(kp: float, ki: float, kd: float, sample_time: float):
    """Eq 36: C(z) = Kp + Ki T/(z - 1) + Kd (z - 1)/T, over one common denominator T (z - 1)."""
    t = sample_time
    num = [kd, kp * t - 2.0 * kd, kd - kp * t + ki * t * t]
    return _ct().tf(num, [t, -t], t)


def closed_loop(controller, plant):
    """Unity negative feedback (Figure 12 with H(s) = 1).

    No ``minreal``: its default tolerance cancels the slow integrator pole
    against a nearby zero and changes the settling time.
    """
    return _ct().feedback(controller * plant, 1)


def eq37_printed(sample_time: float = PAPER_SAMPLE_TIME_S):
    return _ct().tf(list(EQ37_NUM), list(EQ37_DEN), sample_time)


def eq37_structure() -> dict:
    """Eq 37 against the form eq 35 + eq 36 must give: den - num = (z - 1)^3 and num(-1) = 0."""
    num = np.array(EQ37_NUM)
    den = np.array(EQ37_DEN)
    diff = den - num
    return {"den_minus_num": diff.tolist(),
            "max_dev_from_(z-1)^3": float(np.max(np.abs(diff - np.array([1.0, -3.0, 3.0, -1.0])))),
            "num_at_z=-1": float(np.polyval(num, -1.0)),
            "dc_gain": float(np.sum(num) / np.sum(den)),
            "poles": np.roots(den).tolist()}


def implied_gains(sample_time: float = PAPER_SAMPLE_TIME_S) -> tuple[float, float, float]:
    """The Kp, Ki, Kd that eq 35 + eq 36 need to give eq 37's numerator at this sample time.

    num = 3.5 T (z + 1) (Kd z^2 + (Kp T - 2 Kd) z + Kd - Kp T + Ki T^2), so dividing
    the printed numerator by (z + 1) gives the three gains (T fixes their scale).
    """
    quotient, _ = np.polydiv(np.array(EQ37_NUM), np.array([1.0, 1.0]))
    a, b, c = (float(v) / (EQ35_COEFF * sample_time) for v in quotient)
    t = sample_time
    kd = a
    kp = (b + 2.0 * kd) / t
    ki = (c - kd + kp * t) / (t * t)
    return kp, ki, kd


def eq37_repaired(sample_time: float = PAPER_SAMPLE_TIME_S):
    """Eq 37 rebuilt from its implied gains: the loop the printed, rounded coefficients stand for."""
    kp, ki, kd = implied_gains(sample_time)
    return closed_loop(pid_eq36(kp, ki, kd, sample_time), plant_eq35(sample_time))


def step_metrics(sys, horizon_s: float = 300.0) -> dict:
    """Step metrics in the paper's terms (python-control's step_info, 2% band, 10-90% rise)."""
    ct = _ct()
    dt = sys.dt
    if not dt:
        raise BallplateError("step_metrics needs a discrete-time system")
    poles = np.asarray(ct.poles(sys))
    stable = bool(np.all(np.abs(poles) < 1.0))
    out = {"stable": stable, "max_pole_radius": float(np.max(np.abs(poles))) if poles.size else 0.0}
    if not stable:
        return {**out, **{k: math.nan for k in METRIC_LABELS}, "final": math.nan}
    n = int(round(horizon_s / dt)) + 1
    info = ct.step_info(sys, timepts=np.arange(n) * dt)
    out.update({
        "rise_s": float(info["RiseTime"]), "settling_s": float(info["SettlingTime"]),
        "overshoot_pct": float(info["Overshoot"]), "peak": float(info["Peak"]),
        "peak_time_s": float(info["PeakTime"]), "settling_min": float(info["SettlingMin"]),
        "settling_max": float(info["SettlingMax"]), "final": float(info["SteadyStateValue"]),
    })
    return out


def _fit_cost(metrics: dict, target: dict) -> float:
    if not metrics["stable"]:
        return 1e6
    cost = 0.0
    for key in ("rise_s", "settling_s", "overshoot_pct", "peak_time_s", "settling_min"):
        cost += ((metrics[key] - target[key]) / target[key]) ** 2
    return cost


def fit_tune(target: dict, sample_time: float = PAPER_SAMPLE_TIME_S, progress: bool = False):
    """Gains of eq 36 on eq 35 whose step matches a printed tune (the paper prints no gains).

    A coarse log grid, then Nelder-Mead from the best point. Returns (gains, metrics, cost).
    """
    from scipy.optimize import minimize
    from tqdm import tqdm

    plant = plant_eq35(sample_time)
    horizon = 4.0 * target["settling_s"]

    def evaluate(log_gains):
        kp, ki, kd = np.exp(log_gains)
        return step_metrics(closed_loop(pid_eq36(kp, ki, kd, sample_time), plant), horizon)

    grid = [(lp, li, ld) for lp in np.linspace(-4.5, 0.0, 7) for li in np.linspace(-9.0, -3.0, 5)
            for ld in np.linspace(-3.5, 0.0, 6)]
    scored = []
    for point in tqdm(grid, desc="fit grid", leave=False, disable=not progress):
        scored.append((_fit_cost(evaluate(np.array(point)), target), point))
    scored.sort(key=lambda item: item[0])
    # The metrics are quantised to the sample time, so the cost is piecewise flat:
    # polish a few of the best grid points and keep the best result.
    res = None
    for _, point in scored[:4]:
        r = minimize(lambda g: _fit_cost(evaluate(g), target), np.array(point), method="Nelder-Mead",
                     options={"maxiter": 400, "xatol": 1e-5, "fatol": 1e-10})
        if res is None or r.fun < res.fun:
            res = r
    gains = tuple(float(v) for v in np.exp(res.x))
    return gains, evaluate(res.x), float(res.fun)


@dataclass
class Row:
    """One line of the comparison table."""

    item: str
    paper: str
    ours: str
    verdict: str  # "reproduces" / "does not" / "consistent" / "info"


@dataclass
class DesignReport:
    sample_time: float
    gains_sketch: tuple[float, float, float]
    gains_design: tuple[float, float, float]
    rows: list[Row] = field(default_factory=list)
    user_metrics: dict = field(default_factory=dict)
    fast_fit: tuple = ()
    systems: dict = field(default_factory=dict)


def _close(ours: float, paper: float, key: str, sample_time: float) -> bool:
    if not math.isfinite(ours):
        return False
    if key.endswith("_s"):
        return abs(ours - paper) <= sample_time / 2 + 1e-9
    if key == "overshoot_pct":
        return abs(ours - paper) <= 0.05
    return abs(ours - paper) <= 0.0005 + 1e-9


def _figure_text(v: float, key: str = "") -> str:
    if isinstance(v, float) and not math.isfinite(v):
        return "unstable"
    if key == "overshoot_pct":
        return f"{v:.2f}"
    if key.endswith("_s"):
        return f"{v:.2f}"
    return f"{v:.4f}"


def build_report(sample_time: float = PAPER_SAMPLE_TIME_S,
                 gains_sketch: tuple[float, float, float] = SKETCH_GAINS,
                 gains_design: tuple[float, float, float] | None = None,
                 progress: bool = False) -> DesignReport:
    """Every check of the paper's design chain, plus the loop for the given gains and sample time."""
    if not (sample_time > 0 and math.isfinite(sample_time)):
        raise BallplateError(f"--sample-time: must be positive, got {sample_time}")
    if gains_design is None:
        gains_design = tuple(g * SKETCH_TO_DESIGN for g in gains_sketch)
    else:
        gains_sketch = tuple(g / SKETCH_TO_DESIGN for g in gains_design)
    rep = DesignReport(sample_time, tuple(gains_sketch), tuple(gains_design))
    rows = rep.rows
    T0 = PAPER_SAMPLE_TIME_S

    # Plant and its discretisation.
    k = 5.0 / 7.0 * G
    rows.append(Row("eq 30-33 plant gain 5g/7 (1/s^2)", "7 (eq 35 uses 7)", f"{k:.4f}",
                    "reproduces" if abs(k - 7.0) < 0.01 else "does not"))
    zoh = plant_zoh(T0)
    num = np.ravel(zoh.num[0][0]) / T0 ** 2
    den = np.ravel(zoh.den[0][0])
    rows.append(Row("eq 35 ZOH of eq 32, T=0.2 s", "3.5 T^2 (z+1)/(z-1)^2",
                    f"{num[0]:.4f} T^2 (z{num[1] / num[0]:+.4f})/(z^2{den[1]:+.4f}z{den[2]:+.4f})",
                    "reproduces" if np.allclose(num / num[0], [1, 1], atol=1e-9)
                    and abs(num[0] - 3.5) < 0.01 else "does not"))
    rows.append(Row("sample time from 60 fps", "0.2 s", f"1/60 = {1 / 60:.4f} s; sketch uses 0.020 s",
                    "does not"))
    rows.append(Row("I_b = (2/pi) m r^2 (text after eq 29)", "gives 5/7",
                    f"5/7 needs 2/5; 2/pi gives {1 / (1 + 2 / math.pi):.4f}", "does not"))

    # Eq 37: structure, as printed, rebuilt.
    s = eq37_structure()
    rows.append(Row("eq 37 = eq 35 + eq 36 in unity feedback", "(implied)",
                    f"den-num = (z-1)^3 within {s['max_dev_from_(z-1)^3']:.1e}, num(-1) = "
                    f"{s['num_at_z=-1']:.1e}", "reproduces"))
    kp37, ki37, kd37 = implied_gains(T0)
    rows.append(Row("gains behind eq 37 at T=0.2 s (design units)", "not printed",
                    f"Kp {kp37:.4f}, Ki {ki37:.5f}, Kd {kd37:.4f} (sketch units "
                    f"{kp37 / SKETCH_TO_DESIGN:.4f}, {ki37 / SKETCH_TO_DESIGN:.5f}, "
                    f"{kd37 / SKETCH_TO_DESIGN:.4f})", "info"))
    rep.systems["eq37_printed"] = eq37_printed(T0)
    printed = step_metrics(rep.systems["eq37_printed"], horizon_s=600.0)
    rows.append(Row("eq 37 as printed: DC gain", "1 (integral action)", f"{s['dc_gain']:.4f}", "does not"))
    rows.append(Row("eq 37 as printed: slowest pole", "-", f"|z| = {printed['max_pole_radius']:.5f}", "info"))
    for key in ("rise_s", "settling_s", "overshoot_pct", "peak", "peak_time_s"):
        paper = PAPER_TUNES["slow"][key]
        ok = _close(printed[key], paper, key, T0)
        rows.append(Row(f"eq 37 as printed: {METRIC_LABELS[key]}", _figure_text(paper, key) + " (slow)",
                        _figure_text(printed[key], key), "reproduces" if ok else "does not"))
    rep.systems["eq37_rebuilt"] = eq37_repaired(T0)
    rebuilt = step_metrics(rep.systems["eq37_rebuilt"])
    for key in METRIC_LABELS:
        paper = PAPER_TUNES["slow"][key]
        ok = _close(rebuilt[key], paper, key, T0)
        rows.append(Row(f"eq 37 rebuilt vs slow tune: {METRIC_LABELS[key]}", _figure_text(paper, key),
                        _figure_text(rebuilt[key], key), "reproduces" if ok else "does not"))

    # The fast tune: no gains printed; does any PID of eq 36 produce its numbers?
    gains, fit_metrics, cost = fit_tune(PAPER_TUNES["fast"], T0, progress=progress)
    rep.fast_fit = (gains, fit_metrics, cost)
    rep.systems["fast_fit"] = closed_loop(pid_eq36(*gains, T0), plant_eq35(T0))
    rows.append(Row("fast tune gains (fitted, design units)", "not printed",
                    f"Kp {gains[0]:.4f}, Ki {gains[1]:.6f}, Kd {gains[2]:.4f} (fit cost {cost:.1e})",
                    "info"))
    for key in METRIC_LABELS:
        paper = PAPER_TUNES["fast"][key]
        ok = _close(fit_metrics[key], paper, key, T0)
        rows.append(Row(f"fast tune, fitted PID: {METRIC_LABELS[key]}", _figure_text(paper, key),
                        _figure_text(fit_metrics[key], key), "reproduces" if ok else "does not"))

    # The sketch's own gains through the paper's equations.
    for t_s in sorted({T0, SKETCH_SAMPLE_TIME_S}):
        sk = tuple(g * SKETCH_TO_DESIGN for g in SKETCH_GAINS)
        m = step_metrics(closed_loop(pid_eq36(*sk, t_s), plant_eq35(t_s)))
        rows.append(Row(f"sketch gains 0.072/0.0025/0.07 at T={t_s:g} s", "'2s settling time' (comment)",
                        f"rise {_figure_text(m['rise_s'], 'rise_s')} s, settle {_figure_text(m['settling_s'], 'settling_s')} s, "
                        f"OS {_figure_text(m['overshoot_pct'], 'overshoot_pct')}%", "does not"
                        if not (m["stable"] and m["settling_s"] <= 2.0) else "reproduces"))

    # The loop asked for on the command line.
    user = closed_loop(pid_eq36(*rep.gains_design, sample_time), plant_eq35(sample_time))
    rep.systems["user"] = user
    rep.user_metrics = step_metrics(user, horizon_s=max(300.0, 50 * sample_time))
    return rep


def report_markdown(rep: DesignReport, figures: dict[str, str] | None = None) -> str:
    lines = ["# Design report: the paper's PID design, recomputed", "",
             "Plant eq 32 (x_dd = 5/7 g alpha, x in m, alpha in rad), ZOH eq 35, PID eq 36 in "
             "unity feedback; metrics by python-control `step_info` (2% band, 10-90% rise).", "",
             "| check | paper | the paper's equations give | verdict |",
             "|---|---|---|---|"]
    for r in rep.rows:
        lines.append(f"| {r.item} | {r.paper} | {r.ours} | {r.verdict} |")
    m = rep.user_metrics
    g = rep.gains_design
    lines += ["", f"## Requested loop: T = {rep.sample_time:g} s, gains (design units) "
              f"Kp {g[0]:.5g}, Ki {g[1]:.5g}, Kd {g[2]:.5g} "
              f"(sketch units {rep.gains_sketch[0]:.5g}, {rep.gains_sketch[1]:.5g}, {rep.gains_sketch[2]:.5g})",
              ""]
    if m.get("stable"):
        lines += ["| metric | value |", "|---|---|"]
        for key, label in METRIC_LABELS.items():
            lines.append(f"| {label} | {_figure_text(m[key], key)} |")
        lines.append(f"| largest pole radius | {m['max_pole_radius']:.5f} |")
    else:
        lines.append(f"Unstable: largest closed-loop pole radius {m['max_pole_radius']:.4f}.")
    if figures:
        lines += [""] + [f"![{name}]({path})" for name, path in figures.items()]
    return "\n".join(lines) + "\n"


def report_text(rep: DesignReport) -> str:
    """The comparison as an aligned plain-text table for the terminal."""
    w1 = max(len(r.item) for r in rep.rows)
    w2 = max(len(r.paper) for r in rep.rows)
    w3 = max(len(r.ours) for r in rep.rows)
    out = [f"{'check':<{w1}}  {'paper':<{w2}}  {'equations give':<{w3}}  verdict"]
    out += [f"{r.item:<{w1}}  {r.paper:<{w2}}  {r.ours:<{w3}}  {r.verdict}" for r in rep.rows]
    m = rep.user_metrics
    g = rep.gains_design
    out.append("")
    out.append(f"requested loop: T={rep.sample_time:g} s, Kp {g[0]:.5g}, Ki {g[1]:.5g}, Kd {g[2]:.5g} "
               "(design units)")
    if m.get("stable"):
        out.append("  " + ", ".join(f"{METRIC_LABELS[k]} {_figure_text(m[k], k)}" for k in METRIC_LABELS))
    else:
        out.append(f"  unstable (largest pole radius {m['max_pole_radius']:.4f})")
    return "\n".join(out)


def save_figures(rep: DesignReport, directory) -> dict[str, str]:
    """Step responses and the root locus of the requested open loop, as PNG files."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ct = _ct()
    directory = Path(directory)
    files = {}

    def save(fig, name):
        with atomic_path(directory / name, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
        plt.close(fig)
        files[name.removesuffix(".png")] = name

    fig, ax = plt.subplots(figsize=(8, 4.5))
    curves = [("eq 37 as printed", rep.systems["eq37_printed"]),
              ("eq 37 rebuilt (= slow tune)", rep.systems["eq37_rebuilt"]),
              ("fast tune (fitted gains)", rep.systems["fast_fit"]),
              (f"requested, T={rep.sample_time:g} s", rep.systems["user"])]
    for label, sys in curves:
        if not np.all(np.abs(ct.poles(sys)) < 1.0):
            continue
        n = int(round(30.0 / sys.dt)) + 1
        resp = ct.step_response(sys, timepts=np.arange(n) * sys.dt)
        ax.step(resp.time, np.ravel(resp.outputs), where="post", label=label)
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("ball position / step")
    ax.set_title("Discrete closed-loop step responses (eq 35 + eq 36)")
    ax.legend()
    ax.grid(alpha=0.3)
    save(fig, "step_response.png")

    openloop = pid_eq36(*rep.gains_design, rep.sample_time) * plant_eq35(rep.sample_time)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
    plt.sca(axes[0])
    ct.root_locus_plot(plant_continuous(), ax=axes[0])
    axes[0].set_title("open-loop plant eq 32 (s-plane)")
    axes[0].set_xlabel("Re(s) (1/s)")
    axes[0].set_ylabel("Im(s) (rad/s)")
    ct.root_locus_plot(openloop, ax=axes[1])
    theta = np.linspace(0.0, 2.0 * math.pi, 400)
    (circle,) = axes[1].plot(np.cos(theta), np.sin(theta), "k:", lw=0.8, label="unit circle")
    cl_poles = np.asarray(ct.poles(rep.systems["user"]))
    (stars,) = axes[1].plot(cl_poles.real, cl_poles.imag, "r*", ms=10, label="closed loop at these gains")
    axes[1].set_xlim(-1.2, 1.2)
    axes[1].set_ylim(-1.2, 1.2)
    axes[1].set_aspect("equal")
    axes[1].legend(handles=[circle, stars], loc="lower left", fontsize=8)
    axes[1].set_title(f"C(z)G(z), T={rep.sample_time:g} s (z-plane)")
    axes[1].set_xlabel("Re(z)")
    axes[1].set_ylabel("Im(z)")
    fig.tight_layout()
    save(fig, "root_locus.png")
    return files
