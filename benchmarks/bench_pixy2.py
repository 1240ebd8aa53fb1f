"""Pixy2 feed figures: codec throughput, and frame rate / latency over a UART-paced link.

The link figures use the protocol stand-in (tests/pixy2_standin.py) on a
pseudo-terminal with real pyserial; the stand-in delays every request and reply
by its UART time (10 bits per byte) and produces camera frames at 60 fps, so
the numbers show what the serial link, not this machine, allows.

    python benchmarks/bench_pixy2.py [--seconds 1.0]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))

from pixy2_standin import Pixy2Standin  # noqa: E402

from ballplate.core.types import Block  # noqa: E402
from ballplate.sources import pixy2_protocol  # noqa: E402
from ballplate.sources.pixy2_serial import Pixy2Serial  # noqa: E402


def bench_codec(seconds: float) -> None:
    for nblocks in (1, 18):
        blocks = [Block(1, 10 + i, 20 + i, 12, 12, 0, i, 5) for i in range(nblocks)]
        reply = pixy2_protocol.encode_blocks_response(blocks)
        stream = reply * 2000
        d = pixy2_protocol.PacketDecoder()
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for pkt in d.feed(stream):
                pixy2_protocol.parse_blocks(pkt)
            n += 2000
        dt = time.perf_counter() - t0
        print(f"codec decode+parse, {nblocks:2d} blocks/reply: {n / dt:10.0f} replies/s "
              f"({n * len(reply) / dt / 1e6:.1f} MB/s)")
        garbage = bytes(range(256)).replace(b"\xaf", b"") * 40
        t0, n = time.perf_counter(), 0
        while time.perf_counter() - t0 < seconds / 2:
            d.feed(garbage)
            n += len(garbage)
        print(f"codec skipping garbage: {n / (time.perf_counter() - t0) / 1e6:.1f} MB/s") if nblocks == 1 else None


def bench_link(baud: int | None, nblocks: int, seconds: float, camera_fps: float | None = 60.0) -> None:
    frame = [Block(1, 40 + 30 * i, 50, 10 + i, 10 + i) for i in range(nblocks)]
    with Pixy2Standin([frame], camera_fps=camera_fps, baud=baud) as s, \
            Pixy2Serial(s.port, baud or 19200, reply_timeout_s=0.2) as cam:
        cam.get_blocks()
        per_req, ages, n, t0 = [], [], 0, time.monotonic()
        while time.monotonic() - t0 < seconds:
            r0 = cam.stats.requests
            a = time.monotonic()
            cam.get_blocks()
            b = time.monotonic()
            per_req.append((b - a) / max(1, cam.stats.requests - r0))
            ages.append(b - s.frame_times[-1])
            n += 1
        dt = time.monotonic() - t0
        st = cam.stats_dict()
    reply = 6 + 14 * nblocks
    wire = (6 + reply) * 10 / baud if baud else 0.0
    per_req.sort()
    ages.sort()
    label = f"{baud} baud" if baud else "unpaced pty"
    cam_label = f"camera {camera_fps:g} fps" if camera_fps else "camera unlimited"
    print(f"link {label:>12}, {cam_label:>16}, {nblocks:2d} blocks: {n / dt:7.1f} frames/s, "
          f"wire time of a getBlocks {wire * 1e3:5.2f} ms, median per request {per_req[len(per_req) // 2] * 1e3:5.2f} ms, "
          f"frame age at the host median {ages[len(ages) // 2] * 1e3:5.1f} ms / max {ages[-1] * 1e3:5.1f} ms, "
          f"busy retries/frame {st['busy_retries'] / n:4.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    a = ap.parse_args()
    bench_codec(a.seconds / 2)
    bench_link(None, 1, a.seconds, camera_fps=None)
    for baud in (19200, 115200):
        for nblocks in (1, 5):
            bench_link(baud, nblocks, a.seconds)


if __name__ == "__main__":
    main()
