"""Benchmark of the frame check on a noisy line: false accepts of CRC-32 (ours) against CRC-16.

    python benchmarks/bench_frame_check.py [--frames 100000000] [--rates 0.01,0.05] [--seed 1]

Builds ``firmware/build/host/fuzz_bench`` (the firmware's own COBS + CRC-32 receiver,
``make -C firmware fuzz-bench``) and runs FRAMES host frames through a line that
replaces each byte with a random one at the given rate and drops or doubles one at a
tenth of it (delimiters included: corruption spans frames). A false accept is a frame
the firmware would act on (known id, right length, check passed) that was never sent.
The same stream framed with protocol v1's CRC-16/CCITT-FALSE is run for comparison.
Prints one Markdown table row per rate and check.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

FW = Path(__file__).resolve().parents[1] / "firmware"
LINE = re.compile(r"(crc\d+): (\d+) frames, (\d+) damaged \(([\d.]+) %\), (\d+) delivered, (\d+) false accepts, "
                  r"([\d.]+) s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000_000)
    ap.add_argument("--rates", default="0.01,0.05", help="byte corruption rates, comma separated")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--check", choices=("both", "crc32", "crc16"), default="both")
    args = ap.parse_args(argv)
    subprocess.run(["make", "-s", "-C", str(FW), "fuzz-bench"], check=True)
    exe = FW / "build" / "host" / "fuzz_bench"
    print("| check | byte corruption | frames | damaged | false accepts | seconds |")
    print("|---|---|---|---|---|---|")
    for rate in (float(r) for r in args.rates.split(",")):
        proc = subprocess.Popen([str(exe), str(args.frames), str(rate), str(args.seed), args.check],
                                stdout=subprocess.PIPE, text=True)
        for line in proc.stdout:
            m = LINE.match(line.strip())
            if not m:
                print(line.strip(), file=sys.stderr)
                continue
            name, frames, damaged, share, _, false_acc, secs = m.groups()
            print(f"| {name.upper().replace('CRC', 'CRC-')} | {rate * 100:g} % (+{rate * 10:g} % dropped, "
                  f"{rate * 10:g} % doubled) | {int(frames):,} | {share} % | {false_acc} | {secs} |", flush=True)
        if proc.wait() != 0:
            return proc.returncode
    return 0


if __name__ == "__main__":
    sys.exit(main())
