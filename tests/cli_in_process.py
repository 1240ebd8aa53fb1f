"""``ballplate ARGS`` through ``main()`` in the test process, for tests that only read an exit code and a message.

An interpreter start and the imports cost about 0.3-0.4 CPU-s a case and show nothing a case in this process does
not: the error line is printed by the same ``main()``. A file that checks a command family this way keeps one case
on a real ``python -m ballplate`` process (``same_as_a_process``) so the two are seen to agree.

The command's ``sys.stdout`` and ``sys.stderr`` are buffers of its own that stay open, not ``capsys``'s: a module
first imported during the command may keep the stream it found (a default argument bound at import), and a
``capsys`` stream is closed when its test ends, which would fail every later user of that module in this process.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys

from ballplate.cli import main


def run_main(argv: list[str]) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``main(argv)``; argparse's refusals (SystemExit) give their code."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(argv))
        except SystemExit as exc:
            code = 0 if exc.code is None else (exc.code if isinstance(exc.code, int) else 1)  # as the interpreter
    return code, out.getvalue(), err.getvalue()


def same_as_a_process(argv: list[str], code: int, err: str, **kw) -> None:
    """Assert that ``python -m ballplate ARGV`` exits with ``code`` and prints ``err`` on stderr."""
    proc = subprocess.run([sys.executable, "-m", "ballplate", *argv], capture_output=True, text=True, **kw)
    assert (proc.returncode, proc.stderr) == (code, err), proc.stdout
