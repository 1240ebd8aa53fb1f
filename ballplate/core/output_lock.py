"""One writer per output: two processes writing one file, dataset or recording are refused, not interleaved.

Two ``balance --record runs/a`` started together, or a ``batch --out x.csv`` while another is writing
``x.csv``, would each replace the other's file, or mix their frames in one dataset. Every output is
claimed with a :class:`ballplate.core.holder_lock.HolderLock` keyed by its resolved path (the lock
file lives in the shared lock directory, never beside the output): the second process is refused in
one line naming the first's pid and command, before any work and with nothing written.

Claims are made where every command checks its outputs (:func:`ballplate.core.files.check_writable`
and :func:`ballplate.core.files.check_folder_output` call :func:`claim_output`). Inside
:func:`outputs_held` (the CLI wraps each command in it) a claim lasts until the command ends; outside
it (a library call) a claim is a check, and the atomic writers hold the lock while they write.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import threading
from pathlib import Path
from typing import Iterator

from ballplate.core.errors import BallplateError
from ballplate.core.holder_lock import HolderLock, lock_dir


class OutputInUseError(BallplateError):
    """Another process is writing this output."""


def output_key(path: str | os.PathLike) -> str:
    """The output's resolved absolute path: two spellings of one file (``./a.csv``, a symlinked folder) are one key."""
    return os.path.realpath(os.path.abspath(os.path.expanduser(os.fspath(path))))


def output_lock_path(path: str | os.PathLike) -> str:
    """Where the lock of output ``path`` lives: its name, readable, and a digest of its resolved path."""
    key = output_key(path)
    digest = hashlib.sha1(key.encode("utf-8", "surrogateescape")).hexdigest()[:16]
    name = re.sub(r"[^A-Za-z0-9._-]", "_", os.path.basename(key))[:60]
    return os.path.join(lock_dir(), f"ballplate-out-{name}-{digest}.lock")


def output_lock(path: str | os.PathLike, flag: str = "") -> HolderLock:
    """The lock of one output; a refusal names it as ``--out x.csv`` (``flag``) or by its path."""
    name = f"{flag} {os.fspath(path)}" if flag else os.fspath(path)
    return HolderLock(output_lock_path(path), name, busy=OutputInUseError, what="output",
                      advice="let it finish, or write elsewhere")


_scopes: list[list[HolderLock]] = []  # the open outputs_held() blocks, innermost last
_scopes_guard = threading.Lock()


@contextlib.contextmanager
def outputs_held() -> Iterator[None]:
    """Hold every output claimed inside the block until the block ends (one command's life)."""
    claims: list[HolderLock] = []
    with _scopes_guard:
        _scopes.append(claims)
    try:
        yield
    finally:
        with _scopes_guard:
            _scopes.remove(claims)
        for lock in reversed(claims):
            lock.release()


def claim_output(path: str | os.PathLike, flag: str = "") -> None:
    """Refuse ``path`` if another process writes it; inside :func:`outputs_held`, keep it ours until the block ends."""
    lock = output_lock(path, flag).acquire()
    with _scopes_guard:
        scope = _scopes[-1] if _scopes else None
        if scope is not None:
            scope.append(lock)
            return
    lock.release()


@contextlib.contextmanager
def writing_output(path: str | Path) -> Iterator[None]:
    """Hold the lock of ``path`` while it is written (re-entrant: a claimed output is already ours)."""
    with output_lock(path):
        yield
