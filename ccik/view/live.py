"""`ccik track --view`: stream a tracking run to a Viewer as it runs, in real time."""

from __future__ import annotations

import time

import numpy as np

MAX_DRAW_RATE = 60.0  # [Hz]: the most scene updates per second the stream sends


class LivePlant:
    """A plant that draws what it measures. ccik.control.track evaluates the plant once per
    control step (plant.fk(q_k)), so this wrapper shows each q_k and paces the run to the
    trajectory's clock (one dt of wall time per step), drawing at most MAX_DRAW_RATE times per
    second. Everything else is the wrapped plant's (its name and options in the summary)."""

    def __init__(self, plant, viewer, dt: float, realtime: bool = True):
        self._plant, self.viewer, self.dt, self.realtime = plant, viewer, float(dt), realtime
        self._t0 = None
        self._k = 0
        self._last = -1.0
        self.draws = 0
        self._tips: list = []

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def fk(self, q, *args, **kwargs):
        T = self._plant.fk(q, *args, **kwargs)
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        self._k += 1
        self._tips.append(T[:3, 3].copy())
        if now - self._last >= 1.0 / MAX_DRAW_RATE:
            self._last = now
            self.viewer.show(np.asarray(q, float))
            self.viewer.trail(np.array(self._tips))
            self.draws += 1
        if self.realtime:
            wait = self._t0 + self._k * self.dt - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        return T
