"""
The delayed fusion horizon: buffered samples released in stamp order, a fixed lag behind.

Real sensors are not stamped at the IMU's instant and arrive late (a radar altimeter or
a magnetometer on a slow bus tens of milliseconds after its stamp). The estimator
therefore runs its filter on a *fusion horizon* a configured lag (``timing.fusion_lag_s``)
behind the newest IMU sample, the design of PX4's EKF2: every sample is buffered as it
arrives, and the horizon releases IMU interval ``(t_{k-1}, t_k]`` with every aiding sample
stamped inside it once the newest IMU stamp has reached ``t_k + lag``. Whatever the order
in which samples arrive within the lag, the same stamps are released in the same
intervals, so the filter's result depends on the stamps alone: live and in replay alike.
An aiding sample stamped at or before the horizon's time when it arrives can no longer be
fused in order: it is rejected as ``late`` and counted, never fused out of order.

Stamps. Each aiding sample's stamp is shifted by its sensor's ``timing.<sensor>_stamp_
offset_s`` on arrival (a driver that stamps on reception, 30 ms after the measurement,
takes -0.03). A sample stamped more than ``timing.max_stamp_lead_s`` after the newest IMU
sample is implausible (a clock glitch) and rejected without touching any bookkeeping, so
one bad stamp never latches a sensor out.

IMU time jumps. An IMU sample more than ``max_imu_gap_s`` from the IMU stream, forward or
back, is held as the candidate of a new time base and rejected; when :data:`JUMP_CONFIRM`
consecutive samples confirm it (each within the gap of the one before), the jump is real
(an outage, a bag loop, a simulator restart, ``/clock`` going back): :meth:`push_imu`
reports it and the estimator resets cleanly. A lone sample far off is a glitch: it stays
rejected and the stream goes on.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
import heapq
import itertools
import math

from .samples import ImuSample, Sample

__all__ = ['FusionHorizon', 'Interval', 'JUMP_CONFIRM', 'TimeJump']

#: Consecutive IMU samples that confirm a new time base.
JUMP_CONFIRM = 3
#: At most this many aiding samples wait in the buffer (the oldest go first).
_AIDING_CAPACITY = 4000
#: Slack of the horizon's comparison of stamps, s.
_STAMP_SLACK_S = 1e-6
#: At most this many IMU samples wait (seconds of 100 Hz data beyond any sane lag).
_IMU_CAPACITY = 2000


@dataclass(frozen=True)
class Interval:
    """
    One IMU interval released by the horizon.

    Attributes
    ----------
    imu
        The IMU sample that ends the interval (zero-order hold over it, eq. 44).
    previous
        The IMU sample that starts it, or None for the first sample of a time base.
    measurements
        ``(sensor, sample)`` of every aiding sample stamped in ``(previous, imu]``, by stamp
        (the stamps already carry their sensor's offset).

    """

    imu: ImuSample
    previous: ImuSample | None
    measurements: tuple[tuple[str, Sample], ...]


@dataclass(frozen=True)
class TimeJump:
    """A confirmed jump of the IMU stamps (s, positive forward) and the samples after it."""

    jump_s: float
    samples: tuple[ImuSample, ...]


class FusionHorizon:
    """
    Buffers of the samples not yet fused, released in stamp order a lag behind the IMU.

    Parameters
    ----------
    lag_s
        How far the horizon runs behind the newest IMU stamp, s.
    offsets_s
        Sensor -> offset added to each of its stamps, s.
    max_gap_s
        IMU stamps further than this from the stream are a jump (see the module notes).
    max_lead_s
        Aiding samples stamped further than this after the newest IMU are implausible.

    """

    def __init__(self, lag_s: float, offsets_s: Mapping[str, float], max_gap_s: float,
                 max_lead_s: float) -> None:
        self.lag_s = float(lag_s)
        self.offsets_s = dict(offsets_s)
        self.max_gap_s = float(max_gap_s)
        self.max_lead_s = float(max_lead_s)
        self.dropped = 0
        self._seq = itertools.count()
        self.clear()

    def clear(self) -> None:
        """Forget every buffered sample and the horizon's time (a new time base)."""
        self._imu: deque[ImuSample] = deque()
        self._aiding: list[tuple[float, int, str, Sample]] = []
        self._buffered: set[tuple[str, float]] = set()
        self._last_released: dict[str, float] = {}
        self._candidates: list[ImuSample] = []
        self.newest_imu: ImuSample | None = None
        self.released_imu: ImuSample | None = None

    @property
    def time_s(self) -> float:
        """Stamp up to which samples were released (-inf before the first)."""
        return self.released_imu.stamp_s if self.released_imu is not None else -math.inf

    def pending_imu(self) -> tuple[ImuSample, ...]:
        """Return the buffered IMU samples after the horizon, oldest first."""
        return tuple(self._imu)

    # -- input ----------------------------------------------------------------------------
    def continues_imu(self, stamp_s: float) -> bool:
        """
        Whether an IMU sample at ``stamp_s`` s would be buffered as the stream's next.

        Not a duplicate, out of order or a time jump's candidate (:meth:`push_imu`).
        """
        newest = self.newest_imu
        return newest is None or 0.0 < stamp_s - newest.stamp_s <= self.max_gap_s

    def push_imu(self, sample: ImuSample) -> str | TimeJump | None:
        """
        Buffer an IMU sample; return None, a reject reason, or a confirmed :class:`TimeJump`.

        On a jump the buffers are cleared and the confirming samples start the new base.
        """
        newest = self.newest_imu
        if newest is not None:
            ahead = sample.stamp_s - newest.stamp_s
            if ahead == 0.0:
                return 'duplicate stamp'
            if -self.max_gap_s <= ahead < 0.0:
                return 'out of order'
            if ahead > self.max_gap_s or ahead < -self.max_gap_s:
                return self._candidate(sample, ahead)
        self._candidates.clear()
        self._append_imu(sample)
        return None

    def _candidate(self, sample: ImuSample, ahead_s: float) -> str | TimeJump:
        c = self._candidates
        if c and not 0.0 < sample.stamp_s - c[-1].stamp_s <= self.max_gap_s:
            c.clear()
        c.append(sample)
        if len(c) < JUMP_CONFIRM:
            return 'stamp jump (unconfirmed)'
        jump = TimeJump(c[0].stamp_s - self.newest_imu.stamp_s, tuple(c))
        self.clear()
        for s in jump.samples:
            self._append_imu(s)
        return jump

    def _append_imu(self, sample: ImuSample) -> None:
        if len(self._imu) >= _IMU_CAPACITY:
            self.released_imu = self._imu.popleft()
            self.dropped += 1
        self._imu.append(sample)
        self.newest_imu = sample

    def push(self, sensor: str, sample: Sample) -> str | None:
        """Buffer an aiding sample (offset applied); return None or the reject reason."""
        offset = self.offsets_s.get(sensor, 0.0)
        if offset:
            sample = replace(sample, stamp_s=sample.stamp_s + offset)
        stamp = sample.stamp_s
        if self.newest_imu is not None and stamp > self.newest_imu.stamp_s + self.max_lead_s:
            return 'implausible stamp (ahead of the IMU)'
        if stamp <= self.time_s:
            return 'late'
        key = (sensor, stamp)
        if key in self._buffered or self._last_released.get(sensor) == stamp:
            return 'duplicate stamp'
        if len(self._aiding) >= _AIDING_CAPACITY:
            _, _, old_sensor, old = heapq.heappop(self._aiding)
            self._buffered.discard((old_sensor, old.stamp_s))
            self.dropped += 1
        heapq.heappush(self._aiding, (stamp, next(self._seq), sensor, sample))
        self._buffered.add(key)
        return None

    # -- output ---------------------------------------------------------------------------
    def due(self) -> Iterator[Interval]:
        """
        Release, oldest first, every IMU interval that the horizon has reached.

        Interval ``(t_{k-1}, t_k]`` is due once the newest IMU stamp is at least
        ``t_k + lag``. Aiding samples stamped before the first IMU sample of a time base
        are released with it.
        """
        # 1 us of slack: float seconds would make a lag of whole periods release a step
        # late or early depending on rounding.
        while self._imu and (self._imu[0].stamp_s
                             <= self.newest_imu.stamp_s - self.lag_s + _STAMP_SLACK_S):
            imu = self._imu.popleft()
            measurements = []
            aiding = self._aiding
            while aiding and aiding[0][0] <= imu.stamp_s:
                _, _, sensor, sample = heapq.heappop(aiding)
                self._buffered.discard((sensor, sample.stamp_s))
                self._last_released[sensor] = sample.stamp_s
                measurements.append((sensor, sample))
            previous = self.released_imu
            self.released_imu = imu
            yield Interval(imu, previous, tuple(measurements))
