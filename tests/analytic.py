"""Closed-form trajectories used as independent truth in the tests."""

from __future__ import annotations

import numpy as np


class Lissajous:
    """``sigma(t) = c + a * sin(w t + phi)`` per axis, with exact derivatives of every order."""

    n_dims = 3

    def __init__(self, amplitude=(1.0, 0.5, 0.2), omega=(0.6, 1.2, 0.9), phase=(0.0, 0.0, 0.5),
                 centre=(0.0, 0.0, -2.0), duration=20.0):
        self.a = np.asarray(amplitude, float)
        self.w = np.asarray(omega, float)
        self.phi = np.asarray(phase, float)
        self.c = np.asarray(centre, float)
        self.duration = float(duration)

    def derivatives(self, t, max_order):
        t = np.asarray(t, float)[..., None]
        out = []
        for k in range(max_order + 1):
            val = self.a * self.w**k * np.sin(self.w * t + self.phi + k * np.pi / 2)
            out.append(val + (self.c if k == 0 else 0.0))
        return np.stack(out)


class Hover:
    """Constant position."""

    n_dims = 3
    duration = 0.0

    def __init__(self, position=(0.0, 0.0, -2.0)):
        self.p = np.asarray(position, float)

    def derivatives(self, t, max_order):
        t = np.asarray(t, float)
        out = np.zeros((max_order + 1,) + t.shape + (3,))
        out[0] = self.p
        return out
