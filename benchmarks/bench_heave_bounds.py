"""Feasibility of a bounce on paper: the rigs' heave limits against the bounce's bounds.

    python benchmarks/bench_heave_bounds.py [--apex-mm 30] [--launch-mm 40]

Prints, for the default, paper and bounce rig profiles: the heave stroke the travel limits
allow, dh/dtheta over the bounce band (home +- 10 mm), the heave speed and acceleration the
stepper limits give there (worst case), and each against the bounds as a ratio (>= 1 reaches):
a steady bounce (least acceleration 2 g (1 - e)/(1 + e), its plate speed and stroke at the
apex), a launch from rest (plate speed sqrt(2 g H), downward acceleration g) and a catch that
matches the ball's speed. Then the drive train: the firmware's step tick and caps (read from
firmware/core/motion.h and the protocol table) and what a NEMA 17 with a 5.18:1 gearbox gives
(torque-limited heave acceleration), from the datasheet figures named below. Then the bounce
profile's full-acceleration triangle as alternating per-frame targets, and the open-loop lock: the
triangle at multiples of the bound with the ball started 1 mm off, simulated exactly by the
tests' impact simulation (tests/control/test_heave_bounds.py). About 4 s.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ballplate.control.heave_bounds import (  # noqa: E402
    PING_PONG_RESTITUTION, bounce_feasibility, heave_limits, heave_slope, hop_period, impact_speed, motor_limits,
    steady_bounce_min_accel, torque_limited_heave_accel)
from ballplate.core.config import G, load_rig  # noqa: E402
from ballplate.core.errors import BallplateError  # noqa: E402
from ballplate.geometry.fastkin import FastKinematics  # noqa: E402
from ballplate.geometry.kinematics import Kinematics  # noqa: E402
from ballplate.link.protocol_table import CONSTANTS  # noqa: E402

RIGS = ("default", "paper", "bounce")
# ITTF ball test (305 mm drop on a steel block, 240-260 mm rebound): e = 0.887-0.923; the ITTF's
# table (Law 2.1.3: "a uniform bounce of about 23 cm" from 30 cm): 0.876; and the lowest e
# 0.75, the lowest restitution the bounce benchmark's held-out plants are specified with.
RESTITUTIONS = (("ping-pong, ITTF low", PING_PONG_RESTITUTION), ("ping-pong, ITTF high", math.sqrt(260 / 305)),
                ("ping-pong on a table", math.sqrt(23 / 30)), ("held-out plants' lowest", 0.75))

# The motor: a 17HS4401 (NEMA 17, 40 mm body), the motor of the 17HS4401S-PG5.18 geared stepper
# (5.18:1 planetary). Figures from its datasheet row as quoted in
# gist.github.com/robertcedwards/3b47f0d5af4cdd30dad80279c71fd15a ("17HS4401 1.8 40 1.7 1.5 2.8 40
# 2.2 54 4 280": step 1.8 deg, length 40 mm, 1.7 A, 1.5 ohm, 2.8 mH, holding 40 N cm, detent
# 2.2 N cm, rotor 54 g cm^2, 4 leads, 280 g); the PG5.18 variant is named in
# github.com/romanhujer/HrEM (README, parts list).
HOLDING_TORQUE = 0.40  # N m
RATED_CURRENT = 1.7  # A
PHASE_INDUCTANCE = 2.8e-3  # H
ROTOR_INERTIA = 54e-7  # kg m^2
SUPPLY = 24.0  # V, the paper's supply ("Power is supplied by a 24V system")
FULL_STEPS_PER_REV = 200
# Assumptions, not datasheet figures (stated in the doc):
PULL_OUT_SHARE = 0.5  # usable share of the holding torque below the corner speed: a design margin
GEAR_EFFICIENCY = 0.7  # one planetary stage is better; 70 % is quoted for multi-stage NEMA 17 gearboxes
MOVING_MASS = 2.0  # kg: the 457 mm aluminium plate (1.33 kg at 3 mm) with its joints and the ball


def firmware_tick_hz() -> int:
    text = (ROOT / "firmware" / "core" / "motion.h").read_text(encoding="utf-8")
    return int(re.search(r"TICK_HZ\s*=\s*(\d+)", text).group(1))


def ratio(x: float) -> str:
    return "inf" if math.isinf(x) else f"{x:.2f}"


def rig_table(apex: float, launch: float) -> None:
    print(f"## Heave limits and the bounce's bounds (apex {apex * 1000:g} mm, launch/catch {launch * 1000:g} mm)\n")
    print("| rig | steps/s, steps/s^2 | stroke mm | band mm | dh/dtheta mm/rad | heave speed m/s | "
          "heave accel m/s^2 (at rest) |")
    print("|---|---|---|---|---|---|---|")
    limits = {}
    for name in RIGS:
        rig = load_rig(name)
        lim = heave_limits(rig)
        limits[name] = (rig, lim)
        st = rig.stepper
        print(f"| {name} | {st.max_speed_steps_s:g}, {st.max_accel_steps_s2:g} | "
              f"{lim.stroke[0] * 1000:.2f} to {lim.stroke[1] * 1000:.2f} | "
              f"{lim.band[0] * 1000:.2f} to {lim.band[1] * 1000:.2f} | "
              f"{min(lim.slopes) * 1000:.2f}-{max(lim.slopes) * 1000:.2f} | {lim.max_speed:.3f} | "
              f"{lim.max_accel:.3f} |")
    print("\n### Steady bounce: each figure of the rig over the bound\n")
    print("| rig | ball | e | bound m/s^2 | accel at the impact speed / bound | plate speed m/s | "
          "speed / need | stroke mm | band / stroke | reaches |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in RIGS:
        rig, lim = limits[name]
        for label, e in RESTITUTIONS:
            v = bounce_feasibility(rig, e, apex, lim)
            verdict = "yes" if v.reaches else f"no ({v.binding})"
            print(f"| {name} | {label} | {e:.3f} | {v.need_accel:.3f} | {ratio(v.accel_ratio)} | "
                  f"{v.need_speed:.4f} | {ratio(v.speed_ratio)} | {v.need_stroke * 1000:.2f} | "
                  f"{ratio(v.stroke_ratio)} | {verdict} |")
    need = impact_speed(launch)
    print(f"\n### Launch from rest and a speed-matched catch ({launch * 1000:g} mm: plate speed {need:.3f} m/s; "
          f"a launch also needs the plate to fall faster than g = {G} m/s^2)\n")
    print("| rig | speed / need | down accel / g (at the launch speed) | launch in one throw | matched catch |")
    print("|---|---|---|---|---|")
    for name in RIGS:
        rig, lim = limits[name]
        speed_r = lim.max_speed / need
        accel_r = lim.accel_at(min(need, lim.max_speed)) / G
        print(f"| {name} | {speed_r:.2f} | {accel_r:.2f} | "
              f"{'yes' if min(speed_r, accel_r) >= 1 else 'no'} | {'yes' if speed_r >= 1 else 'no'} |")
    return limits


def drive_train(limits) -> None:
    caps = dict(CONSTANTS)
    tick = firmware_tick_hz()
    rig, lim = limits["bounce"]
    st = rig.stepper
    microsteps = st.microsteps_per_rev / FULL_STEPS_PER_REV
    steps_per_rad = st.steps_per_deg * 180 / math.pi
    corner_full = SUPPLY / (2 * PHASE_INDUCTANCE * RATED_CURRENT)  # full steps/s
    corner_steps = corner_full * microsteps
    cap_speed = caps["HARD_MAX_SPEED_STEPS_S"]
    cap_accel = caps["HARD_MAX_ACCEL_STEPS_S2"]
    torque = PULL_OUT_SHARE * HOLDING_TORQUE
    print("\n## Drive train: what the firmware's tick and a NEMA 17 with the 5.18:1 gearbox reach\n")
    print(f"- step tick {tick} Hz (firmware/core/motion.h TICK_HZ): at most one step per tick, "
          f"{tick} steps/s = {tick / steps_per_rad:.2f} rad/s at the crank; the firmware's caps "
          f"{cap_speed} steps/s and {cap_accel} steps/s^2 (protocol table HARD_MAX_*)")
    print(f"- {st.microsteps_per_rev} microsteps/rev ({microsteps:g} per full step), gear {st.gear_ratio}: "
          f"{steps_per_rad:.1f} steps per crank radian; the cap {cap_speed} steps/s is "
          f"{cap_speed / microsteps:.0f} full steps/s, {cap_speed / st.microsteps_per_rev * 60:.0f} rpm at the motor")
    print(f"- corner rate V / (2 L I) = {SUPPLY:g} / (2 x {PHASE_INDUCTANCE * 1000:g} mH x {RATED_CURRENT} A) = "
          f"{corner_full:.0f} full steps/s = {corner_steps:.0f} steps/s: the cap is "
          f"{cap_speed / corner_steps:.2f} of it, so the motor keeps its low-speed torque at every speed "
          f"the firmware allows")
    worst_slope = max(lim.slopes)  # the largest lever: the smallest force per unit torque
    a_torque = torque_limited_heave_accel(worst_slope, torque, st.gear_ratio, GEAR_EFFICIENCY, MOVING_MASS,
                                          ROTOR_INERTIA)
    a_steps = a_torque / worst_slope * steps_per_rad
    hold = MOVING_MASS * G * worst_slope / (3 * GEAR_EFFICIENCY * st.gear_ratio)
    print(f"- torque: {PULL_OUT_SHARE:g} x {HOLDING_TORQUE} N m = {torque:.2f} N m at the motor, "
          f"x {st.gear_ratio} x {GEAR_EFFICIENCY} = {torque * st.gear_ratio * GEAR_EFFICIENCY:.2f} N m at the crank; "
          f"holding {MOVING_MASS:g} kg up takes {hold:.3f} N m at the motor "
          f"(dh/dtheta {worst_slope * 1000:.1f} mm/rad)")
    a_down = torque_limited_heave_accel(worst_slope, torque, st.gear_ratio, GEAR_EFFICIENCY, MOVING_MASS,
                                        ROTOR_INERTIA, downward=True)
    print(f"- torque-limited upward heave acceleration {a_torque:.2f} m/s^2 ({a_torque / G:.2f} g) = "
          f"{a_steps:.0f} steps/s^2 at the crank: the firmware's cap {cap_accel} is "
          f"{cap_accel / a_steps:.2f} of it; downward (gravity with the motor) {a_down:.2f} m/s^2 "
          f"({a_down / G:.2f} g) = {a_down / worst_slope * steps_per_rad:.0f} steps/s^2")
    _, a_rad = motor_limits(rig)
    print(f"- the bounce profile ({st.max_speed_steps_s:g} steps/s, {st.max_accel_steps_s2:g} steps/s^2): "
          f"{a_rad:.1f} rad/s^2 at the crank, heave {lim.max_accel:.2f} m/s^2 in the band; the torque-limited "
          f"acceleration is {a_steps / st.max_accel_steps_s2:.2f} of its step acceleration, the firmware's caps "
          f"{cap_speed / st.max_speed_steps_s:.2f} and {cap_accel / st.max_accel_steps_s2:.2f} of its limits; "
          f"a launch from rest needs {G / min(lim.slopes) * steps_per_rad:.0f} steps/s^2 (g in heave at the "
          f"band's smallest dh/dtheta)")


LOCK_SCALES = (1.0, 1.05, 1.2, 1.5, 2.0, 4.0, 8.0)
LOCK_HOPS = 400
LOCK_TOL = 1e-4  # m: a hop within 0.1 mm of the apex


def lock_table(e: float, apex: float, extra: tuple[float, ...] = ()) -> None:
    """Open loop: the triangle of period T(apex) at a multiple of the bound, the ball started 1 mm off."""
    sys.path.insert(0, str(ROOT / "tests" / "control"))
    from test_heave_bounds import simulate_bounce  # the tests' exact impact simulation

    bound = steady_bounce_min_accel(e)
    print(f"\n## Open loop: the least-acceleration profile and its margin (e = {e:.3f}, apex {apex * 1000:g} mm, "
          f"{LOCK_HOPS} hops, ball started 1 mm above / below)\n")
    print(f"Bound {bound:.3f} m/s^2; the linearised hop map is stable only with the plate decelerating at "
          f"impact by less than g = {G} m/s^2 (its determinant is e, its trace 1 + e + 2 (1 + e) a / g).\n")
    print("| slope / bound | slope m/s^2 | started 1 mm above | started 1 mm below |")
    print("|---|---|---|---|")
    for scale in sorted(LOCK_SCALES + tuple(round(s, 2) for s in extra)):
        cells = []
        for start in (apex + 0.001, apex - 0.001):
            apexes, _ = simulate_bounce(e, apex, scale * bound, LOCK_HOPS, start_apex=start)
            off = np.abs(apexes - apex) > LOCK_TOL
            if len(apexes) < LOCK_HOPS or apexes[-1] < 0.001:
                cells.append(f"lost (at rest after {len(apexes)} hops)")
            elif not off[-1]:
                settled = int(np.flatnonzero(off)[-1]) + 1 if off.any() else 0
                cells.append(f"locks: within 0.1 mm from hop {settled}")
            else:
                cells.append(f"another orbit: apex {apexes[-1] * 1000:.1f} mm")
        print(f"| {scale:g} | {scale * bound:.2f} | {cells[0]} | {cells[1]} |")


def full_acceleration_triangle(limits, e: float, apex: float) -> float:
    """The bounce profile's triangle at its full step acceleration, as alternating per-frame targets."""
    rig, lim = limits["bounce"]
    st = rig.stepper
    steps_per_rad = st.steps_per_deg * 180 / math.pi
    period = hop_period(apex)
    stroke = round(st.max_accel_steps_s2 * period ** 2 / 16)
    tau = 2 * math.sqrt(stroke / st.max_accel_steps_s2)
    peak = st.max_accel_steps_s2 * tau / 2
    home_slope = heave_slope(FastKinematics(Kinematics(rig)), rig.geometry.home_height)
    accel = st.max_accel_steps_s2 / steps_per_rad * home_slope
    print(f"\n## The bounce profile's triangle as per-frame targets (apex {apex * 1000:g} mm, at home)\n")
    print(f"- alternate targets {stroke} steps apart ({stroke / steps_per_rad * home_slope * 1000:.2f} mm of heave), "
          f"each a rest-to-rest move of {tau * 1000:.1f} ms (the hop period {period * 1000:.1f} ms is two)")
    print(f"- peak speed {peak:.0f} steps/s ({peak / st.max_speed_steps_s:.2f} of the speed limit), "
          f"{peak / steps_per_rad * home_slope:.3f} m/s of heave at the impact; slope {accel:.2f} m/s^2 = "
          f"{accel / steady_bounce_min_accel(e):.2f} x the bound at e = {e:.3f}")
    print(f"- the next target may be sent anywhere in the braking quarter ({tau / 2 * 1000:.1f} ms = "
          f"{tau / 2 / rig.camera.frame_period:.1f} frames at {rig.camera.fps:g} fps) without changing the motion")
    return accel / steady_bounce_min_accel(e)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--apex-mm", type=float, default=30.0, help="steady bounce apex above the plate")
    ap.add_argument("--launch-mm", type=float, default=40.0, help="apex of a launch from rest / of the caught ball")
    args = ap.parse_args(argv)
    try:
        impact_speed(args.apex_mm / 1000)
        impact_speed(args.launch_mm / 1000)
    except BallplateError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    limits = rig_table(args.apex_mm / 1000, args.launch_mm / 1000)
    drive_train(limits)
    profile_scale = full_acceleration_triangle(limits, PING_PONG_RESTITUTION, args.apex_mm / 1000)
    lock_table(PING_PONG_RESTITUTION, args.apex_mm / 1000, extra=(profile_scale,))
    return 0


if __name__ == "__main__":
    sys.exit(main())
