"""Typed records of deserialised messages: ``rosbags`` or rclpy message -> numpy."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Union

import numpy as np

from .errors import BagError, RecordError
from .messages import (_NS, CLOCK, IMU, jazzy_typestore, JOINT_STATE, MAGNETIC_FIELD, ODOMETRY,
                       POSE_STAMPED, RANGE)

__all__ = ['ClockRecord', 'ImuRecord', 'JointStateRecord', 'MagneticFieldRecord',
           'OdometryRecord', 'PoseRecord', 'RangeRecord', 'Record', 'SUPPORTED_TYPES',
           'record_from_cdr', 'record_from_message']


def _ns(time: Any) -> int:
    return int(time.sec) * _NS + int(time.nanosec)


def _xyz(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _wxyz(q: Any) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z], dtype=float)


@dataclass(frozen=True)
class _Stamped:
    stamp_ns: int
    frame_id: str

    @property
    def stamp_s(self) -> float:
        """Return the header stamp in s."""
        return self.stamp_ns * 1e-9


@dataclass(frozen=True)
class ImuRecord(_Stamped):
    """A ``sensor_msgs/Imu``: rates (rad/s), specific force (m/s²), covariances (3x3)."""

    angular_velocity_rad_s: np.ndarray
    linear_acceleration_m_s2: np.ndarray
    orientation_wxyz: np.ndarray | None
    angular_velocity_covariance: np.ndarray
    linear_acceleration_covariance: np.ndarray


@dataclass(frozen=True)
class JointStateRecord(_Stamped):
    """A ``sensor_msgs/JointState``; :meth:`positions` picks entries by name."""

    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def as_dict(self) -> dict[str, float]:
        """Entry name -> position."""
        return dict(zip(self.names, self.position.tolist()))

    def positions(self, names: Sequence[str]) -> np.ndarray:
        """
        Positions of the named entries, in the order asked.

        Parameters
        ----------
        names
            Entry names.

        Returns
        -------
        numpy.ndarray
            ``(len(names),)``.

        Raises
        ------
        RecordError
            A name is missing (reason ``missing joint names``), or the message has no
            position for each name (``no joint positions``).

        """
        index = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise RecordError(f'joint state has no entry {", ".join(map(repr, missing))} '
                              f'(it has: {", ".join(self.names) or "none"})',
                              'missing joint names')
        if self.position.size != len(self.names):
            # Empty is legal (a JointState may carry only velocities), but gives no angle.
            raise RecordError(f'joint state has {self.position.size} positions for '
                              f'{len(self.names)} names', 'no joint positions')
        return self.position[[index[n] for n in names]]


@dataclass(frozen=True)
class MagneticFieldRecord(_Stamped):
    """A ``sensor_msgs/MagneticField``: field (T) and covariance (3x3, T²)."""

    field_T: np.ndarray
    covariance: np.ndarray


@dataclass(frozen=True)
class RangeRecord(_Stamped):
    """A ``sensor_msgs/Range`` (m); ``valid`` is False outside the span (REP-117)."""

    range_m: float
    min_range_m: float
    max_range_m: float
    field_of_view_rad: float
    variance_m2: float
    radiation_type: int

    @property
    def valid(self) -> bool:
        """Whether the reading lies within ``[min_range, max_range]``."""
        return bool(self.min_range_m <= self.range_m <= self.max_range_m)


@dataclass(frozen=True)
class OdometryRecord(_Stamped):
    """
    A ``nav_msgs/Odometry``: pose in ``frame_id``, twist as its topic documents.

    Covariances are 6x6.
    """

    child_frame_id: str
    position_m: np.ndarray
    orientation_wxyz: np.ndarray
    linear_velocity_m_s: np.ndarray
    angular_velocity_rad_s: np.ndarray
    pose_covariance: np.ndarray
    twist_covariance: np.ndarray


@dataclass(frozen=True)
class PoseRecord(_Stamped):
    """A ``geometry_msgs/PoseStamped``."""

    position_m: np.ndarray
    orientation_wxyz: np.ndarray


@dataclass(frozen=True)
class ClockRecord:
    """A ``rosgraph_msgs/Clock``."""

    stamp_ns: int

    @property
    def stamp_s(self) -> float:
        """Return the clock in s."""
        return self.stamp_ns * 1e-9


Record = Union[ImuRecord, JointStateRecord, MagneticFieldRecord, RangeRecord,
               OdometryRecord, PoseRecord, ClockRecord]


def _imu(m: Any) -> ImuRecord:
    cov = np.asarray(m.orientation_covariance, dtype=float)
    orientation = None if cov[0] == -1.0 else _wxyz(m.orientation)
    return ImuRecord(_ns(m.header.stamp), m.header.frame_id, _xyz(m.angular_velocity),
                     _xyz(m.linear_acceleration), orientation,
                     np.asarray(m.angular_velocity_covariance, dtype=float).reshape(3, 3),
                     np.asarray(m.linear_acceleration_covariance, dtype=float).reshape(3, 3))


def _joint_state(m: Any) -> JointStateRecord:
    names = tuple(str(n) for n in m.name)
    arrays = {what: np.asarray(getattr(m, what), dtype=float).reshape(-1)
              for what in ('position', 'velocity', 'effort')}
    for what, values in arrays.items():
        # sensor_msgs/JointState: each array has one value per name, or is empty.
        if values.size not in (0, len(names)):
            raise RecordError(f'joint state has {values.size} {what} values for '
                              f'{len(names)} names', 'inconsistent joint state')
    return JointStateRecord(_ns(m.header.stamp), m.header.frame_id, names,
                            arrays['position'], arrays['velocity'], arrays['effort'])


def _magnetic_field(m: Any) -> MagneticFieldRecord:
    return MagneticFieldRecord(_ns(m.header.stamp), m.header.frame_id,
                               _xyz(m.magnetic_field),
                               np.asarray(m.magnetic_field_covariance,
                                          dtype=float).reshape(3, 3))


def _range(m: Any) -> RangeRecord:
    return RangeRecord(_ns(m.header.stamp), m.header.frame_id, float(m.range),
                       float(m.min_range), float(m.max_range), float(m.field_of_view),
                       float(getattr(m, 'variance', 0.0)), int(m.radiation_type))


def _odometry(m: Any) -> OdometryRecord:
    pose, twist = m.pose.pose, m.twist.twist
    return OdometryRecord(_ns(m.header.stamp), m.header.frame_id, m.child_frame_id,
                          _xyz(pose.position), _wxyz(pose.orientation), _xyz(twist.linear),
                          _xyz(twist.angular),
                          np.asarray(m.pose.covariance, dtype=float).reshape(6, 6),
                          np.asarray(m.twist.covariance, dtype=float).reshape(6, 6))


def _pose(m: Any) -> PoseRecord:
    return PoseRecord(_ns(m.header.stamp), m.header.frame_id, _xyz(m.pose.position),
                      _wxyz(m.pose.orientation))


def _clock(m: Any) -> ClockRecord:
    return ClockRecord(_ns(m.clock))


_CONVERTERS = {IMU: _imu, JOINT_STATE: _joint_state, MAGNETIC_FIELD: _magnetic_field,
               RANGE: _range, ODOMETRY: _odometry, POSE_STAMPED: _pose, CLOCK: _clock}

#: Message types this module converts.
SUPPORTED_TYPES = tuple(_CONVERTERS)


def record_from_message(msg: Any, msgtype: str | None = None) -> Record:
    """
    Convert a deserialised message (rosbags or rclpy) to its typed record.

    Parameters
    ----------
    msg
        The message.
    msgtype
        Its type (``sensor_msgs/msg/Imu``); None takes the rosbags class's.

    Returns
    -------
    Record
        The record.

    Raises
    ------
    RecordError
        A message whose fields do not make a record: a JointState whose arrays do not
        match its names, a covariance of the wrong size, a field of the wrong kind.
    BagError
        A type this module does not convert.

    """
    msgtype = msgtype or getattr(msg, '__msgtype__', None)
    try:
        converter = _CONVERTERS[msgtype]
    except (KeyError, TypeError):
        raise BagError(f'cannot convert {msgtype!r} messages (supported: '
                       f'{", ".join(SUPPORTED_TYPES)})') from None
    try:
        return converter(msg)
    except RecordError:
        raise
    # What numpy and the builtins raise on a field of the wrong size or kind.
    except (AttributeError, IndexError, OverflowError, TypeError, ValueError) as exc:
        raise RecordError(f'{msgtype} message with a bad field: {exc}',
                          'inconsistent message') from None


def record_from_cdr(data: bytes, msgtype: str,
                    deserialize: Callable[[bytes, str], Any] | None = None) -> Record:
    """
    Deserialise one stored message and convert it to its typed record.

    Parameters
    ----------
    data
        The CDR bytes, as a bag stores them.
    msgtype
        The message type (one of :data:`SUPPORTED_TYPES`).
    deserialize
        ``(data, msgtype) -> message``; None: the Jazzy :data:`TYPESTORE`'s.

    Returns
    -------
    Record
        The record.

    Raises
    ------
    RecordError
        Bytes that do not deserialise (reason ``undecodable``), or a message that makes no
        record (as :func:`record_from_message`).
    BagError
        A type this module does not convert.

    """
    if msgtype not in _CONVERTERS:
        raise BagError(f'cannot convert {msgtype!r} messages (supported: '
                       f'{", ".join(SUPPORTED_TYPES)})')
    try:
        msg = (deserialize or jazzy_typestore().deserialize_cdr)(data, msgtype)
    except Exception as exc:  # noqa: B902  bad CDR raises struct, index, unicode errors...
        raise RecordError(f'{msgtype}: {len(data)} bytes that do not deserialise '
                          f'({type(exc).__name__}: {exc})', 'undecodable') from None
    return record_from_message(msg, msgtype)
