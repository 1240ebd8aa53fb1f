"""Benchmark of the firmware link: host loop latency, telemetry rates and line use, AVR step ISR.

    python benchmarks/bench_link.py [--seconds 8] [--avr]

1. Against the virtual rig (the firmware's own core behind a pty, bytes leaving at
   115200 baud): for each forwarded Pixy2 frame, the time from the reader thread
   receiving the BLOCKS frame to the SET_TARGETS command written to the port, with
   the inverse kinematics of a tilt in between (median, p99, against the 16.7 ms frame).
2. Status and block rates the host receives, and the bytes per second on the line
   from the firmware against the 11 520 bytes/s of 115200 baud 8N1.
3. With --avr: the AVR image in simavr with three motors at 6000 steps/s each; the
   step ISR's cycles (profile pin, mean and max), its share of the 16 MHz CPU, the
   firmware's own worst ISR latency and main-loop time, and the step rates reached.
"""

from __future__ import annotations

import argparse
import math
import re
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from ballplate.core.config import load_rig
from ballplate.geometry.kinematics import Kinematics
from ballplate.link.envelope import Envelope
from ballplate.link.devices import FirmwareActuator, FirmwareBlockSource
from ballplate.link.link import FirmwareLink

FW = Path(__file__).resolve().parents[1] / "firmware"
LINE_BYTES_S = 115200 / 10


def pct(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))]


def bench_host(seconds: float) -> None:
    import sys
    import tempfile

    rig = load_rig()
    kin = Kinematics(rig)
    path = str(Path(tempfile.mkdtemp(prefix="bench-link-")) / "tty")
    # the virtual rig in its own process, as the board is: the host process measures itself
    vr = subprocess.Popen([sys.executable, "-m", "ballplate", "sim-rig", "--link", path,
                           "--start-x-mm", "50"], stdout=subprocess.PIPE, text=True)
    for line in vr.stdout:
        if line.startswith("pty "):
            break
    try:
        with FirmwareLink(path) as link:
            act = FirmwareActuator(link, rig).open()
            src = FirmwareBlockSource(link).open()
            for _ in range(10):  # warm up
                src.read()
                act.send(act.home_steps)
            lat = []
            s0 = dict(link.stats.as_dict())
            b0, t0 = link.stats.bytes_in, time.perf_counter()
            k = 0
            while time.perf_counter() - t0 < seconds:
                obs = src.read()
                tilt = math.radians(2.0) * math.sin(0.5 * k / 60)
                sol = kin.solve(rig.geometry.home_height, tilt, -0.5 * tilt)
                act.send(sol.steps)
                lat.append(time.perf_counter() - src.t_open - obs.received_t)
                k += 1
            dt = time.perf_counter() - t0
            s1 = link.stats.as_dict()
            bytes_s = (link.stats.bytes_in - b0) / dt
            act.shutdown()
    finally:
        vr.terminate()
        vr.wait(timeout=10)
    med, p99 = statistics.median(lat), pct(lat, 0.99)
    print(f"host loop latency, block received -> command written ({len(lat)} frames):")
    print(f"  median {med * 1e3:.3f} ms, p99 {p99 * 1e3:.3f} ms, max {max(lat) * 1e3:.3f} ms; "
          f"median = {med / (1 / 60) * 100:.2f} % of the 16.7 ms frame")
    status_hz = (s1["status_frames"] - s0["status_frames"]) / dt
    blocks_hz = (s1["block_frames"] - s0["block_frames"]) / dt
    print(f"telemetry: STATUS {status_hz:.1f} Hz, BLOCKS {blocks_hz:.1f} Hz, firmware -> host "
          f"{bytes_s:.0f} bytes/s = {bytes_s / LINE_BYTES_S * 100:.1f} % of 115200 baud "
          f"({LINE_BYTES_S - bytes_s:.0f} bytes/s to spare)")
    print(f"  round trip of acknowledged targets: median {s1['rtt_median_ms']:.2f} ms, "
          f"p99 {s1['rtt_p99_ms']:.2f} ms; host-side CRC errors {s1['crc_errors']}, "
          f"gaps {s1['telemetry_gaps']}")


