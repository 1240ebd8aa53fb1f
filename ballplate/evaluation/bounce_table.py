"""The bounce benchmark as a table: one row per figure, one column per case, Markdown or plain text,
with the title (rig, camera, plants) and the targets the figures are read against."""

from __future__ import annotations

import math

import numpy as np

from ballplate.evaluation.bounce_bench import (
    BOUNCE_RESTITUTION,
    CATCH_AT_S,
    CATCH_FROM_M,
    CIRCLE_PERIOD_S,
    CIRCLE_RADIUS_M,
    LAUNCH_APEX_M,
    REST_HOP_M,
    STEADY_APEX_M,
    BounceBench,
    CaseResult,
)

CASE_TITLES = {
    "steady": f"steady {STEADY_APEX_M * 1000:g} mm",
    "circle": f"circle r {CIRCLE_RADIUS_M * 1000:g} mm / {CIRCLE_PERIOD_S:g} s",
    "launch": f"launch to {LAUNCH_APEX_M * 1000:g} mm",
    "catch": f"catch from {CATCH_FROM_M * 1000:g} mm",
}

TARGETS = ("Targets: steady 30 mm for 60 s, 0 lost on 20 plants, apex RMS <= 3 mm (OpenCV 640x480) or <= 5 mm "
           "(Pixy2 60 fps), landing RMS <= 10 mm; circle landing RMS <= 15 mm, 0 lost; launch apex within 5 mm of "
           "40 mm, first try; catch at rest within 1.5 s, 0 lost.")


def _median_worst(values: list, spec: str, worst=max) -> str:
    """``median / worst`` of the figures, ``-`` where no run gave one, ``inf`` for an unbounded ratio."""
    if not values:
        return "-"
    def text(v: float) -> str:
        return "inf" if not math.isfinite(v) else format(v, spec)
    return f"{text(float(np.median(values)))} / {text(float(worst(values)))}"


def _lost(case: CaseResult) -> str:
    return f"{sum(r['lost'] for r in case.runs)} of {len(case.runs)}"


def _never_rested(case: CaseResult) -> str:
    return str(sum(r.get("rest_s") is None for r in case.runs))


def _decayed(case: CaseResult) -> str:
    return f"{sum(r.get('decayed_s') is not None for r in case.runs)} of {len(case.runs)}"


def _held(run: dict) -> bool:
    return not run["lost"] and run.get("decayed_s") is None


def _held_in_reach(case: CaseResult) -> str:
    """Held to the run's end, of the plants whose drive reaches the bound (the others are out of reach)."""
    reach = [r for r in case.runs if r.get("feasible")]
    return f"{sum(_held(r) for r in reach)} of {len(reach)}"


def _abs_worst(values: list) -> float:
    return max(values, key=abs)


ROWS = [
    ("balls lost", _lost),
    ("bounce decayed to rest and the ball balanced (not lost, not bouncing at the end)", _decayed),
    ("still bouncing at the run's end, of the plants the physics admits", _held_in_reach),
    (f"bouncing time before it decayed, last hop over {REST_HOP_M * 1000:g} mm (s), median / shortest",
     lambda c: _median_worst(c.values("decayed_s"), ".1f", min)),
    ("hops counted (after the drop), median / fewest", lambda c: _median_worst(c.values("hops"), ".0f", min)),
    ("apex RMS error (mm), median / worst plant", lambda c: _median_worst(c.values("apex_rms_mm"), ".2f")),
    ("hops within 10 % of the asked apex, median / worst plant",
     lambda c: _median_worst(c.values("within"), ".0%", min)),
    ("landing point RMS from the reference (mm), median / worst", lambda c: _median_worst(c.values("landing_rms_mm"), ".1f")),
    ("launch: first apex error (mm), median / largest", lambda c: _median_worst(c.values("first_apex_error_mm"), "+.1f",
                                                                                _abs_worst)),
    (f"catch: time to rest, no hop over {REST_HOP_M * 1000:g} mm after it (s), median / worst",
     lambda c: _median_worst(c.values("rest_s"), ".2f")),
    ("catch: never at rest by the run's end", _never_rested),
    ("the plate's lag behind its commanded heave while it bounces (ms), median / worst",
     lambda c: _median_worst(c.values("plate_lag_ms"), ".1f")),
    ("plate acceleration asked / the plant's steppers' limit, median / worst",
     lambda c: _median_worst(c.values("accel_over_limit"), ".2f")),
    ("asked apex / highest steady apex of the plant, median / worst",
     lambda c: _median_worst(c.values("apex_over_max"), ".2f")),
    ("plants where the physics admits a steady bounce", lambda c: f"{sum(r['feasible'] for r in c.runs)} of {len(c.runs)}"),
    ("the plant's heave acceleration over the bound 2 g (1 - e) / (1 + e), median / lowest",
     lambda c: _median_worst(c.values("drive_over_bound"), ".2f", min)),
]

