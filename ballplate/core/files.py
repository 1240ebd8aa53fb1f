"""Writing files so that they are complete or absent: the one atomic-write helper.

Every output (metrics, CSV, calibration, signatures, PNGs, Rerun files,
dataset metadata, expectations, generated sources) goes through
:func:`atomic_file` or :func:`atomic_path`: the bytes go to a temporary file in
the target's own folder, are flushed and fsync'ed, get the permissions an
ordinary ``open()`` would give (0666 less the umask; ``mkstemp``'s 0600 is
only for the temporary), and are renamed over the target in one step. A
failure, an exception or Ctrl-C removes the temporary and leaves any old file
as it was. While it writes, it holds the output's lock
(:mod:`ballplate.core.output_lock`): another process writing the same path is refused.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
import threading
from pathlib import Path
from typing import IO, Any, Iterator

from ballplate.core.errors import BallplateError
from ballplate.core.output_lock import claim_output, writing_output

_umask_lock = threading.Lock()


def file_mode() -> int:
    """The mode ``open()`` gives a new file here: 0666 less the process umask."""
    with _umask_lock:  # os.umask only reads by setting; keep the window closed to other threads
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _creatable(folder: Path) -> bool:
    """A missing output folder is created only inside the current directory (``out/``, ``runs/a/``)."""
    try:
        folder.resolve().relative_to(Path.cwd().resolve())
    except (ValueError, OSError):
        return False
    return True


def ensure_parent(path: str | Path) -> None:
    """Create the missing folders above ``path`` by the one rule (see :func:`check_writable`)."""
    folder = Path(path).parent
    if str(folder) in ("", ".") or folder.is_dir():
        return
    if not _creatable(folder):
        raise BallplateError(f"{path}: the folder {folder} does not exist (only folders inside the current "
                             "directory are created)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BallplateError(f"{path}: cannot create {folder}: {exc.strerror or exc}") from None


def _temp_in(path: Path, suffix: str) -> tuple[int, str]:
    folder = path.parent if str(path.parent) else Path(".")
    ensure_parent(path)
    try:
        return tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=suffix)
    except OSError as exc:
        raise BallplateError(f"{path}: cannot write: {exc.strerror or exc}") from None


def _commit(tmp: str, path: Path, sync: bool = True) -> None:
    os.chmod(tmp, file_mode())
    os.replace(tmp, path)
    if sync:
        _fsync_dir(path.parent if str(path.parent) else Path("."))


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp") -> Iterator[str]:
    """A temporary name beside ``path`` for a library that writes the file itself.

    Yields the temporary's name (ending in ``suffix``, which some writers need);
    when the block ends without an error the file is synced and renamed to
    ``path``, otherwise removed.
    """
    path = Path(path)
    with writing_output(path):
        fd, tmp = _temp_in(path, suffix)
        os.close(fd)
        try:
            yield tmp
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            _commit(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


@contextlib.contextmanager
def atomic_file(path: str | Path, mode: str = "w", encoding: str | None = "utf-8",
                newline: str | None = None, sync: bool = True) -> Iterator[IO[Any]]:
    """An open file whose contents replace ``path`` only when the block completes.

    ``mode`` is ``"w"`` (text, ``encoding``/``newline`` as for ``open``) or ``"wb"``.
    ``sync=False`` skips the fsyncs, for bulk files (a dataset's frames) whose
    durability another file's sync already decides.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_file mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    with writing_output(path):
        fd, tmp = _temp_in(path, ".tmp")
        try:
            if mode == "wb":
                fh = os.fdopen(fd, "wb")
            else:
                fh = os.fdopen(fd, "w", encoding=encoding, newline=newline)
            with fh:
                yield fh
                fh.flush()
                if sync:
                    os.fsync(fh.fileno())
            _commit(tmp, path, sync)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


def write_bytes_atomic(path: str | Path, data: bytes, sync: bool = True) -> None:
    """Replace ``path`` with ``data`` in one step (see the module docstring)."""
    try:
        with atomic_file(path, "wb", sync=sync) as fh:
            fh.write(data)
    except OSError as exc:
        raise BallplateError(f"{path}: cannot write: {exc.strerror or exc}") from None


def write_text_atomic(path: str | Path, text: str) -> None:
    """Replace ``path`` with ``text`` (UTF-8) in one step; a failure is one line."""
    try:
        with atomic_file(path, "w") as fh:
            fh.write(text)
    except OSError as exc:
        raise BallplateError(f"{path}: cannot write: {exc.strerror or exc}") from None


def jsonable(value: Any) -> Any:
    """json.dumps fallback for numpy scalars and arrays, tuples and sets."""
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, set)):
        return list(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} as JSON")


