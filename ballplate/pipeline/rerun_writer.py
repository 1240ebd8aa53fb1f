"""The writer process of ``--save``: reads a run's batches from standard input and writes the ``.rrd`` file.

The run's own process never imports the Rerun SDK on the ``--save`` path (what
its import costs a run: ``python benchmarks/bench_rerun.py --processes 6``): this
process imports it while the run starts, and its import and encoding overlap the
run on the other core. The stream is length-prefixed messages (:func:`write_message`),
each a pickled ``(kind, payload)`` of plain Python and numpy:

* ``("open", {"rig": RigConfig, "application_id": str})``: first, once;
* ``("start", meta)``: the run's metadata (the static geometry is logged then);
* ``("batch", (FrameTable, camera rows))``: a batch of frames;
* ``("end", metrics markdown)``: the run is over; the file is flushed and the process exits 0.

Standard input closing before ``end`` (the run's process died) is an error: exit
1, and the caller removes the partial file. Errors are one line on standard
error. Run as ``python -m ballplate.pipeline.rerun_writer FILE.rrd``.
"""

from __future__ import annotations

import os
import pickle
import struct
import sys
from pathlib import Path
from typing import BinaryIO

HEADER = struct.Struct("<Q")  # each message's length in bytes


class WriterStreamError(Exception):
    """The stream of messages ended or broke before ``end``."""


def write_message(stream: BinaryIO, kind: str, payload) -> int:
    """Write one message; returns its length in bytes."""
    data = pickle.dumps((kind, payload), protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()
    return len(data)


def _read_exactly(stream: BinaryIO, n: int) -> bytes:
    parts, left = [], n
    while left:
        part = stream.read(left)
        if not part:
            raise WriterStreamError(f"the stream ended {left} bytes short of a message")
        parts.append(part)
        left -= len(part)
    return b"".join(parts)


def read_message(stream: BinaryIO) -> tuple[str, object] | None:
    """The next message; None at a clean end of the stream (between messages)."""
    head = stream.read(HEADER.size)
    if not head:
        return None
    if len(head) < HEADER.size:
        head += _read_exactly(stream, HEADER.size - len(head))
    (length,) = HEADER.unpack(head)
    return pickle.loads(_read_exactly(stream, length))


def write_recording(path: str, stream: BinaryIO) -> None:
    """Log the messages of ``stream`` to a recording saved at ``path``."""
    first = read_message(stream)
    if first is None or first[0] != "open":
        raise WriterStreamError("the stream did not begin with 'open'")
    import rerun as rr

    from ballplate.pipeline.rerun_sink import RerunLogger, balance_blueprint

    rr.set_strict_mode(True)  # as the in-process stream's rr.init(strict=True): bad data raises, never a warning
    options = first[1]
    rec = rr.RecordingStream(options["application_id"])
    rec.save(path, default_blueprint=balance_blueprint())
    logger = RerunLogger(options["rig"], rr, rec)
    while (message := read_message(stream)) is not None:
        kind, payload = message
        if kind == "start":
            logger.start(payload)
        elif kind == "batch":
            logger.send_batch(payload)
        elif kind == "end":
            logger.finish(payload)
            rec.flush()
            rec.disconnect()
            return
        else:
            raise WriterStreamError(f"unknown message {kind!r}")
    raise WriterStreamError("the run's process closed the stream before the run ended")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: python -m ballplate.pipeline.rerun_writer FILE.rrd", file=sys.stderr)
        return 2
    try:
        write_recording(argv[0], sys.stdin.buffer)
    except Exception as exc:  # noqa: BLE001 - one line for the run's process to report
        Path(argv[0]).unlink(missing_ok=True)  # nothing half-written, even when the run's process is gone
        print(f"{type(exc).__name__}: {exc}".replace("\n", " "), file=sys.stderr)
        return 1
    return 0


def _exit_now(code: int) -> None:
    """Leave without the interpreter's teardown of the SDK (which the run's process would wait for):
    the file is whole once the stream is disconnected (its footer written), and nothing else is open."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    _exit_now(main())
