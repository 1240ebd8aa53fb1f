"""The live status line writes to the stderr of the moment it is made."""

import io
import sys

from ballplate.pipeline.status_line import StatusLine


def test_the_default_stream_is_the_stderr_of_the_moment_not_of_the_import(monkeypatch):
    """A caller that replaced sys.stderr after the module was imported (a test's capture, a wrapper) gets its
    own stream: a default bound at import would write to one that may be closed by then."""
    replaced = io.StringIO()
    monkeypatch.setattr(sys, "stderr", replaced)
    assert StatusLine().stream is replaced
    other = io.StringIO()
    assert StatusLine(other).stream is other


def test_it_shows_on_a_terminal_stderr_and_not_elsewhere(monkeypatch):
    """The default stream decides whether the line is drawn: on a terminal it is, into a file or a pipe not."""

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    monkeypatch.setattr(sys, "stderr", Terminal())
    assert StatusLine().enabled
    monkeypatch.setattr(sys, "stderr", io.StringIO())
    assert not StatusLine().enabled
