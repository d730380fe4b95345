"""
The start's window: its IMU samples, and the aiding and platform samples beside them.

A cold start averages the accelerometer over a window of IMU samples (0.5 s at 100 Hz,
``initial.accel_window_s``; README "The start"). The aiding samples of the same half
second say more than the last one of each: the encoders' slopes give the tether's rate,
and with it the vehicle's velocity relative to the anchor, which no IMU average can tell
(a vehicle on a deck underway moves with the deck, one holding its own position does
not; a winch reels in at rest). With ``initial.replay_window`` the estimator therefore
makes its first state at the window's FIRST IMU sample (the tilt of the window's mean,
turned into that sample's axes; each aiding sensor's sample nearest to it) and runs the
filter through the window's own samples up to its last, where the first estimate is
published as before. No sample is fused twice: the ones the first state is made of are
left out of the run.

This module keeps the samples and serves them in the run's order; the estimator steps.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .samples import ImuSample, PlatformSample, Sample

__all__ = ['KEEP_BEFORE_S', 'PERIOD_MARGIN', 'StartWindow', 'WindowStep']

#: How far before the window's first IMU sample its aiding samples are kept, s.
KEEP_BEFORE_S = 1.0
#: A first state's sample is within this many of its sensor's periods of the first IMU
#: sample: one is due within half a period, and the window after an IMU outage lacks the
#: outage's last samples (its first encoder sample 0.02 s after its first IMU sample at
#: 100 Hz); a sensor that resumes later (a quarter of a second and more) is refused.
PERIOD_MARGIN = 2.5


@dataclass(frozen=True)
class WindowStep:
    """One IMU interval of the window's run: its end sample, platform and aiding samples."""

    imu: ImuSample
    platform: PlatformSample | None
    aiding: list[tuple[str, Sample]]


class StartWindow:
    """
    The IMU samples of a cold start's window and the samples received beside them.

    Parameters
    ----------
    samples
        The window's length in IMU samples (``start_window_samples``).

    """

    def __init__(self, samples: int) -> None:
        self.imu: deque[ImuSample] = deque(maxlen=samples)
        self._platform: deque[PlatformSample | None] = deque(maxlen=samples)
        self._aiding: deque[tuple[str, Sample]] = deque()

    def __len__(self) -> int:
        """Return how many IMU samples the window holds."""
        return len(self.imu)

    @property
    def full(self) -> bool:
        """Whether the window holds its length of IMU samples."""
        return len(self.imu) == self.imu.maxlen

    def add(self, imu: ImuSample | None, platform: PlatformSample | None,
            aiding: Sequence[tuple[str, Sample]]) -> None:
        """
        Add an interval's samples.

        Its IMU sample (None for a held one, not a measurement), the platform sample
        current at it and its aiding samples.
        """
        if imu is not None:
            self.imu.append(imu)
            self._platform.append(platform)
        self._aiding.extend(aiding)
        # the first state takes each sensor's sample nearest to the window's first IMU
        # sample, which may be older than it (a 10 Hz sensor's by up to 0.1 s)
        if self.imu:
            oldest = self.imu[0].stamp_s - KEEP_BEFORE_S
            while self._aiding and self._aiding[0][1].stamp_s < oldest:
                self._aiding.popleft()

    def first_samples(self, sensors: Sequence[str]) -> dict[str, Sample]:
        """
        Return each sensor's sample nearest to the window's first IMU sample.

        Only a sample within one of its sensor's periods of it (:data:`PERIOD_MARGIN` times
        the median spacing of that sensor's kept samples) counts: the first state assumes
        its samples taken at that instant, and a sensor that resumed later in the window
        (a driver matched late, a restart after an outage) would start it from a sample
        half a window away. A sensor without such a sample is left out (the caller then
        starts the old way, from the latest samples).
        """
        first = self.imu[0].stamp_s
        stamps: dict[str, list[float]] = {}
        chosen: dict[str, Sample] = {}
        for sensor, sample in self._aiding:
            if sensor not in sensors:
                continue
            stamps.setdefault(sensor, []).append(sample.stamp_s)
            best = chosen.get(sensor)
            if best is None or abs(sample.stamp_s - first) < abs(best.stamp_s - first):
                chosen[sensor] = sample
        near = {}
        for sensor, sample in chosen.items():
            spacing = np.diff(np.sort(stamps[sensor]))
            spacing = spacing[spacing > 0.0]
            if len(spacing) and abs(sample.stamp_s - first) <= PERIOD_MARGIN * float(
                    np.median(spacing)):
                near[sensor] = sample
        return near

    def within(self, sensor: str) -> list[Sample]:
        """Return ``sensor``'s samples stamped within the window's IMU span, by stamp."""
        first, last = self.imu[0].stamp_s, self.imu[-1].stamp_s
        return sorted((sample for name, sample in self._aiding
                       if name == sensor and first <= sample.stamp_s <= last),
                      key=lambda sample: sample.stamp_s)

    def first_platform(self) -> PlatformSample | None:
        """
        Return the platform sample current at the window's first IMU sample.

        When no platform sample had come by then, the window's earliest one: the nearest in
        time to the first IMU sample (the latest would be up to a window's span later, a
        platform move's worth of velocity away). None without any.
        """
        return next((p for p in self._platform if p is not None), None)

    def steps(self, used: Iterable[Sample]) -> Iterator[WindowStep]:
        """
        Yield the window's intervals after its first IMU sample, in order.

        Each carries the aiding samples stamped in it, less the ones ``used`` (the first
        state's) and those stamped at or before the first IMU sample.
        """
        imu = list(self.imu)
        taken = {id(sample) for sample in used}
        pending = [(sensor, sample) for sensor, sample in self._aiding
                   if id(sample) not in taken and sample.stamp_s > imu[0].stamp_s]
        pending.sort(key=lambda item: item[1].stamp_s)
        k = 0
        for index in range(1, len(imu)):
            end = imu[index].stamp_s
            batch = []
            while k < len(pending) and pending[k][1].stamp_s <= end:
                batch.append(pending[k])
                k += 1
            yield WindowStep(imu[index], self._platform[index], batch)

    def clear(self) -> None:
        """Drop every sample (a reset)."""
        self.imu.clear()
        self._platform.clear()
        self._aiding.clear()
