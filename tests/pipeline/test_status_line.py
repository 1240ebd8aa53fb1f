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
