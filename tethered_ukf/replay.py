"""
Offline replay: a rosbag2 bag through the estimator, deterministically, as fast as it goes.

The bag's input messages are fed to :class:`tethered_ukf.estimator.Estimator` in log-time
order (the order in which they arrived when recorded), by the same rule as the live node
(:func:`tethered_ukf.scheduling.feed`): one estimate per IMU sample, the fusion horizon
putting the other samples in stamp order. The estimates can be written to an MCAP bag
(``tethered_ukf/odom``, ``tethered_ukf/pose``, ``tethered_ukf/tether``, with ``/diagnostics``
and the NIS and innovations of :mod:`tethered_ukf.replay_diagnostics`, and ``/tf`` and
``/tf_static``: :mod:`tethered_ukf.bag.tf`), and when the bag
holds the simulator's truth they are scored against it (:mod:`tethered_ukf.evaluation`).

Memory does not follow the bag's length but for a few hundred bytes per estimate: the
estimates are written as they are made, and the result keeps only the arrays the scores
and figures read (:class:`tethered_ukf.evaluation.SeriesRecorder`, which takes the NEES
from each covariance as the estimate is made), unless ``keep_estimates`` asks for the
:class:`~tethered_ukf.estimator.Estimate` objects too (about 6 kB each).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
import contextlib
from dataclasses import dataclass, field
import math
import os
from pathlib import Path
import time
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from . import bag
from . import quaternion as quat
from .bag import cdr
from .bag.tf import odometry_transforms, TF_TOPIC, TfWriter
from .conversions import (estimate_cdr_with_tf, Frames,
                          INPUT_TOPIC_PARAMETERS, INPUT_TYPES, OUTPUT_TYPES)
from .estimator import Estimate, Estimator, EstimatorSettings, Event
from .evaluation import EstimateSeries, SeriesRecorder, TruthSeries
from .mounting import SampleConverter, sensor_transforms
from .output_dirs import WRITER_KEY
from .replay_diagnostics import ReplayDiagnostics
from .scheduling import feed

__all__ = ['REQUIRED_INPUTS', 'ReplayResult', 'TRUTH_TOPICS', 'input_topics', 'output_topics',
           'read_truth', 'replay']

#: Inputs a bag must have (but those switched off); ``platform`` only in ``known`` mode.
REQUIRED_INPUTS = ('imu', 'encoders', 'magnetometer', 'altimeter')
#: The simulator's truth topics (tethered_ukf.sim.topics).
TRUTH_TOPICS = {'tether': '/sim/truth/tether', 'odom': '/sim/truth/odom',
                'biases': '/sim/truth/biases'}
_BIAS_NAMES = tuple(f'{kind}_bias_{axis}' for kind in ('accel', 'gyro', 'mag')
                    for axis in 'xyz')
_TETHER_NAMES = ('tether_q1', 'tether_q2', 'tether_q3')


@dataclass
class ReplayResult:
    """
    What a replay produced.

    ``series`` holds the estimates as arrays (None when there is none); ``estimates`` the
    :class:`~tethered_ukf.estimator.Estimate` objects themselves only when the replay was
    asked to keep them (``keep_estimates=True``), else None.
    """

    estimates: list[Estimate] | None
    truth: TruthSeries | None
    accepted: Mapping[str, int]
    rejected: Mapping[tuple[str, str], int]
    counts: Mapping[str, int]
    events: list[Event]
    platform_motion: str
    wall_s: float
    data_s: float
    output: Path | None = None
    series: EstimateSeries | None = field(default=None, repr=False)
    #: What the bag reader skipped or salvaged (empty for a whole bag).
    problems: bag.ReadProblems = field(default_factory=bag.ReadProblems)
    #: The noise measured from the streams at the end (noise.adaptive), or None.
    measured_noise: Mapping[str, list[float] | None] | None = None

    def __post_init__(self) -> None:
        if self.estimates and self.series is None:
            self.series = EstimateSeries.from_estimates(self.estimates)

    @property
    def count(self) -> int:
        """Return the number of estimates."""
        return len(self.series) if self.series is not None else 0

    @property
    def speed(self) -> float:
        """Return the data seconds replayed per wall-clock second."""
        return self.data_s / self.wall_s if self.wall_s > 0 else math.inf


def input_topics(settings: EstimatorSettings) -> dict[str, str]:
    """Sensor -> fully qualified input topic, from the ``topics.*`` parameters."""
    return {sensor: bag.topic_name(settings.parameters[name])
            for sensor, name in INPUT_TOPIC_PARAMETERS.items()}


def read_truth(reader: bag.BagReader,
               joint_names: tuple[str, str] = _TETHER_NAMES[:2]) -> TruthSeries | None:
    """
    Read the simulator's truth topics, or None when the bag has none.

    The truth tether entries are the simulator's ``encoder_joint_names`` and
    ``tether_q3``: ``joint_names`` are those of q1, q2.

    Only the columns the scores use are kept, read message by message into arrays sized
    from the bag's counts, so an hour's truth takes about 32 MB (88 bytes a sample), not
    the many times that of its messages' records.
    """
    if not all(t in reader.topics for t in TRUTH_TOPICS.values()):
        return None
    # One pass over the three topics (the bag's chunks read once, not once a topic), a
    # block of a topic's messages at a time: most come as arrays of one layout.
    tether_names = (*joint_names, _TETHER_NAMES[2])
    tether_rows = _TruthRows(reader, TRUTH_TOPICS['tether'], 3,
                             lambda r: r.positions(tether_names),
                             lambda b: b.values[:, _joint_columns(b.record, tether_names)])
    odom_rows = _TruthRows(reader, TRUTH_TOPICS['odom'], 7, lambda r: (
        *r.orientation_wxyz, *r.linear_velocity_m_s), lambda b: b.values[:, _ODOM_COLUMNS])
    by_topic = {TRUTH_TOPICS['tether']: tether_rows, TRUTH_TOPICS['odom']: odom_rows}
    first = None
    for topic, block in reader.blocks({TRUTH_TOPICS['tether']: bag.JOINT_STATE,
                                       TRUTH_TOPICS['odom']: bag.ODOMETRY,
                                       TRUTH_TOPICS['biases']: bag.JOINT_STATE},
                                      size=_TRUTH_BLOCK):
        if topic in by_topic:
            by_topic[topic].add_block(block)
        elif first is None:
            # The constant drawn errors: the first message holds them all.
            first = block.record if isinstance(block, cdr.DoublesBlock) else \
                next(iter(block), None)
    tether_ns, tether = tether_rows.arrays()
    odom_ns, odom = odom_rows.arrays()
    if not len(tether_ns) or first is None:
        return None
    bias = first.positions(_BIAS_NAMES)
    if np.array_equal(tether_ns, odom_ns) and bool(np.all(tether_ns[1:] > tether_ns[:-1])):
        # The simulator's case: one odometry message per tether sample, in order. The truth
        # is kept in the buffers read, the velocity rotated into the odometry's own columns
        # (no copies: an hour's read peaks 32 MB lower and keeps 8 MB less).
        odom[:, 4:] = quat.rotate(odom[:, :4].T, odom[:, 4:].T).T
        return TruthSeries(stamp_s=tether_ns * 1e-9, tether=tether, quaternion=odom[:, :4],
                           velocity_enu_m_s=odom[:, 4:],
                           biases=np.broadcast_to(bias, (len(tether_ns), len(bias))))
    # Each tether sample with the odometry of its stamp (the last one, if repeated).
    order = np.argsort(odom_ns, kind='stable')
    sorted_ns = odom_ns[order]
    pos = np.searchsorted(sorted_ns, tether_ns, side='right') - 1
    paired = (pos >= 0) & (sorted_ns[np.maximum(pos, 0)] == tether_ns)
    rows = np.flatnonzero(paired)
    o = order[pos[paired]]
    q = odom[o, :4]
    velocity_enu = quat.rotate(q.T, odom[o, 4:].T).T
    # The biases are constant: one row, broadcast (read-only) over the stamps.
    return TruthSeries(stamp_s=(tether_ns * 1e-9)[rows], tether=tether[rows], quaternion=q,
                       velocity_enu_m_s=velocity_enu,
                       biases=np.broadcast_to(bias, (len(rows), len(bias))))


#: Truth messages decoded at once: a block holds its messages' bytes three times (read,
#: joined, cut into columns), 1 kB each; 4096 put 80 kB a second of flight on the peak of
#: a replay shorter than a block (test/test_replay_growth.py); 256, 31 kB as before.
_TRUTH_BLOCK = 256
#: Odometry doubles (pose, covariance, twist, covariance) of [w, x, y, z, vx, vy, vz].
_ODOM_COLUMNS = [6, 3, 4, 5, 43, 44, 45]


def _joint_columns(record: Any, names: tuple[str, ...]) -> np.ndarray:
    """Return the positions' columns of ``names`` in a JointState block's values."""
    record.positions(names)         # no such names, or no positions: its error
    index = {n: i for i, n in enumerate(record.names)}
    return np.array([index[n] for n in names], dtype=int)


class _TruthRows:
    """Header stamps (int ns) and ``row(record)`` of one topic's messages, as they come."""

    def __init__(self, reader: bag.BagReader, topic: str, width: int,
                 row: Callable[[Any], Any],
                 rows: Callable[[cdr.DoublesBlock], np.ndarray]) -> None:
        capacity = max(reader.message_count(topic), 1)
        self.stamps = np.empty(capacity, dtype=np.int64)
        self.values = np.empty((capacity, width))
        self.row = row
        self.rows = rows
        self.n = 0

    def _reserve(self, count: int) -> None:
        while self.n + count > len(self.stamps):    # more messages than the bag's count said
            self.stamps = np.concatenate((self.stamps, np.empty_like(self.stamps)))
            self.values = np.concatenate((self.values, np.empty_like(self.values)))

    def add_block(self, block: cdr.DoublesBlock | list[Any]) -> None:
        if not isinstance(block, cdr.DoublesBlock):
            for record in block:
                self.add(record)
            return
        count = len(block.stamp_ns)
        self._reserve(count)
        self.stamps[self.n:self.n + count] = block.stamp_ns
        self.values[self.n:self.n + count] = self.rows(block)
        self.n += count

    def add(self, record: Any) -> None:
        self._reserve(1)
        self.stamps[self.n] = record.stamp_ns
        self.values[self.n] = self.row(record)
        self.n += 1

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return self.stamps[:self.n], self.values[:self.n]


