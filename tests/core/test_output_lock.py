"""One writer per output: a second process writing the same file or dataset is refused, with nothing written.

Real processes: a ``balance --sim`` that runs for a long time holds its ``--metrics`` and ``--record``
outputs from its checks to its end; a second command given either output (or another spelling of it)
is refused in one line naming the first's pid, exit 2, and leaves nothing behind. A holder killed
with SIGKILL frees its outputs. In one process, a claimed output stays writable by its own writers.
"""

import os
import signal
import subprocess
import sys
import time

import pytest

from ballplate.core.files import atomic_file, check_writable, write_text_atomic
from ballplate.core.output_lock import OutputInUseError, claim_output, output_lock_path, outputs_held

BUSY_S = 120  # a start-up or an exit that takes longer than this on a loaded machine is a hang


@pytest.fixture
def lock_dir(tmp_path, monkeypatch):
    """Lock files in the test's own directory, for this process and every child it starts."""
    d = tmp_path / "locks"
    d.mkdir()
    monkeypatch.setenv("BALLPLATE_LOCK_DIR", str(d))
    return d


def ballplate(*args, cwd):
    return subprocess.run([sys.executable, "-m", "ballplate", *args], capture_output=True, text=True,
                          timeout=BUSY_S, cwd=cwd)


def _wait_for_locks(lock_dir, count, proc):
    deadline = time.monotonic() + BUSY_S
    while len(list(lock_dir.iterdir())) < count:
        if proc.poll() is not None:
            pytest.fail(f"the holder ended first: {proc.communicate()}")
        if time.monotonic() > deadline:
            pytest.fail("the holder never claimed its outputs")
        time.sleep(0.05)


def test_a_second_command_on_a_running_commands_outputs_is_refused_naming_it(tmp_path, lock_dir):
    work = tmp_path / "work"
    work.mkdir()
    first = subprocess.Popen([sys.executable, "-m", "ballplate", "balance", "--sim", "--duration", "86400",
                              "--no-progress", "--metrics", "m.json", "--record", "ds"],
                             cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_locks(lock_dir, 2, first)
        for argv in (["balance", "--sim", "--duration", "0.5", "--metrics", "m.json"],
                     ["balance", "--sim", "--duration", "0.5", "--record", "./ds"],
                     ["balance", "--sim", "--duration", "0.5", "--metrics", str(work / "sub" / ".." / "m.json")]):
            second = ballplate(*argv, cwd=work)
            lines = second.stderr.strip().splitlines()
            assert second.returncode == 2, (argv, second.stderr)
            assert len(lines) == 1 and "Traceback" not in second.stderr, second.stderr
            assert f"output in use by pid {first.pid} (ballplate balance" in lines[0], lines[0]
            # nothing written, not even a folder (ds is the first's recording; m.json it writes when it ends)
            assert {p.name for p in work.iterdir()} <= {"ds"}
    finally:
        first.send_signal(signal.SIGINT)
        out, err = first.communicate(timeout=BUSY_S)
    assert first.returncode == 130, err
    assert (work / "m.json").is_file()  # the interrupted first still wrote its outputs
    assert list(lock_dir.iterdir()) == []  # and gave its claims back
    again = ballplate("balance", "--sim", "--duration", "0.2", "--metrics", "m.json", cwd=work)
    assert again.returncode == 0, again.stderr


HOLD = ("import sys, time; from ballplate.core.output_lock import claim_output, outputs_held\n"
        "with outputs_held():\n"
        "    claim_output(sys.argv[1], '--out'); print('held', flush=True); time.sleep(600)")


def test_a_killed_holder_frees_its_output_and_a_library_writer_is_refused_meanwhile(tmp_path, lock_dir):
    target = tmp_path / "x.csv"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(target)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(OutputInUseError, match=rf"^--out {target}: output in use by pid {holder.pid} "):
            check_writable(target, "--out")
        with pytest.raises(OutputInUseError, match=rf"in use by pid {holder.pid} "):
            write_text_atomic(target, "mine\n")
        assert list(tmp_path.iterdir()) == [lock_dir]  # no file, no temporary
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=BUSY_S)
        write_text_atomic(target, "mine\n")
        assert target.read_text() == "mine\n"
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()


def test_claims_last_for_the_block_and_are_reentrant_for_their_own_writers(tmp_path, lock_dir):
    target = tmp_path / "out.json"
    probe = [sys.executable, "-c", "import sys; from ballplate.core.output_lock import claim_output; "
             "claim_output(sys.argv[1])", str(target)]
    with outputs_held():
        claim_output(target, "--metrics")
        claim_output(target, "--metrics")  # a command checking twice
        assert os.path.exists(output_lock_path(target))
        with atomic_file(target) as fh:  # its own writer (on any thread) is not refused
            fh.write("{}\n")
        other = subprocess.run(probe, capture_output=True, text=True, timeout=BUSY_S)
        assert other.returncode == 1 and f"output in use by pid {os.getpid()}" in other.stderr
    assert list(lock_dir.iterdir()) == []
    claim_output(target)  # outside a block a claim is only a check: nothing stays held
    assert list(lock_dir.iterdir()) == []
    assert subprocess.run(probe, capture_output=True, timeout=BUSY_S).returncode == 0


def test_two_spellings_of_one_output_share_one_lock_and_two_outputs_do_not(tmp_path, lock_dir):
    (tmp_path / "real").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "real")
    assert output_lock_path(tmp_path / "alias" / "a.csv") == output_lock_path(tmp_path / "real" / "a.csv")
    assert output_lock_path(tmp_path / "real" / "a.csv") != output_lock_path(tmp_path / "real" / "b.csv")
    assert os.path.basename(output_lock_path(tmp_path / ("n" * 250))).__len__() < 255  # a long name still fits
