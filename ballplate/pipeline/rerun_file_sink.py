"""``--save``: the run's frames go to a writer process that makes the ``.rrd`` file, so this process never imports Rerun.

The loop's side is the same as the in-process sink's (:class:`RerunFrameSink`:
a row a frame, a batch twice a second, a bounded queue whose overflow is dropped
and counted); the sender thread here only pickles each batch onto the writer's
standard input (:mod:`ballplate.pipeline.rerun_writer`). A writer that falls
behind fills the pipe, the sender waits on the pipe, and the queue's overflow is
dropped: the loop never waits. The writer writes a temporary beside the file,
renamed when it has finished; a writer that died or did not finish in
``finish_timeout_s`` is one line of error and no file.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable

from ballplate.core.config import RigConfig
from ballplate.core.errors import BallplateError
from ballplate.core.files import atomic_path
from ballplate.pipeline.records import RunResult
from ballplate.pipeline.rerun_frames import RerunFrameSink, metrics_text
from ballplate.pipeline.rerun_writer import write_message

FINISH_TIMEOUT_S = 60.0  # how long the writer may take, after the run, to log its backlog and close the file
PIPE_BYTES = 1 << 20  # the writer's pipe (Linux): a second of batches while the writer still imports Rerun


def writer_command(path: str) -> list[str]:
    """The writer process's command line (this interpreter, this package)."""
    return [sys.executable, "-m", "ballplate.pipeline.rerun_writer", path]


def _package_env() -> dict[str, str]:
    """The environment with this package importable, wherever the run's process found it."""
    import ballplate

    root = str(Path(ballplate.__file__).resolve().parent.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    return env


class RecordingWriterError(BallplateError):
    """The writer process of ``--save`` died or did not finish its file."""


class RerunFileSink(RerunFrameSink):
    """Records a run to ``path`` (``.rrd``) through a writer process of its own.

    The writer starts here, before the run, so its import of the Rerun SDK
    overlaps the run's own start. ``pace_s`` as for :class:`BatchSender`. ``command`` replaces the writer's command line
    (given the temporary file's name), for tests of a writer that fails.
    """

    def __init__(self, rig: RigConfig, path: str | Path, flush_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic, queue_batches: int = 8,
                 finish_timeout_s: float = FINISH_TIMEOUT_S, command: Callable[[str], list[str]] = writer_command,
                 pace_s: float | None = 0.004):
        super().__init__(rig, flush_s=flush_s, clock=clock, queue_batches=queue_batches, pace_s=pace_s)
        self.path = Path(path)
        self.finish_timeout_s = float(finish_timeout_s)
        self._output = contextlib.ExitStack()
        tmp = self._output.enter_context(atomic_path(self.path, suffix=".rrd"))
        self._errors = tempfile.TemporaryFile()
        self._timed_out = False
        try:
            # its own session: a Ctrl-C at the terminal reaches the run, which ends the file, not the writer
            self.child = subprocess.Popen(command(tmp), stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                          stderr=self._errors, start_new_session=True, env=_package_env())
        except OSError as exc:
            self.sender.close()
            self._errors.close()
            self._remove(f"cannot start the recording writer: {exc.strerror or exc}")
        self._widen_pipe()
        with contextlib.suppress(OSError):  # a writer that died at once: end() reports why
            self._write("open", {"rig": rig, "application_id": "ballplate"})

    def _widen_pipe(self) -> None:
        """A wider pipe where the system allows it (Linux); elsewhere the default one."""
        try:
            import fcntl
        except ImportError:
            return
        if hasattr(fcntl, "F_SETPIPE_SZ"):
            with contextlib.suppress(OSError):
                fcntl.fcntl(self.child.stdin.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)

    def _write(self, kind: str, payload) -> None:
        """One message onto the pipe; the writes never overlap, so they take no lock.

        ``open`` is written at construction, before any frame; :meth:`Pipeline.run` calls
        every sink's ``start`` before its first frame, so ``start`` precedes every batch; batches
        are written on the sender thread alone; and ``end`` comes after :meth:`BatchSender.close`
        has joined that thread.
        """
        write_message(self.child.stdin, kind, payload)

    def start(self, meta: dict) -> None:
        try:
            self._write("start", meta)
        except OSError:
            pass  # the writer is gone: end() reports why

    def _send_batch(self, batch) -> None:
        """On the sender thread: the batch onto the writer's pipe (waits while the writer is behind), within
        ``pace_s`` of the loop's last frame, so the writer's work on it starts while the loop waits for its next."""
        self.sender.pause()
        self._write("batch", batch)

    def end(self, result: RunResult) -> None:
        """Send the rest and wait for the writer to finish the file (killed after ``finish_timeout_s``)."""
        timer = threading.Timer(self.finish_timeout_s, self._kill, kwargs={"timed_out": True})
        timer.start()
        try:
            failure = self._hand_over(result)
            code = self.child.wait()
        except BaseException:  # interrupted while the writer finished: no file rather than a partial one
            self._kill()
            self.child.wait()
            self._output.__exit__(*sys.exc_info())
            raise
        finally:
            timer.cancel()
            errors = self._read_errors()
        if failure is not None or code != 0:
            self._remove(failure or self._why(code, errors))
        self._output.close()  # the file whole: renamed to its name

    def _hand_over(self, result: RunResult) -> str | None:
        """The last batch and the end message onto the pipe, which is then closed; why not, if it failed."""
        try:
            self._send_rest(result)
            self._write("end", metrics_text(result))
        except OSError:
            pass  # a broken pipe: the writer died, and its exit status says why
        except Exception as exc:  # noqa: BLE001 - reported as the one line of a failed recording
            self._kill()
            return f"cannot hand the run to the recording writer: {exc}"
        finally:
            with contextlib.suppress(OSError):
                self.child.stdin.close()
        return None

    def _kill(self, timed_out: bool = False) -> None:
        self._timed_out = self._timed_out or timed_out
        with contextlib.suppress(OSError):
            self.child.kill()

    def _why(self, code: int, errors: str) -> str:
        """Why the writer exited ``code``: the timeout, or the last line it wrote on standard error (``errors``)."""
        if self._timed_out:
            return f"the recording writer did not finish within {self.finish_timeout_s:g} s"
        lines = errors.strip().splitlines()
        return f"the recording writer failed (exit {code})" + (f": {lines[-1]}" if lines else "")

    def _read_errors(self) -> str:
        """What the writer wrote on standard error (its file closed)."""
        with self._errors:
            self._errors.seek(0)
            return self._errors.read().decode(errors="replace")

    def _remove(self, why: str) -> None:
        """No file: the temporary removed; raises ``why`` as a one-line error."""
        error = RecordingWriterError(f"--save {self.path}: {why}")
        self._output.__exit__(RecordingWriterError, error, None)
        raise error

    def abort(self) -> None:
        """The run never began: the writer stopped, no file."""
        with contextlib.suppress(Exception):
            self.sender.close()
        self._kill()
        self.child.wait()
        self._errors.close()
        with contextlib.suppress(RecordingWriterError):
            self._remove("the run did not start")
