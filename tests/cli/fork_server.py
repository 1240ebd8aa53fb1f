"""A fork server for command-line tests: ``python -m ballplate ARGS`` without an interpreter start per case.

A case of the bad-input table costs about 0.35 CPU-s as its own process, nearly all of it the interpreter's
start and the imports. Here one server process starts once, imports the CLI and the libraries its commands
load, and forks one child per case. The child becomes what ``python -m ballplate ARGS`` would be: its own
working directory, environment, ``sys.argv`` and ``sys.path[0]``, stdin on ``/dev/null``, stdout and stderr on
the caller's pipes, the signal dispositions of a fresh interpreter (SIGINT raising KeyboardInterrupt), the
package's ``__main__.py`` run as ``__main__``, and the interpreter's own exit rules (``SystemExit`` codes, a
traceback and 1 for an uncaught exception, death by SIGINT for an uncaught KeyboardInterrupt, non-daemon
threads joined, atexit run, streams flushed). The exit code is the child's real exit status.

What a fork cannot give: a module imported in the server ran its import-time code once, there, and all
children share the server's hash seed. So the server refuses to start if an import writes to stdout or stderr
or starts a Python thread, and tests keep a few cases on a real ``python -m ballplate`` process.

The caller (``ForkServer``, in the test process) talks to the server over one SOCK_SEQPACKET socket: a request
is a JSON message with four file descriptors (a reply socket, stdin, stdout, stderr); the server answers on
the reply socket with the child's pid, then its wait status. A case past its timeout has its process group
killed and is reported as ``"timeout"``; a server that dies is reported on every case it had, never a hang.
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass

READY = b"fork server ready\n"
_MAX_MESSAGE = 1 << 20
_SERVER_START_TIMEOUT_S = 120.0
_KILL_GRACE_S = 10.0
# what a child would import anyway, imported once: the libraries the commands load on their way in, and the
# modules of the package that most cases of the bad-input table reach (counted from each child's sys.modules)
PRELOAD = ("numpy", "scipy.linalg", "cv2", "ballplate.calibration.rig_file", "ballplate.calibration.calibfile",
           "ballplate.control.estimator", "ballplate.control.registry", "ballplate.vision.locate",
           "ballplate.pipeline.loop", "ballplate.sources.open", "ballplate.app.track", "ballplate.app.calibrate",
           "ballplate.app.balance")


# ----------------------------------------------------------------------------- the child: become the case


def _fresh_signals() -> None:
    """The dispositions a new interpreter starts with, whatever the server inherited or set."""
    for sig in signal.valid_signals():
        if sig in (signal.SIGKILL, signal.SIGSTOP):
            continue
        try:
            signal.signal(sig, signal.SIG_DFL)
        except (OSError, ValueError):  # signals the OS does not let a process handle
            pass
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # as CPython sets both at start-up
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_SETMASK, [])


def _std_stream(fd: int, like, writing: bool, buffered: bool):
    """A text stream on ``fd`` built by CPython's rules for sys.stdin/stdout/stderr."""
    import io

    if not writing:
        raw = io.open(fd, "rb", closefd=False)
        return io.TextIOWrapper(raw, encoding=like.encoding, errors=like.errors, newline="\n")
    raw = io.open(fd, "wb", buffering=-1 if buffered else 0, closefd=False)
    line_buffering = buffered and (os.isatty(fd) or fd == 2)
    return io.TextIOWrapper(raw, encoding=like.encoding, errors=like.errors, newline="\n",
                            line_buffering=line_buffering, write_through=not buffered)


def _take_stdio(fds: list[int], env: dict) -> None:
    """The request's stdin, stdout and stderr on fds 0, 1 and 2, and new sys streams on them."""
    for target, fd in enumerate(fds):
        os.dup2(fd, target)
        os.close(fd)
    buffered = not env.get("PYTHONUNBUFFERED")
    sys.stdin = sys.__stdin__ = _std_stream(0, sys.__stdin__, False, buffered)
    sys.stdout = sys.__stdout__ = _std_stream(1, sys.__stdout__, True, buffered)
    sys.stderr = sys.__stderr__ = _std_stream(2, sys.__stderr__, True, buffered)


def _exit_code(exc: SystemExit) -> int:
    """CPython's reading of ``SystemExit``: None is 0, an int is itself, anything else is printed and 1."""
    code = exc.code
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def _run_main() -> int | None:
    """``ballplate/__main__.py`` as ``__main__``; the exit code, or None for an uncaught KeyboardInterrupt."""
    import runpy

    try:
        runpy.run_module("ballplate", run_name="__main__", alter_sys=True)
    except SystemExit as exc:
        return _exit_code(exc)
    except KeyboardInterrupt:
        sys.excepthook(*sys.exc_info())
        return None
    except BaseException:  # noqa: BLE001 - the interpreter prints any uncaught exception and exits 1
        sys.excepthook(*sys.exc_info())
        return 1
    return 0