def replay(path: str | os.PathLike, settings: EstimatorSettings, *,
           out: str | os.PathLike | None = None, copy_inputs: bool = False,
           progress: Callable[[float], Any] | None = None,
           keep_estimates: bool = False, keep_sigmas: bool = True) -> ReplayResult:
    """
    Replay one bag through a new estimator.

    Parameters
    ----------
    path
        A rosbag2 directory (MCAP or sqlite3).
    settings
        The estimator configuration; ``settings.platform_motion`` picks the mode.
    out
        Where to write the estimates as a new MCAP bag, or None.
    copy_inputs
        Also copy the input topics into ``out``.
    progress
        Called with the fraction of the bag done, now and then.
    keep_estimates
        Also keep every :class:`~tethered_ukf.estimator.Estimate` in
        ``ReplayResult.estimates`` (about 6 kB each, 2 GB an hour: for short runs).
    keep_sigmas
        Keep the covariance diagonals and Euler-angle sigmas in ``ReplayResult.series``
        (``variance``, ``euler_std_rad``), which the figures read and no score does: False
        saves 176 bytes an estimate, 60 MB an hour.

    Returns
    -------
    ReplayResult
        The estimates as arrays, the truth if the bag has it, and the estimator's
        counters.

    Raises
    ------
    tethered_ukf.bag.BagError
        The bag cannot be read at all, or lacks a required topic, or has one of the wrong
        type. A damaged bag is replayed as far as it reads: the skipped messages and the
        truncation are in ``ReplayResult.problems``.

    """
    # Small matrices: BLAS threads only add overhead and tail latency (2.3x slower here).
    with threadpool_limits(limits=1):
        return _replay(path, settings, out, copy_inputs, progress, keep_estimates,
                       keep_sigmas)