def _finite(value: Any) -> Any:
    """NaN and infinities as null (strict JSON has neither), recursively."""
    if isinstance(value, float):
        return value if value == value and value not in (float("inf"), float("-inf")) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def to_json(data: Any, indent: int | None = 2) -> str:
    """``data`` as strict JSON: numpy values converted, NaN and infinities as null."""
    return json.dumps(_finite(json.loads(json.dumps(data, default=jsonable))), indent=indent,
                      allow_nan=False)


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Replace ``path`` with ``data`` as indented JSON in one step."""
    write_text_atomic(path, to_json(data) + "\n")


def check_folder_output(path: str | Path, flag: str) -> Path:
    """The same rule for an output folder (``--record DIR``): its missing parents are created only
    inside the current directory. Whether the folder itself may be used is its writer's to say."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise BallplateError(f"{flag} {path}: exists and is not a directory")
        claim_output(path, flag)
        return path
    check_writable(path, flag)  # the parents, by the one rule; claims it
    return path


def check_writable(path: str | Path, flag: str) -> Path:
    """Fail before a run, not after it, when an output cannot be written where asked.

    The one rule for missing folders, for every command: a folder that does not
    exist is created when the file is written if it lies inside the current
    directory (``--save out/demo.rrd`` on a fresh clone); anywhere else the
    folder must exist, so a typo does not make a folder at the filesystem root.
    The output is then claimed (:func:`ballplate.core.output_lock.claim_output`): another process
    writing it is refused now, not after the work.
    """
    path = Path(path)
    if path.is_dir():
        raise BallplateError(f"{flag} {path}: is a directory; give a file name")
    parent = path.parent
    for p in [parent, *parent.parents]:
        if p.exists():
            if not p.is_dir():
                raise BallplateError(f"{flag} {path}: {p} is not a directory")
            if not os.access(p, os.W_OK):
                raise BallplateError(f"{flag} {path}: {p} is not writable")
            if p != parent and not _creatable(parent):
                raise BallplateError(f"{flag} {path}: the folder {parent} does not exist (only folders "
                                     "inside the current directory are created)")
            break
    claim_output(path, flag)
    return path


def _real(path: str | Path) -> Path:
    """``path`` made absolute with its symlinks resolved, so two spellings of one file compare equal."""
    return Path(os.path.realpath(os.path.expanduser(str(path))))


def check_outputs_apart(inputs: dict[str, Any], outputs: dict[str, Any]) -> None:
    """Refuse, before any work, outputs that would eat an input or each other.

    ``inputs`` and ``outputs`` map a flag (``--replay``, ``--out``) to a path or
    None (not given); an input that is not an existing path (a profile name) is
    skipped. An output may not be an input, lie inside an input folder
    (a dataset), hold an input inside it (an output folder over an input), or
    share its path, or its folder's path, with another output.
    """
    given_in = [(flag, _real(p)) for flag, p in inputs.items() if p not in (None, "") and os.path.exists(p)]
    given_out = [(flag, _real(p)) for flag, p in outputs.items() if p not in (None, "")]
    for flag, out in given_out:
        for in_flag, src in given_in:
            if out == src:
                raise BallplateError(f"{flag} {outputs[flag]}: is the input {in_flag}; "
                                     "an output must not overwrite an input")
            if out.is_relative_to(src):
                raise BallplateError(f"{flag} {outputs[flag]}: lies inside the input {in_flag} {inputs[in_flag]}; "
                                     "write it elsewhere")
            if src.is_relative_to(out):
                raise BallplateError(f"{flag} {outputs[flag]}: holds the input {in_flag} {inputs[in_flag]}; "
                                     "write it elsewhere")
    for i, (flag, out) in enumerate(given_out):
        for other, path in given_out[i + 1:]:
            if out == path or out.is_relative_to(path) or path.is_relative_to(out):
                raise BallplateError(f"{flag} {outputs[flag]} and {other} {outputs[other]}: two outputs on one path; "
                                     "give each its own")


def check_regular(path: str | Path, what: str = "") -> None:
    """Refuse a FIFO, device or socket where a file is read: reading one would wait forever or never end."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return  # a missing file is its reader's to name
    if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        raise BallplateError(f"{(what + ' ') if what else ''}{path}: not a regular file (a FIFO, device or "
                             "socket); give a file")
