"""The figures ``track`` prints so two runs (or two tunings) can be compared.

Detection rate, dropouts (runs of frames without the ball), the jitter of a
ball at rest (from the detections alone: windows where the centre moves less
than ``rest_px``), and, when the data has ground truth, the centre error
against it and the false detections on frames without a visible ball.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class TrackRow:
    frame: int
    t: float
    pixel: tuple[float, float] | None
    xy_mm: tuple[float, float] | None = None
    truth: dict | None = None
    est_mm: tuple[float, float] | None = None  # the Kalman estimate, when track runs one


@dataclass
class TrackSummary:
    frames: int = 0
    detected: int = 0
    skipped: int = 0
    dropouts: int = 0
    longest_dropout: int = 0
    rest_frames: int = 0
    jitter_px: float | None = None
    jitter_mm: float | None = None
    truth_frames: int = 0  # frames with a fully visible ball in the truth
    truth_detected: int = 0
    false_detections: int = 0
    no_ball_frames: int = 0
    rms_px: float | None = None
    max_px: float | None = None
    rms_mm: float | None = None
    est_jitter_mm: float | None = None  # the estimate's jitter over the same rest windows
    est_rms_mm: float | None = None  # the estimate against the truth
    extra: dict = field(default_factory=dict)

    @property
    def detection_rate(self) -> float | None:
        return self.detected / self.frames if self.frames else None

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "extra"}
        d["detection_rate"] = self.detection_rate
        d.update(self.extra)
        return d

    def lines(self) -> list[str]:
        def f(v, unit="", digits=3):
            return "n/a" if v is None else f"{v:.{digits}f}{unit}"

        rate = self.detection_rate
        out = [f"frames {self.frames}   detected {self.detected} ({f(rate * 100 if rate is not None else None, '%', 2)})"
               f"   skipped (unreadable) {self.skipped}",
               f"dropouts {self.dropouts} (longest {self.longest_dropout} frames)"]
        if self.rest_frames:
            out.append(f"jitter at rest {f(self.jitter_px, ' px')} rms"
                       + (f" / {f(self.jitter_mm, ' mm')}" if self.jitter_mm is not None else "")
                       + f" over {self.rest_frames} frames")
        else:
            out.append("jitter at rest: n/a (the ball is never at rest)")
        if self.est_jitter_mm is not None or self.est_rms_mm is not None:
            out.append(f"estimator: jitter at rest {f(self.est_jitter_mm, ' mm')} rms"
                       + (f", vs truth rms {f(self.est_rms_mm, ' mm', 2)}" if self.est_rms_mm is not None else ""))
        if self.truth_frames or self.no_ball_frames:
            tr = self.truth_detected / self.truth_frames if self.truth_frames else None
            out.append(f"truth: visible-ball frames {self.truth_frames}, detected "
                       f"{f(tr * 100 if tr is not None else None, '%', 2)}; no-ball frames {self.no_ball_frames}, "
                       f"false detections {self.false_detections}")
            out.append(f"accuracy vs truth: rms {f(self.rms_px, ' px')}, max {f(self.max_px, ' px')}"
                       + (f", rms {f(self.rms_mm, ' mm', 2)} on the plate" if self.rms_mm is not None else ""))
        return out


def row_of(rec) -> TrackRow:
    """A pipeline record in the terms the summary uses (pixels, mm)."""
    est = rec.est
    return TrackRow(rec.frame, rec.t, (rec.u, rec.v) if rec.seen else None,
                    (rec.x_meas * 1000.0, rec.y_meas * 1000.0) if rec.measured else None, rec.truth,
                    (est.x * 1000.0, est.y * 1000.0) if est is not None and est.valid else None)


def summarize_records(records, fps: float | None, skipped: int = 0) -> TrackSummary:
    """The summary of a pipeline run's records."""
    return summarize([row_of(r) for r in records], fps, skipped=skipped)