def bench_avr() -> None:
    subprocess.run(["make", "-s", "-C", str(FW), "avr", "PROFILE=1", "simavr"], check=True,
                   capture_output=True)
    elf = FW / "build" / "avr-uno-profile" / "ballplate_fw.elf"
    path = "/tmp/ballplate-bench-avr"
    proc = subprocess.Popen([str(FW / "build/simavr/bp_simavr"), str(elf), "--link", path,
                             "--profile", "C0", "--profile", "C1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    for line in proc.stdout:
        if line.startswith("pty "):
            break
    hist = []
    try:
        with FirmwareLink(path, timeout=1.0, identify_timeout=20) as link:
            # the firmware's envelope keeps every target within 12 + 3 deg of tilt from home: swing
            # the plate between opposite 12 deg tilts so every motor runs up to its speed limit
            rig = load_rig()
            env = Envelope.from_rig(rig)
            kin = Kinematics(rig)
            home = list(env.nominal_home)
            link.request("SET_LIMITS", min_steps=list(env.low), max_steps=list(env.high),
                         max_speed_steps_s=6000, max_accel_steps_s2=30000, safe_speed_steps_s=1000,
                         max_tilt_cdeg=1200)
            link.request("SET_HOME", home_steps=home)
            link.request("ZERO", steps=home)
            link.request("ENABLE", on=1)
            swings = [[int(v) for v in kin.solve(rig.geometry.home_height, math.radians(r), math.radians(p)).steps]
                      for r, p in ((0, 12), (0, -12), (12, 0), (-12, 0))]
            end = time.monotonic() + 60
            while time.monotonic() < end:
                s = link.status
                k = int((s["t_us"] if s else 0) / 350_000) % len(swings)  # a new swing every 0.35 s of AVR time
                link.send_nowait("SET_TARGETS", steps=swings[k])
                time.sleep(0.02)
                s = link.status
                if s and (not hist or s["t_us"] != hist[-1]["t_us"]):
                    hist.append(dict(s))
                if s and s["t_us"] > 2_000_000:
                    break
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    prof = re.search(r"profile C0: (\d+) pulses, mean ([\d.]+) cycles, max (\d+) cycles, "
                     r"period ([\d.]+) cycles", err)
    sim = re.search(r"([\d.]+) s simulated in ([\d.]+) s wall", err)
    disasm = subprocess.run(["avr-objdump", "-d", str(elf)], capture_output=True, text=True).stdout
    isr = disasm.split("<__vector_11>:", 1)[1].split("reti", 1)[0]
    pushes = isr.count("\tpush\t")
    # outside the profile pin's pulse: response 4 + vector jmp 3 + pushes 2 each + SREG save
    # ~3 before; the pops 2 each + SREG restore ~2 + reti 4 after
    overhead = 4 + 3 + 2 * pushes + 3 + 2 * pushes + 2 + 4
    mean, mx, period = float(prof.group(2)), int(prof.group(3)), float(prof.group(4))
    poll = re.search(r"profile C1: (\d+) pulses, mean ([\d.]+) cycles, max (\d+) cycles, "
                     r"period ([\d.]+) cycles", err)
    t = np.array([h["t_us"] for h in hist]) * 1e-6
    pos = np.array([h["position"] for h in hist], float)
    # speed over windows of >= 0.1 s (a status's time and positions are read a few
    # hundred microseconds apart inside one poll, too coarse for 16 ms differences)
    rates = np.zeros(3)
    j = 0
    for i in range(len(t)):
        while j < len(t) and t[j] - t[i] < 0.1:
            j += 1
        if j < len(t):
            rates = np.maximum(rates, np.abs(pos[j] - pos[i]) / (t[j] - t[i]))
    print("AVR (ATmega328P, 16 MHz, simavr), the plate swung between opposite 12 deg tilts, motors up to 6000 steps/s:")
    print(f"  step ISR at {16e6 / period:.0f} Hz: {mean:.1f} cycles mean, {mx} max between the "
          f"profile-pin writes (+{overhead} cycles entry/exit from the disassembly, {pushes} pushes)")
    share = (mean + overhead) / period
    print(f"  = {share * 100:.1f} % of the CPU on average, worst tick {(mx + overhead) / period * 100:.1f} % "
          f"of its {period:.0f}-cycle budget")
    print(f"  firmware's own figures: worst timer-match-to-ISR-end {max(h['isr_cycles_max'] for h in hist)} "
          f"cycles, worst main loop {max(h['loop_us_max'] for h in hist)} us, median main loop max per "
          f"status {statistics.median(h['loop_us_max'] for h in hist):.0f} us")
    if poll:
        print(f"  main loop's fw.poll() (profile pin A1): {float(poll.group(2)):.0f} cycles mean, "
              f"{int(poll.group(3))} max = {int(poll.group(3)) / 16:.0f} us incl. interrupts; "
              f"loop period {float(poll.group(4)) / 16:.0f} us mean")
    print(f"  step rates reached (per axis, steps/s): {', '.join(f'{r:.0f}' for r in rates)}")
    if sim:
        print(f"  (simavr ran {float(sim.group(1)):.2f} s of AVR time in {float(sim.group(2)):.2f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--avr", action="store_true", help="also run the AVR image in simavr")
    args = ap.parse_args()
    bench_host(args.seconds)
    if args.avr:
        bench_avr()


if __name__ == "__main__":
    main()
