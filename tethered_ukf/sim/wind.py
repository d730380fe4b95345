"""
Wind: a constant air velocity plus seeded gusts.

The gusts are a sum of sinusoids per world axis whose amplitudes follow a first-order
(Ornstein-Uhlenbeck-like) spectrum with correlation time ``tau``. Unlike a white-noise
driven filter, this is a smooth, deterministic function of time, so the RK4 integrator
can evaluate it at its half steps and the result does not depend on the step size.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ['Wind']

_COMPONENTS = 24


class Wind:
    """
    Air velocity in the world frame (ENU), m/s, as a function of time.

    Parameters
    ----------
    mean_m_s
        Constant wind, world ENU.
    gust_std_m_s
        Standard deviation of the gusts per axis (0: none).
    time_constant_s
        Correlation time of the gusts.
    rng
        Generator for the gust frequencies and phases (seeded by the caller).

    """

    def __init__(self, mean_m_s: Any, gust_std_m_s: Any = (0.0, 0.0, 0.0),
                 time_constant_s: float = 3.0, rng: np.random.Generator | None = None) -> None:
        self.mean_m_s = np.asarray(mean_m_s, dtype=float).reshape(3)
        self.gust_std_m_s = np.asarray(gust_std_m_s, dtype=float).reshape(3)
        self.time_constant_s = float(time_constant_s)
        self.calm = not self.mean_m_s.any() and not self.gust_std_m_s.any()
        self._gusty = bool(self.gust_std_m_s.any())
        rng = rng if rng is not None else np.random.default_rng(0)
        # Frequencies log-spaced around the corner 1/(2 pi tau), jittered; the power of
        # each follows 1/(1 + (2 pi f tau)^2) times its bandwidth share, normalised so
        # the sum has the requested standard deviation (a sinusoid of amplitude a has
        # variance a^2/2).
        corner = 1.0 / (2.0 * math.pi * self.time_constant_s)
        edges = np.geomspace(corner / 30.0, corner * 30.0, _COMPONENTS + 1)
        freq = np.sqrt(edges[:-1] * edges[1:]) * np.exp(rng.uniform(-0.1, 0.1, (3, _COMPONENTS)))
        power = np.diff(edges) / (1.0 + (freq / corner) ** 2)
        power /= power.sum(axis=1, keepdims=True)
        self._omega = 2.0 * math.pi * freq
        self._amplitude = self.gust_std_m_s[:, None] * np.sqrt(2.0 * power)
        self._phase = rng.uniform(0.0, 2.0 * math.pi, (3, _COMPONENTS))
        self._mean = tuple(self.mean_m_s.tolist())
        self._last_t = math.nan
        self._last = self._mean

    def velocity(self, t: float) -> tuple[float, float, float]:
        """
        Air velocity at time ``t`` (s), world ENU, m/s, as plain floats.

        Parameters
        ----------
        t
            Simulation time in s.

        Returns
        -------
        tuple
            ``(east, north, up)`` in m/s.

        """
        if not self._gusty:
            return self._mean
        if t == self._last_t:
            # RK4 evaluates its two middle stages at the same time.
            return self._last
        gust = (self._amplitude * np.sin(self._omega * t + self._phase)).sum(axis=1)
        self._last_t = t
        self._last = (self._mean[0] + float(gust[0]), self._mean[1] + float(gust[1]),
                      self._mean[2] + float(gust[2]))
        return self._last

    def sample(self, t: Any) -> np.ndarray:
        """
        Air velocity at the times ``t`` (s), vectorised.

        Parameters
        ----------
        t
            Times in s, flattened to ``(n,)``.

        Returns
        -------
        numpy.ndarray
            ``(n, 3)`` world ENU, m/s.

        """
        t = np.asarray(t, dtype=float).reshape(-1)
        gust = np.einsum('ak,nak->na', self._amplitude,
                         np.sin(self._omega[None] * t[:, None, None] + self._phase[None]))
        return self.mean_m_s + gust
