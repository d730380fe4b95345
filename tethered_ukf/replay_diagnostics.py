"""
What a replay says of its run: the node's diagnostics and the innovations, in messages and words.

A replay's output bag carries, beside the estimates (README "Topics"):

* ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``), one array per second of data
  time, like the node's: ``estimator_node: filter`` with the worst health of the
  estimates of that second and its reasons (:mod:`tethered_ukf.integrity`), resets,
  rejected samples and the mean NIS per sensor; and ``estimator_node: input <topic>`` per
  input with its rate (data time), age, accepted and rejected counts. The node judges an
  input on the wall clock; a replay has none, so an input is stale here when none of its
  samples was accepted in the second.
* ``tethered_ukf/nis`` (``sensor_msgs/JointState``), one message per estimate whose tick
  fused a measurement: ``name`` the fused sensors, ``position`` their NIS, ``effort``
  their degrees of freedom (encoders 2, altimeter 1, magnetometer 2: its tangent plane).
* ``tethered_ukf/innovation`` (``sensor_msgs/JointState``): the innovation of that
  tick's measurement update, ``name`` its rows (``encoders/q1`` and ``encoders/q2`` in rad,
  ``altimeter/range`` in m, ``magnetometer/t1`` and ``magnetometer/t2``: the measured
  field direction's components in its tangent plane, unitless). A tick whose sensors
  were fused in separate sub-steps (samples at different instants inside one IMU
  interval) keeps only its last update's innovation, which is then not written; its NIS
  is.

Both are stamped with the estimate's stamp (its IMU sample), as the estimates are.

:func:`verdict` applies the node's WARN and ERROR rules to a whole replay and says them in
words, e.g. "altimeter NIS 16.0 against 1 expected: its noise setting is too small or the
data is bad".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from . import bag
from .bag import cdr
from .estimator import Estimate, Estimator, EstimatorSettings, FaultSettings
from .fusion import AIDING_SENSORS, MEASUREMENT_ROWS
from .integrity import LEVELS

__all__ = ['DIAGNOSTICS', 'DIAGNOSTIC_ARRAY', 'INNOVATION_ROWS', 'INNOVATION_TOPIC',
           'NIS_TOPIC', 'ReplayDiagnostics', 'verdict']

DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
#: The topics a replay's output bag gets, fully qualified.
DIAGNOSTICS = '/diagnostics'
NIS_TOPIC = '/tethered_ukf/nis'
INNOVATION_TOPIC = '/tethered_ukf/innovation'
#: The innovation's row names of each sensor, in the order of a stacked measurement.
INNOVATION_ROWS = {'encoders': ('encoders/q1', 'encoders/q2'),
                   'altimeter': ('altimeter/range',),
                   'magnetometer': ('magnetometer/t1', 'magnetometer/t2')}

_T = bag.TYPESTORE.types
_OK, _WARN, _ERROR = 0, 1, 2
_NODE = 'estimator_node'


def _plural(count: int, noun: str) -> str:
    # tethered_ukf.report.plural; report imports replay, which imports this module
    return f'{count} {noun}' + ('' if count == 1 else 's')


def _status(level: int, name: str, message: str, values: Sequence[tuple[str, str]]) -> Any:
    return _T['diagnostic_msgs/msg/DiagnosticStatus'](
        level=level, name=name, message=message, hardware_id='tethered-ukf replay',
        values=[_T['diagnostic_msgs/msg/KeyValue'](key=k, value=v) for k, v in values])


class ReplayDiagnostics:
    """
    The diagnostics and innovation messages of a replay, made as its estimates are.

    Parameters
    ----------
    settings
        The replay's estimator settings.
    topics
        Sensor -> input topic (the replay's).
    period_s
        Data time between two ``/diagnostics`` arrays, s (the node's 1 Hz).

    """

    def __init__(self, settings: EstimatorSettings, topics: Mapping[str, str],
                 period_s: float = 1.0) -> None:
        self.settings = settings
        self.topics = dict(topics)
        self.period_s = float(period_s)
        self._frame = settings.parameters.get('frames.base_link', 'base_link')
        self._accepted: dict[str, int] = {}
        self._rejected: dict[str, int] = {}
        self._resets = 0
        self._start_window(None)

    @staticmethod
    def declared() -> list[tuple[str, str, str]]:
        """Return the ``(topic, type, qos)`` this adds to an output bag."""
        return [(DIAGNOSTICS, DIAGNOSTIC_ARRAY, 'reliable'),
                (NIS_TOPIC, bag.JOINT_STATE, 'reliable'),
                (INNOVATION_TOPIC, bag.JOINT_STATE, 'reliable')]

    def _start_window(self, stamp_s: float | None) -> None:
        self._window_start_s = stamp_s
        self._estimates = 0
        self._level = _OK
        self._reasons: dict[str, None] = {}       # ordered, without repeats
        self._nis: dict[str, list[float]] = {s: [] for s in AIDING_SENSORS}
        self._step_s: list[float] = []

    def estimate(self, e: Estimate, est: Estimator) -> list[tuple[str, int, Any]]:
        """
        Note one estimate; return the messages to write, ``(topic, stamp_ns, message)``.

        A ``/diagnostics`` array comes first when ``e`` starts a new period.
        """
        out: list[tuple[str, int, Any]] = []
        if self._window_start_s is None:
            # the samples before the first estimate (the fusion lag) count in no window
            self._window_start_s = e.stamp_s
            self._accepted = {s: int(n) for s, n in est.accepted.items()}
        elif e.stamp_s - self._window_start_s >= self.period_s:
            out.append((DIAGNOSTICS, e.stamp_ns, self._array(e.stamp_ns, e.stamp_s, est)))
            self._start_window(e.stamp_s)
        self._estimates += 1
        self._step_s.append(e.step_time_s)
        level = LEVELS.index(e.health)
        if level > self._level:
            # the worst estimate of the window, as the node reports it
            self._level, self._reasons = level, dict.fromkeys(e.health_reasons)
        elif level == self._level:
            self._reasons.update(dict.fromkeys(e.health_reasons))
        fused = [s for s in AIDING_SENSORS if s in e.nis]
        for s in fused:
            self._nis[s].append(float(e.nis[s]))
        if fused:
            # as CDR (the bytes of bag.joint_state_message's, tethered_ukf.bag.cdr)
            out.append((NIS_TOPIC, e.stamp_ns, cdr.joint_state_cdr(
                e.stamp_ns, self._frame, fused, [e.nis[s] for s in fused],
                effort=[MEASUREMENT_ROWS[s] for s in fused])))
            rows = [r for s in fused for r in INNOVATION_ROWS[s]]
            if e.innovation is not None and len(e.innovation) == len(rows):
                out.append((INNOVATION_TOPIC, e.stamp_ns, cdr.joint_state_cdr(
                    e.stamp_ns, self._frame, rows, e.innovation)))
        return out

    def finish(self, est: Estimator) -> list[tuple[str, int, Any]]:
        """Return the last (partial) period's ``/diagnostics``, if it had an estimate."""
        last = est.last_estimate
        if not self._estimates or last is None:
            return []
        return [(DIAGNOSTICS, last.stamp_ns, self._array(last.stamp_ns, last.stamp_s, est))]

    def _array(self, stamp_ns: int, stamp_s: float, est: Estimator) -> Any:
        reasons: list[tuple[int, str]] = []
        inputs = []
        for sensor, topic in self.topics.items():
            level, text, values = self._input(sensor, stamp_s, est)
            inputs.append(_status(level, f'{_NODE}: input {topic}', text, values))
            if level != _OK:
                reasons.append((level, f'{sensor}: {text}'))
        resets = int(est.counts.get('resets', 0))
        if resets > self._resets:
            reasons.append((_WARN, f'{resets - self._resets} filter reset(s)'))
        self._resets = resets
        period = 1.0 / self.settings.rate_hz
        mean_step = float(np.mean(self._step_s)) if self._step_s else float('nan')
        if mean_step > 0.8 * period:
            reasons.append((_WARN, f'mean step time {mean_step * 1e3:.2f} ms leaves no margin '
                                   f'in the {period * 1e3:.1f} ms period'))
        reasons.extend((self._level, text) for text in self._reasons)
        level = max((lvl for lvl, _ in reasons), default=_OK)
        message = '; '.join(t for _, t in sorted(reasons, key=lambda r: -r[0])) or 'estimating'
        values = [('estimates', str(self._estimates)),
                  ('platform motion', self.settings.platform_motion),
                  ('step time mean [ms]', f'{mean_step * 1e3:.3f}'),
                  ('rejected samples', str(sum(est.rejected.values()))),
                  ('resets', str(resets))]
        values += [(f'NIS {s} mean ({MEASUREMENT_ROWS[s]} dof)', f'{np.mean(v):.3f}')
                   for s, v in self._nis.items() if v]
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        header = _T['std_msgs/msg/Header'](
            stamp=_T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id='')
        return _T[DIAGNOSTIC_ARRAY](header=header, status=[
            _status(level, f'{_NODE}: filter', message, values)] + inputs)

    def _input(self, sensor: str, stamp_s: float,
               est: Estimator) -> tuple[int, str, list[tuple[str, str]]]:
        accepted = int(est.accepted.get(sensor, 0))
        rejected = {r: n for (x, r), n in est.rejected.items() if x == sensor}
        fresh_accepted = accepted - self._accepted.get(sensor, 0)
        fresh_rejected = sum(rejected.values()) - self._rejected.get(sensor, 0)
        self._accepted[sensor], self._rejected[sensor] = accepted, sum(rejected.values())
        latest = est.latest_stamp(sensor)
        span = max(stamp_s - (self._window_start_s or stamp_s), 1e-9)
        if fresh_accepted:
            level, text = _OK, 'arriving'
        else:
            text = 'no valid sample' if latest is None else \
                f'stale ({stamp_s - latest:.2f} s)'
            if sensor == 'platform' and self.settings.platform_motion != 'known':
                level, text = _OK, text + ': platform motion unknown'
            else:
                level = _ERROR if sensor == 'imu' else _WARN
        if fresh_rejected:
            level = max(level, _WARN)
            text = ('' if text == 'arriving' else text + '; ') + f'{fresh_rejected} rejected (' \
                + ', '.join(f'{r} x{n}' for r, n in rejected.items()) + ') since the last report'
        values = [('rate [Hz]', f'{fresh_accepted / span:.1f}'),
                  ('age [s]', 'none' if latest is None else f'{stamp_s - latest:.3f}'),
                  ('accepted', str(accepted)), ('rejected', str(sum(rejected.values())))]
        values += [(f'rejected: {r}', str(n)) for r, n in rejected.items()]
        return level, text, values


def verdict(summary: Mapping[str, Any], faults: FaultSettings) -> dict[str, Any]:
    """
    Apply the node's WARN and ERROR rules to a whole replay, in words.

    Parameters
    ----------
    summary
        :func:`tethered_ukf.report.score` of the replay.
    faults
        The settings' fault handling (the integrity thresholds ``nis_warn``,
        ``nis_error``, per degree of freedom).

    Returns
    -------
    dict
        ``level`` (``ok``, ``warn``, ``error``: the worst line) and ``lines``: each a dict
        of ``level`` and ``text``; ``ok`` lines are notes (a sensor quieter than its
        noise setting).

    """
    lines: list[dict[str, str]] = []
    for sensor, stats in summary.get('nis', {}).items():
        mean, dof = stats['mean'], stats['dof']
        ratio = mean / dof
        said = f'{sensor} NIS {mean:.3g} against {dof} expected (mean of {stats["count"]})'
        if ratio > faults.nis_error:
            lines.append({'level': 'error', 'text': said + ': its noise setting is far too '
                          'small or the data is bad; its estimates are not to be trusted'})
        elif ratio > faults.nis_warn:
            lines.append({'level': 'warn', 'text': said + ': its noise setting is too small '
                          'or the data is bad'})
        elif ratio < 0.3:
            lines.append({'level': 'ok', 'text': said + ': the sensor is quieter than its '
                          'noise setting (the filter is conservative in it)'})
    health = summary.get('health') or {}
    reasons = list(health.get('reasons', {}))
    only_start = reasons == ['initialising']
    for level in ('error', 'warn'):
        if not health.get(level):
            continue
        said = f'{level.upper()} for {100 * health[level]:.1f} % of the estimates'
        if only_start and level == 'warn':
            # the first seconds after an initialisation are a WARN by design, not a fault
            lines.append({'level': 'ok', 'text': said + ': the first seconds after the '
                          'initialisation only (the biases are not observed yet)'})
        else:
            lines.append({'level': level, 'text': said + ' (the integrity monitor; the '
                          'reasons are under "health")'})
    rejected = summary.get('rejected', {})
    if rejected:
        total = sum(rejected.values())
        lines.append({'level': 'warn', 'text': f'{_plural(total, "sample")} rejected: '
                      + ', '.join(f'{k} x{n}' for k, n in rejected.items())})
    if summary.get('resets'):
        lines.append({'level': 'warn', 'text': _plural(summary['resets'], 'filter reset')
                      + ' (see the events)'})
    level = max((LEVELS.index(x['level']) for x in lines), default=0)
    return {'level': LEVELS[level], 'lines': lines}