# rows that mean nothing for a case
NOT_FOR = {"launch: first apex error (mm), median / largest": ("steady", "circle", "catch"),
           f"catch: time to rest, no hop over {REST_HOP_M * 1000:g} mm after it (s), median / worst":
               ("steady", "circle", "launch"),
           "catch: never at rest by the run's end": ("steady", "circle", "launch"),
           "bounce decayed to rest and the ball balanced (not lost, not bouncing at the end)": ("launch", "catch"),
           "still bouncing at the run's end, of the plants the physics admits": ("launch", "catch"),
           f"bouncing time before it decayed, last hop over {REST_HOP_M * 1000:g} mm (s), median / shortest":
               ("launch", "catch")}


def _cell(label: str, case: CaseResult, fill) -> str:
    if not case.available:
        return "not available"
    if case.case in NOT_FOR.get(label, ()):
        return ""
    return fill(case)


def title(bench: BounceBench) -> str:
    rig = bench.rig
    lo, hi = BOUNCE_RESTITUTION
    fed = " fed the simulator's true state" if bench.truth else ""
    return (f"rig {rig.name}, camera {bench.camera}, controller {bench.controller}{fed}: {bench.plants} held-out plants, seeds {bench.seeds[0]}-"
            f"{bench.seeds[1]} (restitution {lo:g}-{hi:g}){', --quick (shorter runs)' if bench.quick else ''}; "
            f"steppers {rig.stepper.max_speed_steps_s:g} steps/s, {rig.stepper.max_accel_steps_s2:g} steps/s^2 "
            f"before each plant's scale; camera {rig.camera.fps:g} fps")


def notes(bench: BounceBench) -> list[str]:
    out = [f"- {c.case}: {c.why}" for c in bench.cases if not c.available]
    out += [f"- {c.case}, plant {r['seed']} (e = {r['restitution']:.3f}): ball lost"
            for c in bench.cases for r in c.runs if r["lost"]]
    if any(c.case == "catch" and c.available for c in bench.cases):
        out.append(f"- catch: the steady bounce runs {CATCH_AT_S:g} s before the catch is asked")
    return out


def _outcome(run: dict) -> str:
    if run["lost"]:
        return "lost"
    return "held" if run.get("decayed_s") is None else f"decayed after {run['decayed_s']:.1f} s"


def _two(v) -> str:
    return "-" if v is None else f"{v:.2f}"


def plant_rows(case: CaseResult) -> list[list[str]]:
    """Per plant of ``case``: its restitution, its drive (true and identified) against the bound, and
    what the bounce did: a plant under the bound is out of reach, not a failure of the planner."""
    return [[str(r["seed"]), f"{r['restitution']:.3f}", _two(r.get("drive_accel")), _two(r.get("identified_accel")),
             _two(r.get("bound_accel")), _two(r.get("drive_over_bound")),
             "" if r.get("feasible", True) else "out of reach", _outcome(r), _two(r.get("apex_rms_mm"))]
            for r in sorted(case.runs, key=lambda r: r["seed"])]


PLANT_HEAD = ["plant", "e", "heave accel (m/s^2)", "identified", "bound (m/s^2)", "ratio", "reach", "bounce",
              "apex RMS (mm)"]


def plant_table(bench: BounceBench, markdown: bool = True) -> list[str]:
    """The steady case plant by plant (nothing where it did not run)."""
    steady = next((c for c in bench.cases if c.case == "steady" and c.available and c.runs), None)
    if steady is None:
        return []
    rows = plant_rows(steady)
    intro = (f"{CASE_TITLES['steady']}, plant by plant (the heave acceleration the plant's steppers give from rest, the "
             f"one identified from its drive's positions where the recording pins it down, the bound at the impact "
             f"speed and the plant's figure there over it):")
    if markdown:
        return ["", intro, "", "| " + " | ".join(PLANT_HEAD) + " |", "|" + "---|" * len(PLANT_HEAD)] + \
            ["| " + " | ".join(r) + " |" for r in rows]
    widths = [max(len(r[i]) for r in rows + [PLANT_HEAD]) for i in range(len(PLANT_HEAD))]
    return ["", intro] + ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in [PLANT_HEAD] + rows]


def table(bench: BounceBench, markdown: bool = True) -> str:
    """The benchmark as a table (Markdown, or aligned plain text), its title, targets and notes."""
    head = ["figure"] + [CASE_TITLES.get(c.case, c.case) for c in bench.cases]
    rows = [[label] + [_cell(label, c, fill) for c in bench.cases] for label, fill in ROWS]
    if markdown:
        out = [f"### {title(bench)}", "", TARGETS, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(r) + " |" for r in rows]
    else:
        widths = [max(len(r[i]) for r in rows + [head]) for i in range(len(head))]
        out = [title(bench), TARGETS, ""]
        out.append("  ".join(h.ljust(w) for h, w in zip(head, widths)))
        out += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    return "\n".join(out + [""] + notes(bench) + plant_table(bench, markdown))
