"""An exclusive lock that names its holder, freed by the kernel when the holder dies.

One ``fcntl.flock`` on a small file in the shared lock directory (``/var/lock``, else
``$XDG_RUNTIME_DIR``, else the temp directory; ``$BALLPLATE_LOCK_DIR`` overrides). The file holds
the holder's pid and command line, so a second process is refused with one line that names the
first. A holder killed with SIGKILL leaves the file behind but not the flock: the next one takes it.
Within one process the lock is re-entrant (a count per lock file, across threads).

The serial ports (:mod:`ballplate.link.portlock`) and the outputs
(:mod:`ballplate.core.output_lock`) are two uses of it.
"""

from __future__ import annotations

import errno
import fcntl
import os
import sys
import tempfile
import threading

from ballplate.core.errors import BallplateError

LOCK_DIR_ENV = "BALLPLATE_LOCK_DIR"


def lock_dir() -> str:
    """The directory lock files go in: the first of the candidates that is a writable directory."""
    override = os.environ.get(LOCK_DIR_ENV)
    if override:
        return override
    for candidate in ("/var/lock", os.environ.get("XDG_RUNTIME_DIR") or "", tempfile.gettempdir()):
        if candidate and os.path.isdir(candidate) and os.access(candidate, os.W_OK | os.X_OK):
            return candidate
    return tempfile.gettempdir()


def this_command() -> str:
    """This process's command line, as the lock file records it (``ballplate balance --live ...``)."""
    argv = list(sys.argv) or ["python"]
    head = os.path.basename(argv[0])
    if head in ("__main__.py", "cli.py"):
        head = "ballplate"
    return " ".join([head, *argv[1:]])[:400]


_held: dict[str, list] = {}  # lock path -> [fd, count], the locks this process holds
_held_guard = threading.Lock()


class HolderLock:
    """The exclusive lock of one lock file for this process; a context manager, re-entrant in a process.

    Parameters
    ----------
    path : str
        The lock file (in :func:`lock_dir`).
    name : str
        What is locked, as a refusal starts (``/dev/ttyACM0``, ``--out run.csv``).
    busy : type
        The error raised when another process holds it; its message is
        ``"<name>: <what> in use by pid N (command) (lock PATH); <advice>"``.
    what, advice : str
        The words of that message.
    failed : type
        The error for a lock file that cannot be made or locked at all.
    """

    def __init__(self, path: str, name: str, busy: type = BallplateError, what: str = "file",
                 advice: str = "stop it first", failed: type = BallplateError):
        self.path = path
        self.name = name
        self.busy = busy
        self.what = what
        self.advice = advice
        self.failed = failed
        self._held = False

    def acquire(self) -> "HolderLock":
        """Take the lock, or raise ``busy`` naming the holder (pid and command)."""
        if self._held:
            return self
        with _held_guard:
            entry = _held.get(self.path)
            if entry is not None:
                entry[1] += 1
                self._held = True
                return self
            fd = self._lock_file()
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()} {this_command()}\n".encode("utf-8", "replace"))
            _held[self.path] = [fd, 1]
        self._held = True
        return self

    def _lock_file(self) -> int:
        """An fd of the lock file with the flock held; the file re-made if a holder unlinked it meanwhile."""
        for _ in range(20):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            except OSError as exc:
                raise self.failed(f"{self.name}: cannot create the lock file {self.path}: "
                                  f"{exc.strerror or exc}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = read_holder(fd)
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise self.failed(f"{self.name}: cannot lock {self.path}: {exc.strerror or exc}") from None
                raise self.busy(f"{self.name}: {self.what} in use by {holder} "
                                f"(lock {self.path}); {self.advice}") from None
            try:  # the holder before us may have unlinked the file between our open and our flock
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                return fd
            os.close(fd)
        raise self.failed(f"{self.name}: the lock file {self.path} keeps changing under us")

    def release(self) -> None:
        """Give the lock back (the last release in this process removes the file, then unlocks it)."""
        if not self._held:
            return
        self._held = False
        with _held_guard:
            entry = _held.get(self.path)
            if entry is None:
                return
            entry[1] -= 1
            if entry[1] > 0:
                return
            del _held[self.path]
            fd = entry[0]
            try:
                os.unlink(self.path)
            except OSError:
                pass
            os.close(fd)

    @property
    def held(self) -> bool:
        return self._held

    def __enter__(self) -> "HolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def read_holder(fd: int) -> str:
    """``pid N (command)`` from a lock file, or ``another process`` while it is being written."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 1024).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    pid, _, command = text.partition(" ")
    if not pid.isdigit():
        return "another process"
    return f"pid {pid} ({command})" if command else f"pid {pid}"
