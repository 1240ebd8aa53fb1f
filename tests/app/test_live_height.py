"""``balance --live`` measures and estimates the ball's height where the camera gives its size and
the mapping has a camera (as ``balance --sim`` does); the sketch's linear map stays flat. Against the
virtual rig with the ball dropped from 60 mm: the estimate flies while the true ball is in the air,
counts impacts, and is back on the plate once the true ball rolls.

On a busy machine the host may take a second or more to connect, configure and level, while the rig's
clock runs on (and, its thread starved, may run slower than the host's): the ball is let go when the
run begins, and the time after its last impact is counted on the rig's clock, not the host's."""

import io
import threading
import time

import numpy as np
import pytest
import scipy.optimize  # noqa: F401 - see below

from ballplate.app.balance import BalanceOptions, balance
from ballplate.control.estimator_3d import estimated_hops
from ballplate.core.config import G, load_rig
from ballplate.emulation.virtual_rig import VirtualRig
from ballplate.pipeline.loop import Pipeline
from ballplate.pipeline.records import Stop, StopReason

pytestmark = pytest.mark.realtime  # wall-time runs: a machine stall reruns them (tests/realtime_runs.py)

# The simulator imports scipy's root finder at the ball's first landing (a rolling-only run never pays
# for it). In the rig's thread that import stalls the rig's clock, and with it the camera's frames, for
# as long as it takes: seconds on a busy machine, longer than the link's 2 s stall limit. Imported here,
# before the rig runs, it costs the run nothing.
H = 0.06
RUN_S = 2.0  # the run's length after the drop, on the rig's clock


class _RigClock:
    """The rig thread's clock against the host's, logged at every rig step, and the run's origin on the host's."""

    def __init__(self):
        self.host: list[float] = []
        self.rig: list[float] = []
        self.run_t0: float | None = None

    def rig_time(self, host_t: float) -> float:
        """The rig's clock (s) at the host's ``time.perf_counter()`` time ``host_t``."""
        return float(np.interp(host_t, self.host, self.rig))


def _dropped_live_run(tmp_path, monkeypatch, **options):
    """A live run with the ball held H above the plate until the loop starts and let go at the rig's
    next step, the run ended RUN_S later on the rig's clock.

    Returns (records, the true impacts, the rig time of the drop, the rig's clock)."""
    rig = load_rig()
    go, clock, dropped = threading.Event(), _RigClock(), []
    run = Pipeline.run

    def run_from_the_drop(self, *args, stop=None, **kwargs):
        def stop_after_the_drop(rec, obs):
            why = stop(rec, obs) if stop is not None else None
            if why is None and dropped and clock.rig[-1] > dropped[0] + RUN_S:
                why = Stop(StopReason.DURATION, f"{RUN_S:g} s of rig time after the drop")
            return why

        go.set()
        try:
            return run(self, *args, stop=stop_after_the_drop, **kwargs)
        finally:  # the records' times are the host's receive times less the first one's, from the link's opening
            clock.run_t0 = self.source.t_open + self._t0

    monkeypatch.setattr(Pipeline, "run", run_from_the_drop)
    with VirtualRig(rig, start_xy=(0.0, 0.0), start_z=H, path=str(tmp_path / "tty"), out=io.StringIO()) as vr:
        step = vr.vf.on_step

        def step_and_drop(t, positions):  # the rig thread
            step(t, positions)
            clock.host.append(time.perf_counter())  # the link's clock
            clock.rig.append(t)
            if not go.is_set():
                vr.sim.place(0.0, 0.0, H)  # held at rest, H above the plate's centre
            elif not dropped:
                dropped.append(t)  # and let go

        vr.vf.on_step = step_and_drop
        # the host's own cap, far beyond the rig's 2 s however busy the machine
        report = balance(BalanceOptions(mode="live", port=vr.path, duration_s=30.0, progress=False, **options))
        impacts = vr.sim.impacts
        assert vr.vf.error is None, vr.vf.error
    assert report.result.stop.reason == StopReason.DURATION, report.result.stop
    assert dropped and clock.run_t0 is not None
    return report.result.records, impacts, dropped[0], clock


def test_live_with_a_camera_mapping_estimates_the_height(tmp_path, monkeypatch, nominal_calibration):
    records, impacts, t_drop, clock = _dropped_live_run(tmp_path, monkeypatch, calibration=str(nominal_calibration))
    e = load_rig().ball.restitution
    assert len(impacts) >= 3 and impacts[0].approach == pytest.approx((2 * G * H) ** 0.5, rel=0.02)
    states = [r.est for r in records if r.est is not None and r.est.valid]
    n, apexes = estimated_hops(states)
    assert n >= 1 and apexes, "the estimate never left the plate"
    # the first hop the loop sees is at most the drop itself, and well above a rolling ball's noise
    assert 0.005 < max(apexes) <= H + 0.015  # 0.015: one pixel of Pixy2 width in height at this range
    assert max(apexes) >= e ** 4 * H - 0.015
    # the true ball rolls from its last impact on (a rebound below the rest speed, some 0.9 s after the
    # drop): 0.5 s later on the rig's clock so does the estimate, within a pixel's worth of height
    assert impacts[-1].rolls
    settle = impacts[-1].t + 0.5
    settled = [r.est for r in records if r.est is not None and r.est.valid
               and clock.rig_time(clock.run_t0 + r.t_cmd) > settle]
    assert settled, f"the run ended {clock.rig[-1] - t_drop:.2f} s after the drop on the rig's clock"
    assert all(s.mode == "rolling" and abs(s.z) < 0.015 for s in settled)


def test_live_with_the_paper_linear_map_stays_flat(tmp_path, monkeypatch):
    records, impacts, _, _ = _dropped_live_run(tmp_path, monkeypatch, mapping="paper-linear", uncalibrated=True)
    assert len(impacts) >= 3  # the ball did bounce
    states = [r.est for r in records if r.est is not None and r.est.valid]
    assert states and all(s.mode != "flight" and s.z == 0.0 for s in states)
