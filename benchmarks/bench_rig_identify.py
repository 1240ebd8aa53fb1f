#!/usr/bin/env python3
"""``rig identify`` against ``sim-rig --plant`` on held-out plants: each estimate against the plant's truth.

For each plant (``random:SEED``, the held-out benchmark's seeds 10000 and up by default, which nothing
tunes on): a fresh ``ballplate sim-rig --plant random:SEED --start-mm 0,0 --place-on-run --metrics F`` on a
pty (the ball put down at the centre, where the guide asks for it), a rig file made from the default
profile, ``ballplate rig identify --port PTY --rig FILE --calibration (the nominal camera) --duration D``,
then the file it wrote read back and the estimates it printed, each next to the plant's truth:

- level: the written offsets against the plant's ``roll_offset_deg`` / ``pitch_offset_deg`` (target 0.05 deg);
- latency: the printed estimate (the one written, what the estimator predicts over: a target leaving the host
  to the ball's response received, the plate modelled at the rig file's stepper limits) and its sigma against
  the loop's true latency, the plant's camera latency plus the board's part of the link, which sim-rig
  measures on its own clock (``blocks_transport_mean_ms``: from each camera frame's delivery to its BLOCKS leaving the board),
  plus the host's part, from each BLOCKS leaving the board to the next SET_TARGETS arriving, also on the
  board's clock (``targets_round_trip_mean_ms``: the pty both ways, the host's reader and its loop; means, as
  the fit reads them), plus the
  plate's lag behind its motors (the shafts' backlash: on ``sim-rig`` the firmware's planner runs the rig file's
  limits, so the backlash is the drive's only lag past the link), measured on the simulator's own plate in a
  ``balance --sim --plant`` recording of the same plant and run, plus the time the emulated plate had held the
  firmware's count at each frame's exposure (``plate_hold_mean_ms``: it takes the counts at the end of each pass
  of the board's thread) (target 0.2 frames);
- the ball kind printed against the plant's; the board's clock (the stalls it caught up on, and those it
  did not, in s); and, for a run that saved nothing, its last line.

``--step N`` then runs the 100 mm step from (100, 0) mm with the rig file the run wrote N times on a fresh
sim-rig (settling on its truth) and with N noise seeds in ``balance --sim --plant``, on the plant as drawn and
as sim-rig has it (its drive at the firmware's limits, its transport the link's), medians compared (target:
within 10 %). ``--offline`` also identifies
that ``balance --sim --plant`` recording (no link, no stalls: truth is the plant's camera latency plus the
plate's true lag behind the rig file's replay, :mod:`ballplate.evaluation.latency_truth`), the fit's own floor.

    python benchmarks/bench_rig_identify.py [--plants 10] [--first-seed 10000] [--duration 60] [--offline]
                                            [--keep DIR] [--step [N]] [--offline-only]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from sim_rig_process import nominal_calibration, start_sim_rig, stop_sim_rig  # noqa: E402

WOBBLE = "wobble:60:5:4:0.7"
FPS = 60.0
STEP_S = 6.0  # the step's run, as bench_live_vs_sim's
STEP_TOL = 0.10
LEVEL_TOL_DEG = 0.05
LATENCY_TOL_FRAMES = 0.2
LATENCY_LINE = re.compile(r"latency, command to ball\s+([+-][\d.]+) \+- ([\d.]+) frames(.*)")
LOOP_LINE = re.compile(r"block received -> targets written: median ([\d.]+) ms")
KIND_LINE = re.compile(r"ball gain k g .*-> (solid|hollow|n/a)")


def _sim_rig(seed: int, port: Path, metrics: Path, start: str = "0,0", noise_seed: int = 0) -> subprocess.Popen:
    """sim-rig on ``port`` with the plant ``random:SEED`` and the noise of ``balance --sim --seed NOISE_SEED``
    (the same seeds draw the same camera and plant noise), once its pty is there."""
    return start_sim_rig("--link", str(port), "--plant", f"random:{seed}", "--seed", str(noise_seed), "--start-mm",
                         start, "--place-on-run", "--duration", "600", "--metrics", str(metrics))


def _last_line(out: subprocess.CompletedProcess) -> str:
    """A command's last line of output (its stderr's when it printed nothing)."""
    return (out.stdout.strip().splitlines() or out.stderr.strip().splitlines() or ["-"])[-1]


def _why(out: subprocess.CompletedProcess) -> str:
    """Why a run saved nothing: its last line, and what the fit left undetermined."""
    if out.returncode == 0:
        return ""
    lines = out.stdout.strip().splitlines()
    # each label: what stands before its value (or before the padding of a label without one)
    undetermined = [re.split(r"\s{2,}|\s[+-]\d", ln.split("NOT DETERMINED")[0].strip())[0]
                    for ln in lines if "NOT DETERMINED" in ln]
    return _last_line(out) + (f" [not determined: {', '.join(undetermined)}]" if undetermined else "")


def live(seed: int, duration: float, work: Path, keep: Path | None = None) -> dict:
    """``rig identify`` on sim-rig: what it wrote and printed, and the truth sim-rig measured (``keep``: the
    folder the run's recording is kept in, as ``SEED``)."""
    port, rig, metrics = work / "tty", work / "rig.toml", work / "truth.json"
    rig.write_text('# made by bench_rig_identify\nprofile = "default"\n', encoding="utf-8")
    record = ["--record", str(keep / str(seed))] if keep is not None else []
    sim = _sim_rig(seed, port, metrics)
    try:
        out = subprocess.run([sys.executable, "-m", "ballplate", "rig", "identify", "--port", str(port), "--rig",
                              str(rig), "--calibration", str(nominal_calibration(work / "cal.toml")),
                              "--duration", str(duration), *record], capture_output=True, text=True,
                             timeout=duration + 180, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    finally:
        stop_sim_rig(sim)
    data = tomllib.loads(rig.read_text(encoding="utf-8"))
    truth = json.loads(metrics.read_text(encoding="utf-8")) if metrics.exists() else {}
    lat = LATENCY_LINE.search(out.stdout)
    loop = LOOP_LINE.search(out.stdout)
    kind = KIND_LINE.search(out.stdout)
    plate = data.get("plate", {})
    return {"exit": out.returncode, "why": _why(out),
            "roll": plate.get("level_offset_roll_deg"), "pitch": plate.get("level_offset_pitch_deg"),
            "latency": float(lat.group(1)) if lat else math.nan,
            "latency_sigma": float(lat.group(2)) if lat else math.nan,
            "latency_determined": bool(lat) and "NOT DETERMINED" not in lat.group(3),
            # the kind printed (a file that already held it is not rewritten): None when not determined
            "hollow": {"hollow": True, "solid": False}.get(kind.group(1)) if kind else None,
            "transport_ms": truth.get("blocks_transport_mean_ms"), "loop_ms": float(loop.group(1)) if loop else None,
            "round_trip_ms": truth.get("targets_round_trip_mean_ms"), "hold_ms": truth.get("plate_hold_mean_ms"),
            "caught_up_s": truth.get("board_caught_up_s"),
            "behind_s": truth.get("board_behind_s")}


def live_step(seed: int, rig: Path, work: Path, noise_seed: int = 0) -> float | None:
    """The 100 mm step from (100, 0) mm on sim-rig with the identified ``rig`` and the noise of ``balance --sim
    --seed NOISE_SEED``: its settling on the truth (s); None, with why on stderr, for a run that did not settle."""
    port, metrics = work / "step-tty", work / "step.json"
    metrics.unlink(missing_ok=True)  # a sim-rig that writes none must not leave the last run's to be read
    sim = _sim_rig(seed, port, metrics, start="100,0", noise_seed=noise_seed)
    try:
        out = subprocess.run([sys.executable, "-m", "ballplate", "balance", "--live", "--port", str(port), "--rig",
                              str(rig), "--calibration", str(nominal_calibration(work / "cal.toml")), "--duration",
                              str(STEP_S)], capture_output=True, text=True, timeout=180,
                             env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    finally:
        stop_sim_rig(sim)
    truth = json.loads(metrics.read_text(encoding="utf-8")) if metrics.exists() else {}
    if truth.get("settling_time_s") is None:
        print(f"{seed} seed {noise_seed}: no settling ({truth.get('message', 'no truth metrics')}; the host's last line: "
              f"{_last_line(out)})", file=sys.stderr, flush=True)
    return truth.get("settling_time_s")


def sim_step(seed: int, rig: Path, noise_seed: int = 0, as_sim_rig: bool = False,
             transport_ms: float | None = None) -> float | None:
    """The same step in ``balance --sim --plant random:SEED`` with the identified ``rig``. ``as_sim_rig``: the
    plant as sim-rig emulates it (its drive the firmware's, at the rig file's limits, and the link's measured
    ``transport_ms``) rather than as drawn (its own slower steppers and transport)."""
    import dataclasses

    from ballplate.api import BalanceOptions, balance, load_rig
    from ballplate.sim.plant import random_plant

    plant = random_plant(seed)
    if as_sim_rig:
        plant = dataclasses.replace(plant, accel_scale=1.0, speed_scale=1.0, **(
            {"transport_delay_ms": transport_ms} if transport_ms is not None else {}))
    return balance(BalanceOptions(rig=load_rig(str(rig)), plant=plant, seed=noise_seed,
                                  duration_s=STEP_S)).metrics["settling_time_s"]


def steps(seed: int, rig: Path, work: Path, repeats: int, transport_ms: float | None) -> dict:
    """``repeats`` live steps and as many of the simulated one (as drawn, and as sim-rig has the plant), on the
    same noise seeds 0, 1, ...: one run of either is a sample, its settling moving by a tenth from seed to seed,
    and a live run on the seed of a simulated one meets the same camera and plant noise."""
    return {"step_live": [live_step(seed, rig, work, s) for s in range(repeats)],
            "step_sim": [sim_step(seed, rig, s) for s in range(repeats)],
            "step_sim_as_rig": [sim_step(seed, rig, s, as_sim_rig=True, transport_ms=transport_ms)
                                for s in range(repeats)]}


def offline(seed: int, duration: float, work: Path, fit: bool = True) -> dict:
    """A ``balance --sim --plant`` recording of the same plant and run, with the truths the simulator's own
    plate gives (the recording's latency, the plate's lag behind its motors, frames) and, with ``fit``,
    ``identify`` on it."""
    from ballplate.app.balance import BalanceOptions, balance
    from ballplate.app.identify import IdentifyOptions, identify
    from ballplate.evaluation.latency_truth import backlash_lag_frames, true_latency_frames
    from ballplate.sim.plant import random_plant

    rec, plant = work / "offline", random_plant(seed)
    balance(BalanceOptions(trajectory=WOBBLE, duration_s=duration, record=str(rec), plant=plant, seed=seed))
    out = {"camera": plant.latency_frames, "truth": true_latency_frames(rec, plant.latency_frames),
           "backlash_lag": backlash_lag_frames(rec)}
    if fit:
        ident = identify(IdentifyOptions(dataset=str(rec)))
        out.update(latency=ident.latency_frames.value, latency_sigma=ident.latency_frames.sigma,
                   latency_determined=ident.latency_frames.determined)
    return out


def row(seed: int, duration: float, with_offline: bool, keep: Path | None = None, step: int = 0) -> dict:
    """One plant: the live run, the truth, and (``with_offline``) the offline fit."""
    from ballplate.evaluation.latency_truth import live_latency_frames
    from ballplate.sim.plant import random_plant

    plant = random_plant(seed)
    with tempfile.TemporaryDirectory() as tmp:
        r = {"seed": seed, **live(seed, duration, Path(tmp), keep)}
        if step and r["exit"] == 0:
            r.update(steps(seed, Path(tmp) / "rig.toml", Path(tmp), step, r["transport_ms"]))
        sim = offline(seed, duration, Path(tmp), fit=with_offline)  # the backlash's lag is measured there
        if with_offline:
            r["offline"] = sim
    r["host_ms"] = r["round_trip_ms"] if r["round_trip_ms"] is not None else r["loop_ms"]
    truth = live_latency_frames(plant.latency_frames, r["transport_ms"] or 0.0, r["host_ms"] or 0.0,
                                sim["backlash_lag"], FPS, hold_ms=r["hold_ms"] or 0.0)
    r.update(true_roll=plant.roll_offset_deg, true_pitch=plant.pitch_offset_deg, true_hollow=plant.hollow,
             camera_latency=plant.latency_frames, backlash_lag=sim["backlash_lag"],
             true_latency=truth, offline_true_latency=sim["truth"])
    r["level_err"] = (max(abs(r["roll"] - r["true_roll"]), abs(r["pitch"] - r["true_pitch"]))
                      if r["roll"] is not None and r["pitch"] is not None else None)
    r["latency_err"] = r["latency"] - r["true_latency"]
    return r


HEADER = (f"{'seed':>6} {'exit':>4} | {'roll':>7} {'true':>7} {'pitch':>7} {'true':>7} {'err':>6} | {'latency':>7} "
          f"{'sigma':>5} {'det':>3} {'cam':>5} {'board':>5} {'host':>5} {'lash':>5} {'hold':>5} {'true':>5} {'err':>6} | {'ball':>6} {'true':>6} | "
          f"{'caught':>6} {'behind':>6}")


def _kind(hollow) -> str:
    return "-" if hollow is None else ("hollow" if hollow else "solid")


def _median(values: list) -> float | None:
    """The median settling of runs that settled (None when any never did: its median is not a time)."""
    return None if not values or any(v is None for v in values) else statistics.median(values)


def _spread(values: list) -> str:
    m = _median(values)
    return "never" if m is None else f"{m:.2f} s ({min(values):.2f}-{max(values):.2f})"


def _each(values: list) -> str:
    """Each run's settling (s), in seed order."""
    return "/".join("never" if v is None else f"{v:.2f}" for v in values)


def _median_ratio(a: list, b: list) -> float | None:
    ma, mb = _median(a), _median(b)
    return ma / mb if ma and mb else None


def _ratio(a: list, b: list) -> str:
    x = _median_ratio(a, b)
    return "-" if x is None else f"{x:.3f}"


def print_row(r: dict) -> None:
    def num(v, fmt):
        return f"{v:{fmt}}" if isinstance(v, (int, float)) and not (isinstance(v, float) and math.isnan(v)) else \
            f"{'-':>{int(fmt.split('.')[0].lstrip('+'))}}"

    board, host, hold = ((v or 0.0) / 1000.0 * FPS for v in (r["transport_ms"], r["host_ms"], r["hold_ms"]))
    print(f"{r['seed']:>6} {r['exit']:>4} | {num(r['roll'], '+7.3f')} {r['true_roll']:+7.3f} "
          f"{num(r['pitch'], '+7.3f')} {r['true_pitch']:+7.3f} {num(r['level_err'], '6.3f')} | "
          f"{num(r['latency'], '7.2f')} {num(r['latency_sigma'], '5.2f')} {'yes' if r['latency_determined'] else 'no':>3} "
          f"{r['camera_latency']:5.2f} {board:5.2f} {host:5.2f} {r['backlash_lag']:5.2f} {hold:5.2f} {r['true_latency']:5.2f} {num(r['latency_err'], '+6.2f')} | "
          f"{_kind(r['hollow']):>6} {_kind(r['true_hollow']):>6} | {num(r['caught_up_s'], '6.2f')} "
          f"{num(r['behind_s'], '6.2f')}   (load {os.getloadavg()[0]:.1f}; the host loop's own median "
          f"{num(r['loop_ms'], '1.1f')} ms) {r['why']}", flush=True)
    if "step_live" in r:
        print(f"{'':>6} step with the identified rig (median of {len(r['step_live'])}, range): live "
              f"{_spread(r['step_live'])}, balance --sim {_spread(r['step_sim'])}, as sim-rig has the plant "
              f"{_spread(r['step_sim_as_rig'])}; live/sim {_ratio(r['step_live'], r['step_sim'])}, live/as-rig "
              f"{_ratio(r['step_live'], r['step_sim_as_rig'])}; by noise seed live {_each(r['step_live'])}, as sim-rig "
              f"has the plant {_each(r['step_sim_as_rig'])}", flush=True)
    if "offline" in r:
        o = r["offline"]
        print(f"{'':>6} offline (balance --sim --plant, identify): latency {o['latency']:.2f} +- {o['latency_sigma']:.2f} "
              f"frames ({'determined' if o['latency_determined'] else 'not determined'}), truth "
              f"{r['offline_true_latency']:.2f}, error {o['latency'] - r['offline_true_latency']:+.2f}", flush=True)


def summary(rows: list[dict]) -> None:
    saved = [r for r in rows if r["exit"] == 0]
    level = sum(r["level_err"] is not None and r["level_err"] <= LEVEL_TOL_DEG for r in saved)
    latency = sum(abs(r["latency_err"]) <= LATENCY_TOL_FRAMES for r in rows if math.isfinite(r["latency_err"]))
    print(f"\n{len(saved)} of {len(rows)} runs saved; level within {LEVEL_TOL_DEG} deg on {level}; latency within "
          f"{LATENCY_TOL_FRAMES} frames of the truth on {latency} (determined on "
          f"{sum(r['latency_determined'] for r in rows)}); ball kind right on "
          f"{sum(r['hollow'] == r['true_hollow'] for r in rows)} of {len(rows)}")
    for key, what in (("step_sim", "balance --sim"), ("step_sim_as_rig", "the plant as sim-rig has it")):
        ratios = [x for r in rows if (x := _median_ratio(r.get("step_live", []), r.get(key, []))) is not None]
        if ratios:
            print(f"step with the identified rig, live/{what} median settling: {min(ratios):.3f}-{max(ratios):.3f}, "
                  f"within {STEP_TOL:.0%} on {sum(abs(x - 1) <= STEP_TOL for x in ratios)} of {len(ratios)}")
    off = [r for r in rows if "offline" in r]
    if off:
        within = sum(abs(r["offline"]["latency"] - r["offline_true_latency"]) <= LATENCY_TOL_FRAMES for r in off)
        sig = sorted(r["offline"]["latency_sigma"] for r in off)
        print(f"offline: latency within {LATENCY_TOL_FRAMES} frames on {within} of {len(off)}, determined on "
              f"{sum(r['offline']['latency_determined'] for r in off)}; sigma {sig[0]:.2f}-{sig[-1]:.2f} frames")


def offline_only(seeds, duration: float) -> None:
    """``--offline-only``: the ``balance --sim --plant`` recording's fit alone, each plant against its truth."""
    errors = []
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            o = offline(seed, duration, Path(tmp))
        errors.append(o["latency"] - o["truth"])
        print(f"{seed:>6} offline: latency {o['latency']:.2f} +- {o['latency_sigma']:.2f} frames "
              f"({'determined' if o['latency_determined'] else 'not determined'}), truth {o['truth']:.2f} (camera "
              f"{o['camera']:.2f}, backlash {o['backlash_lag']:.2f}), error {errors[-1]:+.2f}",
              flush=True)
    e = [abs(x) for x in errors]
    print(f"\noffline: latency within {LATENCY_TOL_FRAMES} frames on {sum(x <= LATENCY_TOL_FRAMES for x in e)} of "
          f"{len(e)}; mean error {sum(errors) / len(e):+.3f}, RMS {math.sqrt(sum(x * x for x in e) / len(e)):.3f}, "
          f"max {max(e):.2f} frames")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plants", type=int, default=10)
    ap.add_argument("--first-seed", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--offline", action="store_true", help="also identify a balance --sim recording of each plant")
    ap.add_argument("--keep", type=Path, help="keep each live run's recording in this folder (as SEED)")
    ap.add_argument("--step", type=int, nargs="?", const=3, default=0, metavar="N",
                    help="after a saved run, the 100 mm step with the identified rig N times live and with N noise "
                         "seeds in balance --sim (default 3)")
    ap.add_argument("--offline-only", action="store_true",
                    help="only the balance --sim recording's fit of each plant (seconds a plant, no live run)")
    args = ap.parse_args(argv)
    if args.offline_only:
        offline_only(range(args.first_seed, args.first_seed + args.plants), args.duration)
        return 0
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    print("level (deg): written and true; latency (frames): estimate, sigma, determined, the plant's camera, the "
          "board's part of the link, the host's part (from a BLOCKS leaving the board to the next SET_TARGETS arriving, "
          "on the board's clock: the pty both ways and the host's loop), the plate's lag "
          "behind its motors (backlash, on the simulator's plate), the plate's hold of each count until the board's "
          "next pass (at a frame's exposure, mean), their sum (the truth), the error; the board's "
          "stalls (s) caught up on and not")
    print(HEADER)
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.plants):
        rows.append(row(seed, args.duration, args.offline, args.keep, args.step))
        print_row(rows[-1])
    summary(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
