"""
Sensor faults injected into a simulated bag: the fault table and :func:`inject`.

Each fault is data (:class:`Fault`): a name, a kind, the sensors it touches, a start
(seconds after the bag's first IMU stamp, i.e. scenario time) and a duration, and the
kind's parameters. :func:`inject` copies a bag message by message
(:meth:`tethered_ukf.bag.BagReader.raw_messages` into a :class:`tethered_ukf.bag.BagWriter`)
and changes the input messages whose header stamp lies in the fault's window
``[start, start + duration)``; the simulator's truth topics are copied untouched, so the
faulted run is scored against what really happened. Log times (the arrival order a
replay feeds) are kept: a fault changes what arrives, not when.

Kinds:

``offset``
    Add ``delta`` (SI: rad/s, m/s², T, m, rad per joint) to a field; with ``every`` only
    every ``every``-th message of the window (isolated outliers).
``nan``
    Replace the field with NaN.
``hold``
    Repeat the field's last value before the window (a stuck sensor; stamps advance).
``drop``
    Remove the messages (a dropout, or an IMU gap).
``stamp``
    Shift the header stamp by ``shift_s`` (a stamp glitch; the data is right).
``time_jump``
    Shift every input stamp at or after the start by ``shift_s``, for the rest of the
    bag (a looped bag or a restarted clock: the stamps jump, the flight goes on).

Fields: ``gyro`` and ``accel`` (``sensor_msgs/Imu``), ``field`` (``MagneticField``),
``range`` (``Range``), ``joints`` (the encoder joints of ``JointState``, by name).
Everything is deterministic: no random draw anywhere.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
import math
import os
from typing import Any

import numpy as np

from .. import bag

__all__ = ['DEFAULT_START_S', 'FAULT_KINDS', 'Fault', 'Injection', 'MOVE_START_S',
           'default_faults', 'inject', 'select_faults']

#: Start of most faults in experiment 1, s: after the last platform move (25-27 s), with
#: the filter settled and 18 s left to recover.
DEFAULT_START_S = 32.0
#: Start of the stuck encoder: it covers the platform's third move (25-27 s, 2 m up).
MOVE_START_S = 24.5
FAULT_KINDS = ('offset', 'nan', 'hold', 'drop', 'stamp', 'time_jump')
_FIELDS = {'imu': ('gyro', 'accel'), 'magnetometer': ('field',), 'altimeter': ('range',),
           'encoders': ('joints',)}
#: The message attribute of each vector field.
_VECTORS = {'gyro': 'angular_velocity', 'accel': 'linear_acceleration',
            'field': 'magnetic_field'}
_NS = 1_000_000_000
_IMU_PERIOD_S = 0.01       # one sample of the simulator's 100 Hz IMU and encoders
_SLOW_PERIOD_S = 0.1       # one sample of its 10 Hz magnetometer and altimeter


@dataclass(frozen=True)
class Fault:
    """
    One fault: what it does to which sensors, when.

    Attributes
    ----------
    name
        Unique name (``gyro_spike``, ...).
    kind
        One of :data:`FAULT_KINDS`.
    sensors
        The inputs it touches: ``imu``, ``encoders``, ``magnetometer``, ``altimeter``
        (``time_jump``: all inputs, ``platform`` too).
    start_s, duration_s
        The window, s after the bag's first IMU stamp; messages stamped in
        ``[start_s, start_s + duration_s)`` are changed (``time_jump``: from ``start_s``
        on; its duration is 0, the jump itself).
    params
        ``field`` and ``delta`` (offset), ``every`` (offset, optional), ``field`` (nan,
        hold), ``shift_s`` (stamp, time_jump).
    description
        One line for people.

    """

    name: str
    kind: str
    sensors: tuple[str, ...]
    start_s: float
    duration_s: float
    params: Mapping[str, Any] = field(default_factory=dict)
    description: str = ''

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f'fault {self.name!r}: unknown kind {self.kind!r}; use one of '
                             f'{", ".join(FAULT_KINDS)}')
        if self.start_s < 0.0 or self.duration_s < 0.0:
            raise ValueError(f'fault {self.name!r}: start and duration must be >= 0')
        for name in str(self.params.get('field', '')).split('+'):
            for sensor in self.sensors:
                if name and name not in _FIELDS.get(sensor, ()):
                    raise ValueError(f'fault {self.name!r}: {sensor} has no field {name!r}')

    @property
    def end_s(self) -> float:
        """Return the end of the window, s after the first IMU stamp."""
        return self.start_s + self.duration_s

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready description."""
        return {'name': self.name, 'kind': self.kind, 'sensors': list(self.sensors),
                'start_s': self.start_s, 'duration_s': self.duration_s,
                'params': {k: list(v) if isinstance(v, tuple) else v
                           for k, v in self.params.items()},
                'description': self.description}

    def true_stamps(self, stamps_s: np.ndarray) -> np.ndarray:
        """
        Map the stamps of a faulted run's estimates, in output order, to real time.

        Only a ``time_jump`` moves them: every estimate from the first whose stamp went
        back is moved by ``-shift_s``. Other faults leave the stamps as they are (a
        glitched stamp that made an estimate simply pairs with no truth).
        """
        stamps_s = np.asarray(stamps_s, dtype=float).copy()
        if self.kind != 'time_jump' or len(stamps_s) < 2:
            return stamps_s
        back = np.flatnonzero(np.diff(stamps_s) < 0.0)
        if len(back):
            stamps_s[back[0] + 1:] -= float(self.params['shift_s'])
        return stamps_s


