"""The ``ballplate`` command line: parses, calls, prints. Nothing imports it.

Each subcommand lives in its own module under ``ballplate/commands/`` and
exposes ``register(subparsers, common)``; they are found by listing that
package, so adding a command never touches this file. Command modules keep
their heavy imports (cv2, rerun, control) inside the function that runs, so
``ballplate --help`` stays fast.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import pkgutil
import signal
import sys
import threading
import warnings

from ballplate import __version__
from ballplate.core.errors import BallplateError
from ballplate.core.output_lock import outputs_held


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit code 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def common_options() -> argparse.ArgumentParser:
    """Options every command takes (``--rig``)."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--rig", default=None, metavar="FILE_OR_PROFILE",
                        help="rig config: 'default', 'paper' or a TOML file (default: default)")
    return parent


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="ballplate",
        description="Perception, calibration, control and firmware link for a "
                    "ball-balancing 3-RPS Stewart platform.")
    parser.add_argument("--version", action="version", version=f"ballplate {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    common = common_options()
    from ballplate import commands

    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        module.register(sub, common)
    _name_leaf_commands(parser)
    return parser


def _name_leaf_commands(parser: argparse.ArgumentParser) -> None:
    """Give every command parser its full name (``bench control``) for the error line."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                child.set_defaults(command_name=child.prog.removeprefix("ballplate "))
                _name_leaf_commands(child)


def _os_error_line(exc: OSError) -> str:
    """One line for an OSError, naming the path(s) it was about."""
    what = exc.strerror or str(exc)
    names = [str(n) for n in (exc.filename, exc.filename2) if n]
    return f"{what}: {' -> '.join(names)}" if names else what


def quiet_native_libraries() -> None:
    """OpenCV and its FFmpeg backend print their own warnings to stderr; ours are one line."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "OFF")
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    os.environ.setdefault("OPENCV_VIDEOIO_DEBUG", "0")


@contextlib.contextmanager
def _signals_as_ctrl_c():
    """SIGTERM and SIGHUP (kill, timeout, a closed terminal) take Ctrl-C's path in every command: outputs
    closed whole, temporaries removed, exit 130. Python's default ends the process where it stands."""
    if threading.current_thread() is not threading.main_thread():  # signals reach the main thread only
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt(signal.Signals(signum).name)

    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGHUP)}
    for sig, handler in previous.items():
        if handler is signal.SIG_DFL:
            signal.signal(sig, interrupt)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: list[str] | None = None) -> int:
    with _signals_as_ctrl_c(), outputs_held():  # an output a command checked stays its own until it ends
        return _main(argv)


def _empty_argument(argv: list[str]) -> str | None:
    """The flag (or ``an argument``) given an empty text: no name, path or spec is ever empty."""
    for i, token in enumerate(argv):
        if token.startswith("--") and token.endswith("="):
            return token[:-1]
        if token == "" or token.isspace():
            before = argv[i - 1] if i else ""
            return before if before.startswith("-") else "an argument"
    return None


class _OneLineWarnings:
    """A library warning (a deprecated parameter name) as one line on stderr, each text once a run:
    a run builds its controller more than once."""

    def __init__(self):
        self.shown: set[str] = set()

    def __call__(self, message, category, filename, lineno, file=None, line=None) -> None:
        text = str(message)
        if text not in self.shown:
            self.shown.add(text)
            print(f"ballplate: warning: {text}", file=sys.stderr)


def _main(argv: list[str] | None) -> int:
    quiet_native_libraries()
    warnings.showwarning = _OneLineWarnings()
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    empty = _empty_argument(sys.argv[1:] if argv is None else list(argv))
    if empty is not None:
        print(f"ballplate {args.command_name}: error: {empty}: must not be empty", file=sys.stderr)
        return 2
    try:
        if getattr(args, "rig", None) is not None:
            from ballplate.calibration.rig_file import load_rig

            load_rig(args.rig)  # every command validates the rig it is given, used or not
        result = args.func(args)
    except BallplateError as exc:
        print(f"ballplate {args.command_name}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `ballplate controllers | head`: the reader left, nothing to say
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except OSError as exc:
        print(f"ballplate {args.command_name}: error: {_os_error_line(exc)}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"ballplate {args.command_name}: error: out of memory (is a size in the arguments far too large?)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"ballplate {args.command_name}: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
