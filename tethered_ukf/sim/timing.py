"""
Sensor timing: when each sample is taken, when it is delivered, and which are lost.

Real drivers do not sample every sensor at the IMU's instant nor deliver it at once. Per
sensor (``timing.<sensor>.*`` of :data:`~tethered_ukf.sim.parameters.SIM_PARAMS`),
sample ``k`` of a sensor at rate ``r`` is taken at

    ``t_k = k / r + phase + u_k``,  ``u_k ~ U(-jitter, +jitter)``

(clamped to the run: a first or last sample that would fall outside it is taken at its
edge), its header stamp is ``t_k`` (whole nanoseconds) and its value the truth at
``t_k``; it is delivered (bag log time, ``sim_node`` publication) at
``t_k + delay + v_k``, ``v_k ~ U(-delay_jitter, +delay_jitter)``, unless it is dropped
(probability ``drop_probability``). Jitters below half a period keep each sensor's
samples in order, both in stamp and in delivery.

The draws come from their own random streams (one per sensor and purpose, spawned from
the seed after every other stream), in fixed-size blocks, so turning timing on does not
change any noise draw and the schedule does not depend on the simulation's batch size.
A dropped sample still draws its noise, so the samples that are kept read exactly what
they would without drops.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
import heapq
import itertools
from typing import Any

import numpy as np

from tethered_ukf.sim.parameters import TIMED_SENSORS

__all__ = ['DeliveryQueue', 'Samples', 'Schedule', 'SensorTiming', 'TIMED_SENSORS']

_BLOCK = 1024   # samples drawn at a time; fixed, so draws never depend on batching


@dataclass(frozen=True)
class SensorTiming:
    """
    One sensor's timing, SI units (see the module docstring).

    ``jitter_s`` and ``delay_jitter_s`` are half-widths of uniform distributions.
    """

    phase_s: float = 0.0
    jitter_s: float = 0.0
    delay_s: float = 0.0
    delay_jitter_s: float = 0.0
    drop_probability: float = 0.0

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any], sensor: str) -> SensorTiming:
        """
        Read ``timing.<sensor>.*`` from validated simulator parameters.

        Parameters
        ----------
        p
            Dotted parameter name -> value.
        sensor
            A name of :data:`TIMED_SENSORS`.

        Returns
        -------
        SensorTiming
            The timing (the IMU's phase is always 0: it defines the grid).

        """
        prefix = f'timing.{sensor}.'
        return cls(float(p.get(prefix + 'phase_s', 0.0)), float(p[prefix + 'jitter_s']),
                   float(p[prefix + 'delay_s']), float(p[prefix + 'delay_jitter_s']),
                   float(p[prefix + 'drop_probability']))

    @property
    def exact(self) -> bool:
        """Return True when every sample is on the grid, delivered at its stamp, kept."""
        return not (self.phase_s or self.jitter_s or self.delay_s or self.delay_jitter_s
                    or self.drop_probability)


@dataclass(frozen=True)
class Samples:
    """
    Consecutive samples of one sensor.

    ``time_ns``: sampling instants from the run's start (the stamp minus the epoch);
    ``delay_ns``: delivery delay of each; ``kept``: False for a dropped sample.
    """

    time_ns: np.ndarray
    delay_ns: np.ndarray
    kept: np.ndarray

    def __len__(self) -> int:
        """Count the samples."""
        return len(self.time_ns)

    def split(self, end_ns: int) -> tuple[Samples, Samples]:
        """Return the samples before ``end_ns`` and the rest."""
        i = int(np.searchsorted(self.time_ns, end_ns, side='left'))
        return (Samples(self.time_ns[:i], self.delay_ns[:i], self.kept[:i]),
                Samples(self.time_ns[i:], self.delay_ns[i:], self.kept[i:]))

    @staticmethod
    def join(parts: Iterable[Samples]) -> Samples:
        """Concatenate consecutive samples."""
        parts = list(parts)
        return Samples(*(np.concatenate([getattr(p, f) for p in parts])
                         for f in ('time_ns', 'delay_ns', 'kept')))


class Schedule:
    """
    The sampling instants, delays and drops of one sensor over a run, drawn lazily.

    Parameters
    ----------
    timing
        The sensor's timing.
    period_ns
        Its sampling period, ns.
    end_ns
        Length of the run, ns: samples are taken in ``[0, end_ns)``.
    seed
        The sensor's own seed sequence (three streams are spawned from it: jitter, delay,
        drop).

    """

    def __init__(self, timing: SensorTiming, period_ns: int, end_ns: int,
                 seed: np.random.SeedSequence) -> None:
        self.timing = timing
        self.period_ns = int(period_ns)
        self.end_ns = int(end_ns)
        self.phase_ns = round(timing.phase_s * 1e9)
        self._jitter, self._delay, self._drop = (np.random.default_rng(s)
                                                 for s in seed.spawn(3))
        self._next_k = 0
        self._pending = Samples(np.empty(0, np.int64), np.empty(0, np.int64),
                                np.empty(0, bool))

    @property
    def count(self) -> int:
        """Count the samples taken over the whole run (dropped ones included)."""
        return len(range(self.phase_ns, self.end_ns, self.period_ns))

    def _draw_block(self) -> Samples:
        t = self.timing
        k = np.arange(self._next_k, self._next_k + _BLOCK, dtype=np.int64)
        self._next_k += _BLOCK
        # Draw whole blocks whatever is used, so the streams advance the same way always.
        jitter = self._jitter.uniform(-t.jitter_s, t.jitter_s, _BLOCK) if t.jitter_s else 0.0
        delay = t.delay_s + (self._delay.uniform(-t.delay_jitter_s, t.delay_jitter_s, _BLOCK)
                             if t.delay_jitter_s else 0.0)
        kept = (self._drop.random(_BLOCK) >= t.drop_probability if t.drop_probability
                else np.ones(_BLOCK, bool))
        nominal = k * self.period_ns + self.phase_ns
        inside = nominal < self.end_ns
        time_ns = np.clip(nominal + np.round(np.multiply(jitter, 1e9)).astype(np.int64),
                          0, self.end_ns - 1)
        delay_ns = np.broadcast_to(np.round(np.multiply(delay, 1e9)).astype(np.int64),
                                   (_BLOCK,))
        return Samples(time_ns[inside], delay_ns[inside].copy(), kept[inside])

    def take_before(self, end_ns: int) -> Samples:
        """
        Return the next samples taken before ``end_ns`` (ns from the run's start).

        Parameters
        ----------
        end_ns
            Exclusive bound; successive calls must not decrease it.

        Returns
        -------
        Samples
            Those not returned yet, in order.

        """
        parts = [self._pending]
        while (self._next_k * self.period_ns + self.phase_ns < self.end_ns
               and (len(parts[-1]) == 0 or parts[-1].time_ns[-1] < end_ns)):
            parts.append(self._draw_block())
        now, self._pending = Samples.join(parts).split(end_ns)
        return now


class DeliveryQueue:
    """
    A reorder buffer: messages go in as they are simulated and out in delivery order.

    Messages with equal delivery times leave in the order they came in, so with every
    delay at 0 the output order is the input order.
    """

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, Any]] = []
        self._counter = itertools.count()

    def __len__(self) -> int:
        """Count the messages waiting."""
        return len(self._heap)

    def push(self, delivery_ns: int, item: Any) -> None:
        """Queue ``item`` for delivery at ``delivery_ns``."""
        heapq.heappush(self._heap, (int(delivery_ns), next(self._counter), item))

    def pop_before(self, end_ns: int | None = None) -> Iterator[tuple[int, Any]]:
        """
        Take the messages due before ``end_ns`` (all when None), in delivery order.

        Yields
        ------
        tuple
            ``(delivery_ns, item)``.

        """
        heap = self._heap
        while heap and (end_ns is None or heap[0][0] < end_ns):
            delivery, _, item = heapq.heappop(heap)
            yield delivery, item