def summarize(rows: list[TrackRow], fps: float | None, skipped: int = 0, rest_px: float = 2.0,
              rest_window_s: float = 0.5) -> TrackSummary:
    s = TrackSummary(frames=len(rows), skipped=skipped)
    detected = np.array([r.pixel is not None for r in rows], bool)
    s.detected = int(detected.sum())
    # dropouts: maximal runs of missed frames once the ball has been seen
    run = 0
    seen = False
    for d in detected:
        if d:
            if seen and run:
                s.dropouts += 1
                s.longest_dropout = max(s.longest_dropout, run)
            seen, run = True, 0
        elif seen:
            run += 1
    if seen and run:
        s.dropouts += 1
        s.longest_dropout = max(s.longest_dropout, run)
    _jitter(s, rows, fps, rest_px, rest_window_s)
    _truth(s, rows)
    return s


def _jitter(s: TrackSummary, rows, fps, rest_px, rest_window_s) -> None:
    n = max(5, int(round((fps or 30.0) * rest_window_s)))
    dev_px: list[float] = []
    dev_mm: list[float] = []
    dev_est: list[float] = []
    for start in range(0, len(rows) - n + 1, n):
        win = rows[start:start + n]
        if any(r.pixel is None for r in win):
            continue
        uv = np.array([r.pixel for r in win])
        if np.ptp(uv[:, 0]) > rest_px or np.ptp(uv[:, 1]) > rest_px:
            continue
        dev_px.extend(np.sum((uv - uv.mean(0)) ** 2, 1))
        if all(r.xy_mm is not None for r in win):
            xy = np.array([r.xy_mm for r in win])
            dev_mm.extend(np.sum((xy - xy.mean(0)) ** 2, 1))
        if all(r.est_mm is not None for r in win):
            est = np.array([r.est_mm for r in win])
            dev_est.extend(np.sum((est - est.mean(0)) ** 2, 1))
        s.rest_frames += n
    if dev_px:
        s.jitter_px = math.sqrt(float(np.mean(dev_px)))
    if dev_mm:
        s.jitter_mm = math.sqrt(float(np.mean(dev_mm)))
    if dev_est:
        s.est_jitter_mm = math.sqrt(float(np.mean(dev_est)))


def normalise_truth(t: dict | None) -> dict | None:
    """The renderer's truth as is; the simulated Pixy2's (``u, v`` px, ``x, y`` m, ``lost``) in the same terms."""
    if not t or "visible" in t:
        return t
    if "u" in t or "x" in t:
        seen = t.get("u") is not None and t.get("v") is not None and not t.get("lost", False)
        out = {"ball": not t.get("lost", False), "visible": seen,
               "visible_fraction": 1.0 if seen else 0.0}
        if seen:
            out.update(u_px=float(t["u"]), v_px=float(t["v"]))
        if t.get("x") is not None and t.get("y") is not None:
            out.update(x_mm=float(t["x"]) * 1000.0, y_mm=float(t["y"]) * 1000.0)
        return out
    return t


def _truth(s: TrackSummary, rows) -> None:
    err_px: list[float] = []
    err_mm: list[float] = []
    err_est: list[float] = []
    for r in rows:
        t = normalise_truth(r.truth)
        if not t:
            continue
        if t.get("visible"):
            s.truth_frames += 1
            if r.pixel is not None and t.get("u_px") is not None:
                s.truth_detected += 1
                err_px.append(math.hypot(r.pixel[0] - t["u_px"], r.pixel[1] - t["v_px"]))
                if r.xy_mm is not None and t.get("x_mm") is not None:
                    err_mm.append(math.hypot(r.xy_mm[0] - t["x_mm"], r.xy_mm[1] - t["y_mm"]))
            if r.est_mm is not None and t.get("x_mm") is not None:
                err_est.append(math.hypot(r.est_mm[0] - t["x_mm"], r.est_mm[1] - t["y_mm"]))
        elif not t.get("ball", True) or t.get("visible_fraction", 1.0) == 0.0:
            s.no_ball_frames += 1
            s.false_detections += int(r.pixel is not None)
    if err_px:
        s.rms_px = math.sqrt(float(np.mean(np.square(err_px))))
        s.max_px = float(np.max(err_px))
    if err_mm:
        s.rms_mm = math.sqrt(float(np.mean(np.square(err_mm))))
    if err_est:
        s.est_rms_mm = math.sqrt(float(np.mean(np.square(err_est))))