def _finish(code: int | None) -> None:
    """The interpreter's shutdown: threads joined, atexit run, streams flushed; then the exit status."""
    import atexit

    threading._shutdown()  # noqa: SLF001 - what Py_FinalizeEx calls first
    atexit._run_exitfuncs()  # noqa: SLF001
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            code = 120 if code == 0 else code
    if code is None:  # CPython ends by SIGINT itself, so a shell sees the interrupt
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGINT)
        code = 130
    os._exit(code & 0xFF)


def _become_case(request: dict, stdio: list[int], server_fds: list[int]) -> None:
    """In the forked child: drop the server's descriptors, take the case's process state, run, exit."""
    try:
        os.setpgid(0, 0)  # a timeout kills the case's whole group, its own children too
        _fresh_signals()
        for fd in server_fds:
            os.close(fd)
        _take_stdio(stdio, request["env"])
        os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        sys.argv = ["-m", *request["argv"]]
        sys.path[0] = os.getcwd()  # what `-m` puts first
        if "numpy.random" in sys.modules:  # the legacy global generator is not reseeded by a fork
            sys.modules["numpy.random"].seed()
    except BaseException as exc:  # noqa: BLE001 - report and leave, never return into the server loop
        os.write(2, f"fork server: could not set up the case: {exc!r}\n".encode())
        os._exit(127)
    try:
        _finish(_run_main())
    finally:
        os._exit(70)  # never back into the server's loop


# ----------------------------------------------------------------------------- the server


def _preload(names: tuple[str, ...]) -> None:
    """Import what every child would import, after what the CLI does before any import; refuse a noisy one."""
    import importlib
    import tempfile

    with tempfile.TemporaryFile() as sink:
        saved = os.dup(1), os.dup(2)
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            from ballplate.cli import build_parser, quiet_native_libraries

            quiet_native_libraries()
            build_parser()  # loads every command module
            for name in names:
                importlib.import_module(name)
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
        sink.seek(0)
        said = sink.read()
    if said:
        raise RuntimeError(f"fork server: the preload printed {said[:200]!r}; a child would not see it")
    if threading.active_count() != 1:
        raise RuntimeError(f"fork server: the preload started threads {threading.enumerate()}")


class _Server:
    """One poll loop: requests on the control socket, exits on the children's pidfds; no threads."""

    def __init__(self, control: socket.socket):
        self.control = control
        self.poll = select.poll()
        self.poll.register(control, select.POLLIN)
        self.children: dict[int, tuple[int, socket.socket]] = {}  # pidfd -> (pid, reply socket)

    def serve(self) -> None:
        while True:
            for fd, _ in self.poll.poll():
                if fd == self.control.fileno():
                    if not self._accept():
                        self._stop()
                        return
                else:
                    self._reap(fd)

    def _accept(self) -> bool:
        """Fork the child one request asks for; False when the caller has gone."""
        message, fds, _, _ = socket.recv_fds(self.control, _MAX_MESSAGE, 4)
        if not message:
            return False
        reply = socket.socket(fileno=fds[0])
        server_fds = [self.control.fileno(), reply.fileno(), *self.children,
                      *(s.fileno() for _, s in self.children.values())]
        pid = os.fork()
        if pid == 0:
            _become_case(json.loads(message), fds[1:], server_fds)
        for fd in fds[1:]:
            os.close(fd)
        pidfd = os.pidfd_open(pid)
        self.children[pidfd] = (pid, reply)
        self.poll.register(pidfd, select.POLLIN)
        self._send(reply, {"pid": pid})
        return True

    def _reap(self, pidfd: int) -> None:
        pid, reply = self.children.pop(pidfd)
        self.poll.unregister(pidfd)
        os.close(pidfd)
        _, status, usage = os.wait4(pid, 0)
        self._send(reply, {"status": status, "cpu_s": usage.ru_utime + usage.ru_stime})
        reply.close()

    @staticmethod
    def _send(reply: socket.socket, message: dict) -> None:
        try:
            reply.send(json.dumps(message).encode())
        except OSError:  # the caller gave up on this case
            pass

    def _stop(self) -> None:
        for pidfd, (pid, reply) in self.children.items():
            _kill_group(pid)
            os.waitpid(pid, 0)
            os.close(pidfd)
            reply.close()


def _kill_group(pid: int) -> None:
    """SIGKILL to the case's process group (its children too), and to the child itself should it have none yet."""
    for kill in (os.killpg, os.kill):
        try:
            kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _serve_main(control_fd: int, preload: tuple[str, ...]) -> None:
    """The server process: preload, say it is ready, serve until the caller closes the control socket."""
    control = socket.socket(fileno=control_fd)
    _preload(preload)
    os.write(1, READY)
    _Server(control).serve()


# ----------------------------------------------------------------------------- the caller


@dataclass
class CaseResult:
    """What a caller of ``python -m ballplate`` sees: the exit code (negative: the signal; or "timeout"), and
    the child's CPU seconds (user and system; None when it was not reaped in time)."""

    pid: int
    code: int | str
    stdout: bytes
    stderr: bytes
    cpu_s: float | None = None