def default_faults(start_s: float | None = None) -> list[Fault]:
    """
    Return the fault table of experiment 1.

    Parameters
    ----------
    start_s
        Start every fault at this many seconds (None: :data:`DEFAULT_START_S`, and the
        stuck encoder at :data:`MOVE_START_S`, during a platform move).

    Returns
    -------
    list
        The faults, in a fixed order.

    """
    t = DEFAULT_START_S if start_s is None else float(start_s)
    move = MOVE_START_S if start_s is None else float(start_s)
    deg = math.radians
    faults = [
        Fault('gyro_spike', 'offset', ('imu',), t, _IMU_PERIOD_S,
              {'field': 'gyro', 'delta': (10.0, 0.0, 0.0)},
              'one IMU sample with +10 rad/s on the roll rate'),
        Fault('accel_spike', 'offset', ('imu',), t, _IMU_PERIOD_S,
              {'field': 'accel', 'delta': (50.0, 0.0, 0.0)},
              'one IMU sample with +50 m/s^2 forward'),
        Fault('encoder_spike', 'offset', ('encoders',), t, _IMU_PERIOD_S,
              {'field': 'joints', 'delta': (deg(10.0), 0.0)},
              'one encoder sample with q1 +10 deg'),
        Fault('mag_step', 'offset', ('magnetometer',), t, 3.0,
              {'field': 'field', 'delta': (0.0, 43e-6, 0.0)},
              'magnetometer +43 uT sideways (body y) for 3 s'),
        Fault('altimeter_step', 'offset', ('altimeter',), t, 1.0,
              {'field': 'range', 'delta': (5.0,)}, 'altimeter +5 m for 1 s'),
        Fault('altimeter_outliers', 'offset', ('altimeter',), t, 1.0,
              {'field': 'range', 'delta': (-4.0,), 'every': 3},
              'altimeter -4 m on every 3rd sample for 1 s (4 isolated outliers)'),
        Fault('encoder_dropout', 'drop', ('encoders',), t, 2.0, {},
              'no encoder samples for 2 s'),
        Fault('mag_dropout', 'drop', ('magnetometer',), t, 2.0, {},
              'no magnetometer samples for 2 s'),
        Fault('altimeter_dropout', 'drop', ('altimeter',), t, 2.0, {},
              'no altimeter samples for 2 s'),
        Fault('imu_gap', 'drop', ('imu',), t, 2.0, {}, 'no IMU samples for 2 s'),
        Fault('imu_nan_burst', 'nan', ('imu',), t, 50 * _IMU_PERIOD_S,
              {'field': 'gyro+accel'}, '50 IMU samples of NaN (rates and accelerations)'),
        Fault('stamp_glitch_imu', 'stamp', ('imu',), t, _IMU_PERIOD_S,
              {'shift_s': 1000.0}, 'one IMU sample stamped +1000 s'),
        Fault('stamp_glitch_encoders', 'stamp', ('encoders',), t, _IMU_PERIOD_S,
              {'shift_s': 1000.0}, 'one encoder sample stamped +1000 s'),
        Fault('stamp_glitch_mag', 'stamp', ('magnetometer',), t, _SLOW_PERIOD_S,
              {'shift_s': 1000.0}, 'one magnetometer sample stamped +1000 s'),
        Fault('stamp_glitch_altimeter', 'stamp', ('altimeter',), t, _SLOW_PERIOD_S,
              {'shift_s': 1000.0}, 'one altimeter sample stamped +1000 s'),
        Fault('time_jump_back', 'time_jump',
              ('imu', 'encoders', 'magnetometer', 'altimeter', 'platform'), t, 0.0,
              {'shift_s': -10.0}, 'every input stamp jumps back 10 s (a looped bag)'),
        Fault('tether_slack', 'offset', ('encoders',), t, 4.0,
              {'field': 'joints', 'delta': (deg(8.0), deg(4.0))},
              'tether slack: encoders q1 +8 deg, q2 +4 deg for 4 s'),
        Fault('encoder_stuck', 'hold', ('encoders',), move, 5.0, {'field': 'joints'},
              'encoders stuck at their last value for 5 s'
              + (' (during the platform move at 25-27 s)' if start_s is None else '')),
    ]
    return faults


