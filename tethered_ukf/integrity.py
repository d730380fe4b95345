"""
The integrity monitor: the status never says OK while the innovations say the estimate is wrong.

Every estimate carries a health level (``ok``, ``warn``, ``error``) and its reasons, from
what the filter saw over the last ``integrity.window_s``:

* per aiding sensor, the mean normalised innovation squared per degree of freedom of the
  measurements it predicted (fused or gated out): above ``integrity.nis_warn`` the
  measurements disagree with the filter (WARN), above ``integrity.nis_error`` the estimate
  is not to be trusted (ERROR). A consistent filter gives about 1 (less when the sensors
  are quieter than their noise settings);
* measurements rejected by an innovation gate in the window (WARN);
* a sensor not fused for longer than ``integrity.<sensor>_stale_s`` (WARN: the states it
  observes drift on the IMU alone);
* held events: an implausible IMU sample, a bias at its limit, a lock-out reset (WARN for
  one window after it);
* the first ``initialising_s`` after an initialisation (WARN: the biases are not observed
  yet);
* the IMU shaking more than its noise settings say (WARN, from
  :mod:`tethered_ukf.vibration_monitor`).

It returns to OK only when every window is consistent again. This is what the node's
``/diagnostics`` and the replay summary report (PX4 EKF2's innovation test ratios and
fault flags play the same role).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
import math

__all__ = ['Health', 'IntegrityMonitor', 'LEVELS']

#: The levels, least severe first.
LEVELS = ('ok', 'warn', 'error')


#: NIS per degree of freedom beyond which the running window sum is recomputed when the
#: value leaves the window (it would leave rounding of its own size behind).
_RUNNING_SUM_LIMIT = 1e6


@dataclass(frozen=True)
class Health:
    """A health level and the reasons for it, most severe first."""

    level: str
    reasons: tuple[str, ...]


class IntegrityMonitor:
    """
    Windowed innovation statistics per sensor and held events (see the module notes).

    Parameters
    ----------
    window_s
        Length of the windows, s.
    nis_warn, nis_error
        Thresholds of the mean NIS per degree of freedom.
    stale_s
        Sensor -> how long without a fused measurement is a warning, s.

    """

    def __init__(self, window_s: float, nis_warn: float, nis_error: float,
                 stale_s: Mapping[str, float]) -> None:
        self.window_s = float(window_s)
        self.nis_warn = float(nis_warn)
        self.nis_error = float(nis_error)
        self.stale_s = dict(stale_s)
        self.clear()

    def clear(self) -> None:
        """Forget everything (a reset)."""
        self._nis: dict[str, deque[tuple[float, float]]] = {s: deque() for s in self.stale_s}
        # the running sum of each window's NIS: health() runs every tick, and summing a
        # window of 500 encoder values there cost more than the filter step's solves
        self._nis_sum: dict[str, float] = dict.fromkeys(self.stale_s, 0.0)
        self._gated: dict[str, deque[float]] = {s: deque() for s in self.stale_s}
        self._fused_s: dict[str, float] = {}
        self._held: dict[str, float] = {}
        self._started_s: float | None = None

    def start(self, stamp_s: float) -> None:
        """Note an initialisation: sensors count as stale from here."""
        self._started_s = stamp_s

    def predicted(self, sensor: str, stamp_s: float, nis_per_dof: float,
                  fused: bool) -> None:
        """Record one measurement's normalised innovation and whether it was fused."""
        self._nis[sensor].append((stamp_s, nis_per_dof))
        self._nis_sum[sensor] += nis_per_dof
        if fused:
            self._fused_s[sensor] = stamp_s
        else:
            self._gated[sensor].append(stamp_s)

    def gated(self, sensor: str) -> int:
        """Return how many of ``sensor``'s measurements the gate rejected in the window."""
        return len(self._gated.get(sensor, ()))

    def hold(self, reason: str, stamp_s: float) -> None:
        """Report ``reason`` as a warning for one window from ``stamp_s``."""
        self._held[reason] = stamp_s

    def health(self, stamp_s: float, initialising: bool, also: str | None = None) -> Health:
        """Return the health at ``stamp_s`` (the filter's time); ``also``: one more warning."""
        limit = stamp_s - self.window_s
        errors: list[str] = []
        warnings: list[str] = []
        for sensor, values in self._nis.items():
            total = self._nis_sum[sensor]
            exact = True
            while values and values[0][0] < limit:
                gone = values.popleft()[1]
                total -= gone
                # a huge (or non-finite) value leaving would take the sum's precision with
                # it: then the sum is taken again from the window
                exact = exact and abs(gone) < _RUNNING_SUM_LIMIT
            if not exact:
                total = math.fsum(v for _, v in values)
            elif not values:
                total = 0.0              # no rounding carried from one window to the next
            self._nis_sum[sensor] = total
            gated = self._gated[sensor]
            while gated and gated[0] < limit:
                gated.popleft()
            if values:
                mean = total / len(values)
                if mean > self.nis_warn:
                    # the text only when it is reported (this runs every tick)
                    text = (f'{sensor} NIS {mean:.1f} per degree of freedom over '
                            f'{self.window_s:g} s: the measurements disagree with the '
                            'estimate (its noise setting is too small, or the data is bad)')
                    (errors if mean > self.nis_error else warnings).append(text)
            if gated:
                warnings.append(f'{sensor}: {len(gated)} rejected by the innovation gate')
            since = self._fused_s.get(sensor, self._started_s)
            if since is not None and stamp_s - since > self.stale_s[sensor]:
                warnings.append(f'no {sensor} fused for {stamp_s - since:.1f} s')
        for reason, at in list(self._held.items()):
            if stamp_s - at > self.window_s:
                del self._held[reason]
            else:
                warnings.append(reason)
        if also is not None:
            warnings.append(also)
        if initialising:
            warnings.append('initialising')
        level = 'error' if errors else 'warn' if warnings else 'ok'
        return Health(level, tuple(errors + warnings))
