"""Ctrl-C, SIGTERM and SIGHUP end every long command the same way: exit 130, outputs whole, no temporaries.

The commands run as real ``python -m ballplate`` processes and get a real signal once their
outputs hold data, so the signal lands mid-run whatever the machine's load.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
RUN1 = REPO / "datasets" / "run1"


def _hang_ups_not_ignored() -> None:
    # a suite started under nohup passes SIGHUP on ignored, and the CLI rightly keeps an ignored signal
    # ignored: the command under test starts as one a terminal would start
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ballplate", *args], cwd=cwd, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_hang_ups_not_ignored)


def _signal_when_writing(proc: subprocess.Popen, folder: Path, sig: int, timeout_s: float = 60.0) -> None:
    """Send ``sig`` once an output (or its temporary) in ``folder`` holds data: frames are flowing."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"the command ended before the signal: {proc.communicate()}")
        if any(p.stat().st_size > 0 for p in folder.iterdir() if p.is_file()):
            time.sleep(0.5)
            proc.send_signal(sig)
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail("no output was started in time")


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*"))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=["ctrl-c", "sigterm", "sighup"])
def test_track_interrupted_keeps_whole_outputs(tmp_path, sig):
    proc = _start(["track", "--replay", str(RUN1), "--realtime", "--no-progress", "--out", "t.csv",
                   "--save", "t.rrd", "--summary-json", "s.json"], tmp_path)
    _signal_when_writing(proc, tmp_path, sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, out + err
    assert "Traceback" not in err
    assert _leftovers(tmp_path) == []
    rows = (tmp_path / "t.csv").read_text().splitlines()
    width = rows[0].count(",")
    assert 1 < len(rows) < 421 and all(r.count(",") == width for r in rows), "a CSV cut inside a row"
    # the frame the signal fell in may be counted but not yet logged
    assert json.loads((tmp_path / "s.json").read_text())["frames"] - (len(rows) - 1) in (0, 1)
    rerun = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    check = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "t.rrd")], capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr


def test_balance_sim_sigterm_ends_like_ctrl_c(tmp_path):
    proc = _start(["balance", "--sim", "--duration", "600", "--save", "b.rrd", "--metrics", "m.json",
                   "--no-progress"], tmp_path)
    _signal_when_writing(proc, tmp_path, signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, out + err
    assert _leftovers(tmp_path) == []
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert metrics["stopped"] == "interrupted" and "SIGTERM" in metrics["message"]
    assert "settling_time_s" in out  # the summary is printed


def test_interrupted_update_expected_writes_nothing(tmp_path, monkeypatch):
    """Ctrl-C in the middle of ``batch --update-expected`` leaves the expectation as it was."""
    from ballplate.app.batch import BatchOptions, batch
    from ballplate.sources.dataset import DatasetSource

    ds = tmp_path / "run1"
    shutil.copytree(RUN1, ds)
    before = (ds / "expected.jsonl").read_bytes()
    real_read = DatasetSource.read
    count = {"frames": 0}

    def read_then_ctrl_c(self, *args, **kwargs):
        count["frames"] += 1
        if count["frames"] == 200:
            raise KeyboardInterrupt
        return real_read(self, *args, **kwargs)

    monkeypatch.setattr(DatasetSource, "read", read_then_ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        batch(BatchOptions(datasets=[str(ds)], update_expected=True, out=str(tmp_path / "copy.jsonl")))
    assert (ds / "expected.jsonl").read_bytes() == before
    assert not (tmp_path / "copy.jsonl").exists()
    assert _leftovers(tmp_path) == []