def select_faults(names: Sequence[str] | None, start_s: float | None = None) -> list[Fault]:
    """
    Return the faults of :func:`default_faults` named in ``names`` (None: all), in order.

    Raises ``ValueError`` naming an unknown fault and listing the known ones.
    """
    table = default_faults(start_s)
    if not names:
        return table
    known = {f.name: f for f in table}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f'unknown fault {unknown[0]!r}; the faults are: '
                         + ', '.join(known))
    return [f for f in table if f.name in set(names)]


@dataclass
class Injection:
    """What :func:`inject` did: per topic, messages changed and removed."""

    fault: Fault
    t0_s: float
    changed: dict[str, int]
    dropped: dict[str, int]

    @property
    def total(self) -> int:
        """Return the number of messages changed or removed."""
        return sum(self.changed.values()) + sum(self.dropped.values())


def _qos_key(reader: bag.BagReader, topic: str) -> str:
    """Return the key of :data:`tethered_ukf.bag.QOS_PROFILES` the topic was recorded with."""
    offered = reader.offered_qos(topic)
    for key, profile in bag.QOS_PROFILES.items():
        if offered and offered[0] == profile:
            return key
    return 'reliable'


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * _NS + int(msg.header.stamp.nanosec)


def _set_stamp(msg: Any, stamp_ns: int) -> None:
    sec, nanosec = divmod(int(stamp_ns), _NS)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec


def _joint_columns(msg: Any, joint_names: Sequence[str]) -> list[int]:
    names = list(msg.name)
    return [names.index(n) for n in joint_names if n in names]


def _get(msg: Any, name: str, joint_names: Sequence[str]) -> np.ndarray:
    """Return a field's values as an array (copies)."""
    if name in _VECTORS:
        v = getattr(msg, _VECTORS[name])
        return np.array([v.x, v.y, v.z], dtype=float)
    if name == 'range':
        return np.array([msg.range], dtype=float)
    return np.asarray(msg.position, dtype=float)[_joint_columns(msg, joint_names)]


def _put(msg: Any, name: str, values: np.ndarray, joint_names: Sequence[str]) -> None:
    if name in _VECTORS:
        v = getattr(msg, _VECTORS[name])
        v.x, v.y, v.z = (float(a) for a in values)
    elif name == 'range':
        msg.range = float(values[0])
    else:
        position = np.asarray(msg.position, dtype=float).copy()
        position[_joint_columns(msg, joint_names)] = values
        msg.position = position