class ForkServer:
    """Start the server under ``env`` and run cases on it from any number of threads."""

    def __init__(self, env: dict, cwd: str, preload: tuple[str, ...] = PRELOAD):
        self.env = dict(env)
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.control = mine
        self.proc = subprocess.Popen(
            [sys.executable, os.path.abspath(__file__), str(theirs.fileno()), *preload], cwd=cwd, env=self.env,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, pass_fds=[theirs.fileno()])
        theirs.close()
        self._wait_ready()

    def _wait_ready(self) -> None:
        ready, _, _ = select.select([self.proc.stdout], [], [], _SERVER_START_TIMEOUT_S)
        line = self.proc.stdout.readline() if ready else b""
        if line != READY:
            self.control.close()
            self.proc.kill()
            _, err = self.proc.communicate(timeout=_KILL_GRACE_S)
            raise RuntimeError(f"the fork server did not start: {err.decode('utf-8', 'replace').strip()[-2000:]}")

    def run(self, argv: list[str], cwd: str, env: dict, timeout: float) -> CaseResult:
        """``python -m ballplate *argv`` in ``cwd`` under ``env``, as a forked child of the server."""
        return self.start(argv, cwd, env).result(timeout)

    def start(self, argv: list[str], cwd: str, env: dict) -> "_Running":
        """Fork the case and return at once (its ``pid`` known): for a test that signals it."""
        startup = {k: v for k, v in env.items() if k.startswith("PYTHON")}
        if startup != {k: v for k, v in self.env.items() if k.startswith("PYTHON")}:
            raise ValueError("a case's PYTHON* variables act at interpreter start: give the server the same ones")
        reply, reply_theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        out_r, out_w = os.pipe()
        err_r, err_w = os.pipe()
        stdin = os.open(os.devnull, os.O_RDONLY)
        message = json.dumps({"argv": list(argv), "cwd": str(cwd), "env": dict(env)}).encode()
        try:
            socket.send_fds(self.control, [message], [reply_theirs.fileno(), stdin, out_w, err_w])
        finally:
            for fd in (reply_theirs.detach(), stdin, out_w, err_w):
                os.close(fd)
        return _Running(reply, out_r, err_r)

    def close(self) -> None:
        """Stop the server; the children still running are killed."""
        self.control.close()  # the server kills and reaps what is left, then exits
        try:
            self.proc.wait(timeout=_KILL_GRACE_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        self.proc.stderr.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Running:
    """One case in flight: its pid once the server forked it, its output and its exit status."""

    def __init__(self, reply: socket.socket, out_r: int, err_r: int):
        self.reply = reply
        self.out_r, self.err_r = out_r, err_r
        self.output = {out_r: bytearray(), err_r: bytearray()}
        self.open = {out_r, err_r}
        self.pid = self._message(_SERVER_START_TIMEOUT_S).get("pid", 0)
        self.cpu_s: float | None = None

    def _message(self, timeout: float) -> dict:
        """The server's next word on this case: {} if none in time, {"gone": True} if it died."""
        self.reply.settimeout(max(timeout, 0.001))
        try:
            data = self.reply.recv(_MAX_MESSAGE)
        except (TimeoutError, OSError):
            return {}
        return json.loads(data) if data else {"gone": True}

    def _drain_until(self, deadline: float) -> bool:
        """Read stdout and stderr until both close (True) or the deadline passes (False)."""
        while self.open:
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            ready, _, _ = select.select(list(self.open), [], [], left)
            for fd in ready:
                chunk = os.read(fd, 65536)
                self.output[fd] += chunk
                if not chunk:
                    self.open.discard(fd)
                    os.close(fd)
        return True

    def _code(self, timeout: float) -> int | str:
        """The exit code, or "timeout" with the case's process group killed."""
        if not self.pid:
            return "fork server died"
        deadline = time.monotonic() + timeout
        status = self._message(deadline - time.monotonic()) if self._drain_until(deadline) else {}
        if "status" in status:
            self.cpu_s = status["cpu_s"]
            return os.waitstatus_to_exitcode(status["status"])
        if status.get("gone"):
            return "fork server died"
        _kill_group(self.pid)
        self._drain_until(time.monotonic() + _KILL_GRACE_S)
        self._message(_KILL_GRACE_S)  # the server reaps it and says so
        return "timeout"

    def result(self, timeout: float) -> CaseResult:
        """Wait at most ``timeout`` seconds for the case to close its output and exit."""
        try:
            code = self._code(timeout)
        finally:
            for fd in self.open:
                os.close(fd)
            self.open.clear()
            self.reply.close()
        return CaseResult(self.pid, code, bytes(self.output[self.out_r]), bytes(self.output[self.err_r]), self.cpu_s)


if __name__ == "__main__":
    _serve_main(int(sys.argv[1]), tuple(sys.argv[2:]))