def _replay(path: str | os.PathLike, settings: EstimatorSettings,
            out: str | os.PathLike | None, copy_inputs: bool,
            progress: Callable[[float], Any] | None, keep_estimates: bool,
            keep_sigmas: bool) -> ReplayResult:
    topics = input_topics(settings)
    mode = settings.platform_motion
    joint_names = settings.parameters['encoder_joint_names']
    converter = SampleConverter.from_parameters(settings.parameters)
    frames = Frames.from_parameters(settings.parameters)
    with bag.BagReader(path) as reader:
        # a switched-off sensor (use_mag, use_altimeter false) is neither needed nor read
        required = {topics[s]: INPUT_TYPES[s] for s in REQUIRED_INPUTS
                    if s not in settings.switched_off}
        if mode == 'known':
            required[topics['platform']] = INPUT_TYPES['platform']
        reader.require(required)
        wanted = dict(required)
        if topics['platform'] in reader.topics and mode != 'unknown':
            wanted[topics['platform']] = INPUT_TYPES['platform']
        by_topic = {topics[s]: s for s in INPUT_TYPES}
        truth = read_truth(reader, tuple(joint_names))
        start_ns, span_ns = reader.start_ns, max(reader.end_ns - reader.start_ns, 1)
        est = Estimator(settings)
        # One estimate per IMU sample at most: room reserved for them all.
        recorder = SeriesRecorder(truth, capacity=reader.message_count(topics['imu']),
                                  sigmas=keep_sigmas)
        estimates: list[Estimate] | None = [] if keep_estimates else None
        events: list[Event] = []
        outputs = output_topics(settings)
        started = time.perf_counter()
        with contextlib.ExitStack() as stack:
            writer = diagnostics = tf = None
            if out is not None:
                diagnostics = ReplayDiagnostics(settings, {by_topic[t]: t for t in wanted})
                declared = [(t, OUTPUT_TYPES[k], 'reliable') for k, t in outputs.items()]
                declared += diagnostics.declared() + list(TfWriter.topics())
                if copy_inputs:
                    declared += [(t, m, 'sensor') for t, m in wanted.items()]
                writer = stack.enter_context(bag.BagWriter(out, declared, custom_data={
                    WRITER_KEY: 'replay',
                    'tethered_ukf.source_bag': str(reader.path),
                    'tethered_ukf.platform_motion': mode}))
                tf = TfWriter(writer)
                if settings.parameters['publish_sensor_tf']:
                    tf.write_static(sensor_transforms(settings.parameters, start_ns), start_ns)
            for n, (topic, log_ns, record) in enumerate(reader.records(wanted)):
                sensor = by_topic[topic]
                try:
                    sample = converter.convert(est, sensor, record)
                except bag.RecordError as exc:    # e.g. 'missing joint names'
                    est.reject(sensor, exc.reason)
                    continue
                e = feed(est, sensor, sample)
                events.extend(est.pop_events())
                if tf is not None and sensor == 'platform':
                    tf.write(odometry_transforms(record, frames.anchor), log_ns)
                if e is not None:
                    recorder.add(e)
                    if estimates is not None:
                        estimates.append(e)
                    if writer is not None:
                        data, tf_data = estimate_cdr_with_tf(e, frames)
                        stamp = e.stamp_ns
                        batch = [(outputs[key], stamp, encoded) for key, encoded in data.items()]
                        batch += diagnostics.estimate(e, est)
                        # the CDR of tf.write(estimate_transforms(e, frames))'s message
                        batch.append((TF_TOPIC, stamp, tf_data))
                        writer.write_many(batch)
                if progress is not None and n % 2000 == 0:
                    progress((log_ns - start_ns) / span_ns)
            if writer is not None:
                for topic_out, stamp_ns, msg in diagnostics.finish(est):
                    writer.write(topic_out, stamp_ns, msg)
            if writer is not None and copy_inputs:
                for topic, log_ns, _, raw in reader.raw_messages(wanted):
                    writer.write(topic, log_ns, raw)
        wall = time.perf_counter() - started
    series = recorder.series()
    data_s = series.stamp_s[-1] - series.stamp_s[0] if series is not None else 0.0
    return ReplayResult(estimates=estimates, truth=truth, accepted=dict(est.accepted),
                        rejected=dict(est.rejected), counts=dict(est.counts), events=events,
                        platform_motion=mode, wall_s=wall, data_s=float(data_s),
                        output=Path(out) if out is not None else None, series=series,
                        problems=reader.problems, measured_noise=est.measured_noise())


def output_topics(settings: EstimatorSettings) -> dict[str, str]:
    """Output -> fully qualified topic (``topics.odom``, ``topics.pose``, ``topics.tether``)."""
    return {key: bag.topic_name(settings.parameters[f'topics.{key}']) for key in OUTPUT_TYPES}