def inject(source: str | os.PathLike, target: str | os.PathLike, fault: Fault,
           topics: Mapping[str, str],
           joint_names: Sequence[str] = ('tether_q1', 'tether_q2')) -> Injection:
    """
    Copy the bag ``source`` to ``target`` with ``fault`` applied to its input messages.

    Parameters
    ----------
    source
        A rosbag2 directory (the simulator's: its first IMU stamp is scenario time 0).
    target
        The new bag directory (must not exist).
    fault
        What to do.
    topics
        Sensor (``imu``, ``encoders``, ``magnetometer``, ``altimeter``, ``platform``) ->
        its topic in the bag, e.g. :func:`tethered_ukf.replay.input_topics`.
    joint_names
        The encoder joints of ``JointState`` (``encoder_joint_names``), q1 then q2.

    Returns
    -------
    Injection
        The messages changed and removed per topic.

    Raises
    ------
    tethered_ukf.bag.BagError
        ``source`` lacks the IMU topic or a sensor the fault touches, or ``target``
        exists.

    """
    touched = {bag.topic_name(topics[s]) for s in fault.sensors}
    with bag.BagReader(source) as reader:
        imu_topic = bag.topic_name(topics['imu'])
        if fault.kind == 'time_jump':
            # Every input the bag has; the platform's odometry is optional.
            touched &= set(reader.topics)
            reader.require([imu_topic])
        else:
            reader.require(sorted(touched | {imu_topic}))
        first = next(reader.raw_messages([imu_topic]), None)
        if first is None:
            raise bag.BagError(f'bag {reader.path} has no IMU message on {imu_topic}')
        t0_ns = _stamp_ns(bag.TYPESTORE.deserialize_cdr(first[3], first[2]))
        start_ns = t0_ns + round(fault.start_s * _NS)
        end_ns = start_ns + round(fault.duration_s * _NS)
        declared = [(t, m, _qos_key(reader, t)) for t, m in reader.topics.items()]
        custom = dict(reader.custom_data)
        custom['tethered_ukf.fault'] = fault.name
        custom['tethered_ukf.fault_window_s'] = f'[{fault.start_s!r}, {fault.end_s!r})'
        changed = dict.fromkeys(touched, 0)
        dropped = dict.fromkeys(touched, 0)
        in_window = dict.fromkeys(touched, 0)
        last: dict[str, np.ndarray] = {}
        p = fault.params
        names = [n for n in str(p.get('field', '')).split('+') if n]
        with bag.BagWriter(target, declared, custom_data=custom) as writer:
            for topic, log_ns, msgtype, data in reader.raw_messages():
                if topic not in touched:
                    writer.write(topic, log_ns, data)
                    continue
                msg = bag.TYPESTORE.deserialize_cdr(data, msgtype)
                stamp = _stamp_ns(msg)
                if fault.kind == 'time_jump':
                    inside = stamp >= start_ns
                else:
                    inside = start_ns <= stamp < end_ns
                if not inside:
                    if fault.kind == 'hold':
                        last[topic] = _get(msg, names[0], joint_names)
                    writer.write(topic, log_ns, data)
                    continue
                k = in_window[topic]
                in_window[topic] += 1
                if fault.kind == 'drop':
                    dropped[topic] += 1
                    continue
                if fault.kind == 'offset':
                    if k % int(p.get('every', 1)):
                        writer.write(topic, log_ns, data)
                        continue
                    value = _get(msg, names[0], joint_names)
                    _put(msg, names[0], value + np.asarray(p['delta'], dtype=float),
                         joint_names)
                elif fault.kind == 'nan':
                    for name in names:
                        value = _get(msg, name, joint_names)
                        _put(msg, name, np.full_like(value, np.nan), joint_names)
                elif fault.kind == 'hold':
                    held = last.setdefault(topic, _get(msg, names[0], joint_names))
                    _put(msg, names[0], held, joint_names)
                else:                            # stamp, time_jump
                    _set_stamp(msg, stamp + round(float(p['shift_s']) * _NS))
                changed[topic] += 1
                writer.write(topic, log_ns, bag.serialize(msg))
    return Injection(fault=fault, t0_s=t0_ns / _NS, changed=changed, dropped=dropped)
