"""The terminal key reader of ``rig level``: keys from a pipe or a terminal, never blocking the caller long."""

import os
import pty
import termios
import threading
import time

from ballplate.calibration.plate_level import IDLE
from ballplate.commands._terminal import KEY_POLL_S, terminal_keys


def _feed(fd, chunks, gap_s):
    """Write the chunks with a pause between them, then close: a person typing into a pipe."""
    def run():
        for chunk in chunks:
            os.write(fd, chunk)
            time.sleep(gap_s)
        os.close(fd)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_words_from_a_pipe_arrive_whole_even_when_a_chunk_cuts_one(tmp_path):
    r, w = os.pipe()
    _feed(w, [b"up le", b"ft  save\nquit"], gap_s=4 * KEY_POLL_S)
    with os.fdopen(r, "rb", buffering=0) as stream:
        keys = list(terminal_keys(stream))
    assert [k for k in keys if k != IDLE] == ["up", "left", "save", "quit"]  # the last word ends with the pipe
    assert IDLE in keys  # the pause was reported, so the job could feed the firmware's watchdog


def test_a_quiet_reader_yields_idle_within_the_poll_time():
    r, w = os.pipe()
    try:
        with os.fdopen(r, "rb", buffering=0) as stream:
            keys = terminal_keys(stream)
            t0 = time.monotonic()
            assert next(keys) == IDLE
            assert time.monotonic() - t0 < KEY_POLL_S + 0.5
            keys.close()
    finally:
        os.close(w)


def test_arrows_letters_and_enter_from_a_terminal_and_its_mode_restored():
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "rb", buffering=0, closefd=False) as stream:
            before = termios.tcgetattr(slave)
            keys = terminal_keys(stream)
            assert next(keys) == IDLE  # in cbreak now (which flushes what was typed before)
            os.write(master, b"\x1b[A\x1b[Dkl\r")
            got = []
            for key in keys:
                if key != IDLE:
                    got.append(key)
                if len(got) == 5:
                    break
            assert termios.tcgetattr(slave)[3] != before[3]  # cbreak while reading
            keys.close()
            assert got == ["up", "left", "down", "right", "save"]
            assert termios.tcgetattr(slave) == before  # the terminal as it was
    finally:
        os.close(master)
        os.close(slave)


def test_escape_alone_quits():
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "rb", buffering=0, closefd=False) as stream:
            keys = terminal_keys(stream)
            assert next(keys) == IDLE
            os.write(master, b"i\x1b")
            assert [k for k in keys if k != IDLE] == ["up", "quit"]
    finally:
        os.close(master)
        os.close(slave)
