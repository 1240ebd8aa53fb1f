"""What a Rerun recording costs a simulated balance run: the column sink against the per-frame sink it replaced.

Runs the same simulated run (``balance --sim``'s ``run_sim``, the file flushed and closed)
four ways, in turn, ``--repeats`` times:

* ``none``:   no recording;
* ``before``: the per-frame ``rr.log`` sink behind a ``ThreadedSink``, loaded from git
  (``--baseline``, default the commit before the column sink) -- it lives only here;
* ``after``:  the column sink in this process, :class:`ballplate.pipeline.rerun_sink.RerunSink`
  (its own sender thread: what a viewer or ``--stdout`` is fed by);
* ``writer``: the column sink through a writer process, as ``--save`` wires it
  (:class:`ballplate.pipeline.rerun_file_sink.RerunFileSink`; the writer's CPU counted in).

It prints, as ratios taken pair by pair (a shared machine: ratios, not seconds), each
recorded run's speed relative to the run without recording (target >= 0.8x), and
``after`` against ``before``; then the recordings' contents compared entity by entity,
frame by frame (``after`` and ``writer`` must hold the values ``before`` holds).

With ``--processes N`` it times what a user waits for instead: ``ballplate balance --sim``
with ``--save`` and without as whole processes (start to exit, every thread and child),
N pairs in turn (``--camera``: the simulated camera they run on), how many camera images the
last recording holds, and beside them the Rerun SDK's own import (``import numpy, rerun``
against ``import numpy``), which the writer process of every recorded run pays once.

    python benchmarks/bench_rerun.py --controller lqr-rg --duration 60 --repeats 3
    python benchmarks/bench_rerun.py --controller lqr-rg --duration 60 --processes 6
    python benchmarks/bench_rerun.py --camera opencv --duration 3 --processes 4
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ballplate.core.config import load_rig  # noqa: E402
from ballplate.evaluation.simulate import run_sim  # noqa: E402
from ballplate.pipeline.rerun_file_sink import RerunFileSink  # noqa: E402
from ballplate.pipeline.rerun_sink import RerunSink  # noqa: E402
from ballplate.pipeline.sinks import Sink, ThreadedSink  # noqa: E402

BASELINE = "d12daa1"  # main before the column sink: one rr.log call per entity per frame


def baseline_sink(rev: str):
    """The per-frame RerunSink as it was at ``rev`` (read from git, run as a module of its own)."""
    source = subprocess.run(["git", "show", f"{rev}:ballplate/pipeline/rerun_sink.py"], cwd=ROOT,
                            capture_output=True, text=True, check=True).stdout
    module = types.ModuleType("rerun_sink_baseline")
    exec(compile(source, f"{rev}:rerun_sink.py", "exec"), module.__dict__)  # noqa: S102 - our own history
    return module.RerunSink


def _cpu_seconds() -> float:
    """CPU seconds of this process (every thread) and of the child processes it has waited for."""
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _sinks(rig, kind: str, sink_class, path: Path):
    """The sinks of one kind of run, and the in-process recording stream to close after it (or None)."""
    import rerun as rr

    if kind == "none":
        return [], None
    if kind == "writer":
        return [RerunFileSink(rig, path)], None
    rec = rr.RecordingStream("ballplate-bench", recording_id=f"bench-{path.stem}")
    rec.save(str(path))
    sink = sink_class(rig, rec)
    return [ThreadedSink(sink) if kind == "before" else sink], rec


def timed_run(rig, args, kind: str, sink_class, path: Path) -> tuple[float, float, object]:
    """Wall and CPU seconds (the whole process: every thread, the SDK's own and the writer process included)
    of one run, the recording (if any) flushed and closed; and the run's result."""
    t0, c0 = time.perf_counter(), _cpu_seconds()
    sinks, rec = _sinks(rig, kind, sink_class, path)
    res = run_sim(rig, args.controller, duration=args.duration, start_xy=(0.07, -0.04), seed=args.seed,
                  sinks=sinks, camera=args.camera)
    if rec is not None:
        rec.flush()
        rec.disconnect()
    return time.perf_counter() - t0, _cpu_seconds() - c0, res


def paced_lateness(rig, sink_factory, records, rate_hz: float, path: Path) -> np.ndarray:
    """A live loop's view: frames handed to the sink at ``rate_hz`` of real time; how late each tick ran (s).

    A logger that holds the interpreter (or the loop) shows here as ticks that start late.
    """
    import rerun as rr

    rec = rr.RecordingStream("ballplate-bench", recording_id=f"paced-{path.stem}")
    rec.save(str(path))
    sink = sink_factory(rig, rec)
    sink.start({})
    late = np.empty(len(records))
    period, t0 = 1.0 / rate_hz, time.perf_counter()
    for k, record in enumerate(records):
        due = t0 + k * period
        while (now := time.perf_counter()) < due:
            time.sleep(min(0.002, due - now))
        late[k] = now - due
        sink.frame(record, None)
    sink.end(types.SimpleNamespace(metrics={}, message=None, counters={}))
    rec.flush()
    rec.disconnect()
    return late


def whole_process(argv: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds (user + system, the process and what it waited for) of one command, start to exit."""
    import os

    t0 = time.perf_counter()
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - t0
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise SystemExit(f"bench_rerun: {' '.join(argv)} exited {child.returncode}")
    return wall, usage.ru_utime + usage.ru_stime


def paired_processes(a: list[str], b: list[str], pairs: int) -> dict[str, list[float]]:
    """Each command's wall and CPU seconds, ``pairs`` times in turn (a b a b ...) after one warm-up of each."""
    whole_process(a), whole_process(b)
    out: dict[str, list[float]] = {"a_wall": [], "a_cpu": [], "b_wall": [], "b_cpu": []}
    for _ in range(pairs):
        for key, argv in (("a", a), ("b", b)):
            wall, cpu_s = whole_process(argv)
            out[f"{key}_wall"].append(wall)
            out[f"{key}_cpu"].append(cpu_s)
    return out


def print_processes(args) -> None:
    """``balance --sim`` with ``--save`` against without as whole processes, and the SDK's import alone."""
    def spread(values) -> str:
        return f"{statistics.median(values):.2f} [{min(values):.2f}-{max(values):.2f}]"

    with tempfile.TemporaryDirectory() as tmp:
        run = [sys.executable, "-m", "ballplate", "balance", "--sim", "--controller", args.controller,
               "--duration", f"{args.duration:g}", "--sim-camera", args.camera]
        t = paired_processes(run + ["--save", str(Path(tmp) / "run.rrd")], run, args.processes)
        images, frames = recording_images(Path(tmp) / "run.rrd")
    imp = paired_processes([sys.executable, "-c", "import numpy, rerun"], [sys.executable, "-c", "import numpy"],
                           args.processes)
    pairs = range(args.processes)
    print(f"balance --sim --sim-camera {args.camera} --controller {args.controller} --duration {args.duration:g}, "
          f"whole processes, {args.processes} pairs in turn (median [min-max])")
    print(f"  the last --save recording: {images} camera images over its {frames} frames")
    print(f"  --save speed vs without: {spread([t['b_wall'][k] / t['a_wall'][k] for k in pairs])}x wall, "
          f"{spread([t['b_cpu'][k] / t['a_cpu'][k] for k in pairs])}x cpu; real time "
          f"{spread([args.duration / w for w in t['a_wall']])}x with, "
          f"{spread([args.duration / w for w in t['b_wall']])}x without")
    print(f"  cpu s: with {spread(t['a_cpu'])}, without {spread(t['b_cpu'])}; the SDK's import alone "
          f"{spread([imp['a_cpu'][k] - imp['b_cpu'][k] for k in pairs])} cpu s, "
          f"{spread([imp['a_wall'][k] - imp['b_wall'][k] for k in pairs])} wall s")


def recording_images(path: Path) -> tuple[int, int]:
    """How many ``camera/image`` rows a recording holds, and over how many frames (any entity's)."""
    from rerun.chunk import RrdReader

    images, frames = 0, set()
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        if chunk.is_static or "frame" not in batch.schema.names:
            continue
        column = batch.column("frame").to_pylist()
        frames.update(f for f in column if f is not None)
        if str(chunk.entity_path).strip("/") == "camera/image":
            images += sum(f is not None for f in column)
    return images, len(frames)


def read_rows(path: Path) -> dict[str, dict[int, dict[str, list]]]:
    """entity -> frame -> component -> value, for every temporal row of a recording."""
    from rerun.chunk import RrdReader

    out: dict[str, dict[int, dict[str, list]]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        if "frame" not in batch.schema.names or not names:
            continue
        entity = chunk.entity_path
        frames = batch.column("frame").to_pylist()
        cols = {n: batch.column(n).to_pylist() for n in names}
        rows = out.setdefault(str(entity), {})
        for k, f in enumerate(frames):
            row = rows.setdefault(int(f), {})
            for n, col in cols.items():
                if col[k] is not None:
                    row[n] = col[k]
    return out


def _flat(value) -> np.ndarray | None:
    try:
        return np.asarray(value, float).ravel()
    except (TypeError, ValueError):
        return None


def compare(before: Path, after: Path, tol: float = 1e-9, only_before: bool = False) -> list[str]:
    """Differences between two recordings' temporal rows (none: the same entities, frames and values);
    ``only_before``: on ``before``'s entities alone (a sink from before some entities were added)."""
    a, b = read_rows(before), read_rows(after)
    diffs = []
    for entity in sorted(set(a) if only_before else set(a) | set(b)):
        if entity not in a or entity not in b:
            diffs.append(f"{entity}: only in {'before' if entity in a else 'after'}")
            continue
        if sorted(a[entity]) != sorted(b[entity]):
            diffs.append(f"{entity}: frames differ ({len(a[entity])} before, {len(b[entity])} after)")
            continue
        for frame, row in a[entity].items():
            other = b[entity][frame]
            for comp in sorted(set(row) | set(other)):
                x, y = row.get(comp), other.get(comp)
                fx, fy = _flat(x), _flat(y)
                same = (x == y) if fx is None or fy is None else (
                    fx.shape == fy.shape and bool(np.all(np.abs(fx - fy) <= tol * np.maximum(1.0, np.abs(fx)))))
                if not same:
                    diffs.append(f"{entity} frame {frame} {comp}: {str(x)[:80]} before, {str(y)[:80]} after")
                    break
    return diffs


def _time_kinds(rig, args, kinds, tmp: Path):
    """Each kind's wall and CPU seconds, ``args.repeats`` times, each kind first in turn; the last run's result."""
    times: dict[str, list[float]] = {k: [] for k, _ in kinds}
    cpu: dict[str, list[float]] = {k: [] for k, _ in kinds}
    warm = argparse.Namespace(**{**vars(args), "duration": 0.5})  # imports and the controller's design
    for kind, cls in kinds:
        timed_run(rig, warm, kind, cls, tmp / f"warm-{kind}.rrd")
    res = None
    for rep in range(args.repeats):
        shift = rep % len(kinds)
        for kind, cls in kinds[shift:] + kinds[:shift]:  # each kind first in turn: no order bias
            seconds, cpu_s, res = timed_run(rig, args, kind, cls, tmp / f"{kind}.rrd")
            times[kind].append(seconds)
            cpu[kind].append(cpu_s)
    return times, cpu, res


def _print_speeds(args, times, cpu, frames: int) -> None:
    print(f"{args.controller}, {args.duration:g} s simulated, {frames} frames, {args.repeats} repeats "
          "(ratios pair by pair, median [min-max]; cpu: the process's CPU seconds, every thread and the writer)")
    for kind in ("before", "after", "writer"):
        speed = [n / s for n, s in zip(times["none"], times[kind])]
        real = [args.duration / s for s in times[kind]]
        cost = [n / s for n, s in zip(cpu["none"], cpu[kind])]
        print(f"  {kind:6s} speed vs without: {statistics.median(speed):.2f}x "
              f"[{min(speed):.2f}-{max(speed):.2f}] wall, {statistics.median(cost):.2f}x "
              f"[{min(cost):.2f}-{max(cost):.2f}] cpu   {statistics.median(real):.1f}x real time")
    gain = [b / a for a, b in zip(times["after"], times["before"])]
    gain_cpu = [b / a for a, b in zip(cpu["after"], cpu["before"])]
    print(f"  after vs before: {statistics.median(gain):.1f}x faster [{min(gain):.1f}-{max(gain):.1f}] wall, "
          f"{statistics.median(gain_cpu):.1f}x [{min(gain_cpu):.1f}-{max(gain_cpu):.1f}] cpu")
    print(f"  without recording: {statistics.median([args.duration / s for s in times['none']]):.1f}x real time")


def _print_same_values(tmp: Path) -> bool:
    """``after`` against ``before`` on ``before``'s entities, ``writer`` against ``after`` on all; False if they differ."""
    for a, b, only_before in (("before", "after", True), ("after", "writer", False)):
        diffs = compare(tmp / f"{a}.rrd", tmp / f"{b}.rrd", only_before=only_before)
        if diffs:
            print(f"  {b} recording DIFFERS from {a} ({len(diffs)} entities/rows):")
            for line in diffs[:20]:
                print("    " + line)
            return False
    print(f"  recordings hold the same values, every frame: after as before on its "
          f"{len(read_rows(tmp / 'before.rrd'))} per-frame entities, writer as after on all "
          f"{len(read_rows(tmp / 'after.rrd'))}")
    return True


def _print_paced(rig, args, old, res, tmp: Path) -> None:
    rate = len(res.records) / args.duration
    records = [r for r in res.records if r.t_cmd < args.paced]
    print(f"  paced at {rate:.0f} Hz for {args.paced:g} s (a live loop): tick lateness p50 / p99 / max, ms")
    factories = (("none", lambda rig, rec: Sink()),
                 ("before", lambda rig, rec: ThreadedSink(old(rig, rec))), ("after", RerunSink))
    for kind, factory in factories:
        late = paced_lateness(rig, factory, records, rate, tmp / f"paced-{kind}.rrd") * 1e3
        print(f"    {kind:6s} {np.percentile(late, 50):6.2f} {np.percentile(late, 99):6.2f} {late.max():6.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--controller", default="lqr-rg")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds a run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--camera", default="pixy2", help="the simulated camera (opencv: the loop runs on images)")
    ap.add_argument("--paced", type=float, default=0.0, metavar="S",
                    help="also hand S seconds of frames to each sink at the run's frame rate in real time "
                         "(a live loop) and print how late the ticks ran")
    ap.add_argument("--baseline", default=BASELINE, help="git revision of the per-frame sink")
    ap.add_argument("--processes", type=int, default=0, metavar="N",
                    help="time N pairs of whole `balance --sim` processes with --save and without instead")
    args = ap.parse_args(argv)
    if args.processes:
        print_processes(args)
        return 0
    rig = load_rig()
    old = baseline_sink(args.baseline)
    kinds = (("none", None), ("before", old), ("after", RerunSink), ("writer", None))
    with tempfile.TemporaryDirectory() as tmp:
        times, cpu, res = _time_kinds(rig, args, kinds, Path(tmp))
        _print_speeds(args, times, cpu, len(res.records))
        if not _print_same_values(Path(tmp)):
            return 1
        if args.paced > 0:
            _print_paced(rig, args, old, res, Path(tmp))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
