"""The simulated rig seen by an ordinary camera: rendered frames through the OpenCV tracker.

The counterpart of :class:`ballplate.sim.SimPixy2` for the OpenCV path: frames
are exposed on the rig's clock (frame k at k / fps minus the latency, as the
Pixy2 model does), rendered by :class:`~ballplate.vision.render.RigRenderer` at
the true pose with the ball smeared by its true velocity over the exposure,
and tracked by :class:`~ballplate.vision.tracker.BallTracker`. The loop reads
it like any source, so ``balance`` can run the whole pipeline on pixels.
"""

from __future__ import annotations

import math

from ..observation import Observation
from .render import RenderOptions, RigRenderer
from .tracker import BallTracker


class SimOpenCVCamera:
    """``read()`` -> the next rendered and tracked frame of a :class:`ballplate.sim.SimRig`."""

    def __init__(self, sim, renderer: RigRenderer | None = None, tracker: BallTracker | None = None,
                 seed: int = 1, keep_frames: bool = True):
        self.sim = sim
        rig = sim.rig
        self.renderer = renderer or RigRenderer(rig, options=RenderOptions(exposure_s=0.5 / rig.camera.fps,
                                                                           blur_samples=3),
                                                seed=seed)
        self.tracker = tracker or BallTracker()
        self.frame_period = rig.camera.frame_period
        self.latency = sim.params.latency_frames * self.frame_period
        self.keep_frames = keep_frames
        self.width, self.height = self.renderer.camera.width, self.renderer.camera.height
        self._k = int(math.floor(sim.t / self.frame_period + 1e-9))
        self._captures: dict[int, tuple] = {}
        self.frames_skipped = 0
        self._schedule(self._k + 1)

    def open(self) -> "SimOpenCVCamera":
        return self

    def close(self) -> None:
        pass

    def __enter__(self) -> "SimOpenCVCamera":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def capture_time(self, k: int) -> float:
        return max(k * self.frame_period - self.latency, 0.0)

    def _schedule(self, k: int) -> None:
        def capture(sim, k=k) -> None:
            st = sim.state
            self._captures[k] = (sim.t, st.x, st.y, st.vx, st.vy, st.height, st.roll, st.pitch, st.lost)
            self._schedule(k + 1)

        self.sim.at(self.capture_time(k), capture)

    def read(self) -> Observation:
        """Advance the rig to the next frame's delivery, render it and track it."""
        sim = self.sim
        k = self._k + 1
        latest = int(math.floor(sim.t / self.frame_period + 1e-9))
        if latest > k:  # the caller fell behind: newest frame, as a real camera gives
            self.frames_skipped += latest - k
            for old in [j for j in self._captures if j < latest]:
                del self._captures[old]
            k = latest
        self._k = k
        t_k = k * self.frame_period
        sim.advance_to(max(t_k, sim.t))
        t_c, x, y, vx, vy, height, roll, pitch, lost = self._captures.pop(k)
        ball = None if lost else (x, y)
        frame, truth = self.renderer.render(ball, (height, roll, pitch), (vx, vy))
        truth.update(x=x, y=y, height=height, roll=roll, pitch=pitch, lost=lost)
        obs = Observation(t=t_c, frame_index=k - 1, pixel=None, frame=frame, truth=truth, received_t=t_k)
        self.tracker.process(obs)
        if not self.keep_frames:
            obs.frame = None
        return obs
