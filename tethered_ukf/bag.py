"""
rosbag2 bags (MCAP or sqlite3) with ``rosbags``: writing, reading, message <-> numpy.

No ROS install is needed: messages are the ``rosbags`` Jazzy typestore's classes
(:data:`TYPESTORE`), serialised to CDR exactly as ``ros2 bag record`` stores them.

Conventions at this boundary (DESIGN §3, §6):

* Stamps are integer nanoseconds (``stamp_ns``); ``stamp_s`` gives float seconds.
* Quaternions are scalar-first ``[w, x, y, z]`` on the numpy side and ``x, y, z, w`` in
  messages; the conversion happens here and nowhere else.
* SI units throughout: rad, rad/s, m, m/s, m/s², T.
* ``sensor_msgs/Imu`` without an orientation has ``orientation_covariance[0] = -1``
  (REP-145); :class:`ImuRecord` then has ``orientation_wxyz = None``.
* ``sensor_msgs/Range`` readings outside ``[min_range, max_range]`` are ``-inf`` (too
  close) or ``+inf`` (no return), REP-117; readers should discard them.
* ``nav_msgs/Odometry`` follows REP-105: pose in ``header.frame_id``, twist in
  ``child_frame_id``. For the simulator truth (``sim/truth/odom``) that is the pose of HO
  from the anchor (``tether_anchor``, ENU axes) and the inertial velocity of HO and the
  body rates in ``base_link`` axes; for the platform (``platform/odom``) the pose of S in
  ``world`` and its inertial velocity and rates in the platform's axes (rotate by the
  pose's orientation to get ``vS`` in ENU).

Reading: :class:`BagReader` opens a bag directory, checks that the wanted topics exist
with the wanted types (clear :class:`BagError` otherwise), and yields typed records
(:class:`ImuRecord`, :class:`JointStateRecord`, ...) in log-time order, or stacks one
topic into numpy arrays (:meth:`BagReader.arrays`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
import os
from pathlib import Path
from typing import Any, Union

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores
import yaml

__all__ = [
    'CLOCK', 'IMU', 'JOINT_STATE', 'MAGNETIC_FIELD', 'ODOMETRY', 'POSE_STAMPED',
    'QOS_PROFILES', 'RANGE', 'SUPPORTED_TYPES', 'TYPESTORE', 'BagError', 'BagReader',
    'BagWriter', 'ClockRecord', 'ImuRecord',
    'JointStateRecord', 'MagneticFieldRecord', 'OdometryRecord', 'PoseRecord', 'RangeRecord',
    'Record', 'TopicArrays', 'clock_message', 'imu_message', 'joint_state_message',
    'magnetic_field_message', 'odometry_message', 'pose_stamped_message', 'range_message',
    'record_from_message', 'serialize', 'topic_name',
]

#: The ROS 2 Jazzy message definitions of ``rosbags``.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

IMU = 'sensor_msgs/msg/Imu'
JOINT_STATE = 'sensor_msgs/msg/JointState'
MAGNETIC_FIELD = 'sensor_msgs/msg/MagneticField'
RANGE = 'sensor_msgs/msg/Range'
ODOMETRY = 'nav_msgs/msg/Odometry'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
CLOCK = 'rosgraph_msgs/msg/Clock'

_T = TYPESTORE.types
_Time = _T['builtin_interfaces/msg/Time']
_Header = _T['std_msgs/msg/Header']
_Vector3 = _T['geometry_msgs/msg/Vector3']
_Point = _T['geometry_msgs/msg/Point']
_Quaternion = _T['geometry_msgs/msg/Quaternion']
_Pose = _T['geometry_msgs/msg/Pose']
_PoseWithCovariance = _T['geometry_msgs/msg/PoseWithCovariance']
_Twist = _T['geometry_msgs/msg/Twist']
_TwistWithCovariance = _T['geometry_msgs/msg/TwistWithCovariance']
_NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)
_NS = 1_000_000_000


class BagError(ValueError):
    """A bag that cannot be read as asked, with the reason."""


def topic_name(topic: str) -> str:
    """Fully qualified topic name, as rosbag2 stores it: ``imu/data`` -> ``/imu/data``."""
    return topic if topic.startswith('/') else '/' + topic


def serialize(msg: Any) -> bytes:
    """CDR bytes of a message (what a bag stores and what rclpy can publish raw)."""
    return bytes(TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


# ---------------------------------------------------------------------------------------
# numpy -> message


def _header(stamp_ns: int, frame_id: str) -> Any:
    sec, nanosec = divmod(int(stamp_ns), _NS)
    return _Header(stamp=_Time(sec=sec, nanosec=nanosec), frame_id=frame_id)


def _vector3(v: Any) -> Any:
    return _Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quaternion(wxyz: Any) -> Any:
    return _Quaternion(x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3]), w=float(wxyz[0]))


def _covariance(value: Any, n: int) -> np.ndarray:
    """Row-major n x n covariance from None (zeros: unknown), a diagonal or a matrix."""
    if value is None:
        return np.zeros(n * n)
    a = np.asarray(value, dtype=float)
    if a.shape == (n,):
        a = np.diag(a)
    if a.shape == (n * n,):
        return a.copy()
    if a.shape != (n, n):
        raise ValueError(f'covariance must be {n} diagonal entries or {n}x{n}, got {a.shape}')
    return a.reshape(-1)


def imu_message(stamp_ns: int, frame_id: str, angular_velocity_rad_s: Any,
                linear_acceleration_m_s2: Any, angular_velocity_covariance: Any = None,
                linear_acceleration_covariance: Any = None,
                orientation_wxyz: Any = None, orientation_covariance: Any = None) -> Any:
    """
    Build a ``sensor_msgs/Imu``.

    Parameters
    ----------
    stamp_ns
        Header stamp, ns.
    frame_id
        IMU frame.
    angular_velocity_rad_s
        ``(3,)`` body rates, rad/s.
    linear_acceleration_m_s2
        ``(3,)`` specific force, m/s² (+g up at rest).
    angular_velocity_covariance, linear_acceleration_covariance
        3 diagonal entries or a 3x3 matrix; None: zeros (unknown).
    orientation_wxyz
        ``[w, x, y, z]``, or None: no orientation (``orientation_covariance[0] = -1``).
    orientation_covariance
        As the others, used only with an orientation.

    Returns
    -------
    object
        The message.

    """
    if orientation_wxyz is None:
        orientation, orientation_cov = _Quaternion(x=0.0, y=0.0, z=0.0, w=1.0), _NO_ORIENTATION
    else:
        orientation = _quaternion(orientation_wxyz)
        orientation_cov = _covariance(orientation_covariance, 3)
    return _T[IMU](header=_header(stamp_ns, frame_id), orientation=orientation,
                   orientation_covariance=orientation_cov.copy(),
                   angular_velocity=_vector3(angular_velocity_rad_s),
                   angular_velocity_covariance=_covariance(angular_velocity_covariance, 3),
                   linear_acceleration=_vector3(linear_acceleration_m_s2),
                   linear_acceleration_covariance=_covariance(linear_acceleration_covariance,
                                                              3))


def joint_state_message(stamp_ns: int, frame_id: str, names: Sequence[str], position: Any,
                        velocity: Any = (), effort: Any = ()) -> Any:
    """
    Build a ``sensor_msgs/JointState``.

    Parameters
    ----------
    stamp_ns
        Header stamp, ns.
    frame_id
        Header frame.
    names
        Joint (entry) names.
    position
        One value per name (rad for angles, m for lengths, SI for other entries).
    velocity, effort
        Empty, or one value per name.

    Returns
    -------
    object
        The message.

    """
    position = np.asarray(position, dtype=np.float64).reshape(-1)
    velocity = np.asarray(velocity, dtype=np.float64).reshape(-1)
    effort = np.asarray(effort, dtype=np.float64).reshape(-1)
    for what, values in (('position', position), ('velocity', velocity), ('effort', effort)):
        if values.size not in (0, len(names)) or (what == 'position' and
                                                  values.size != len(names)):
            raise ValueError(f'joint state {what} has {values.size} values for '
                             f'{len(names)} names')
    return _T[JOINT_STATE](header=_header(stamp_ns, frame_id), name=list(names),
                           position=position, velocity=velocity, effort=effort)


def magnetic_field_message(stamp_ns: int, frame_id: str, field_T: Any,
                           covariance: Any = None) -> Any:
    """
    Build a ``sensor_msgs/MagneticField``.

    Parameters
    ----------
    stamp_ns
        Header stamp, ns.
    frame_id
        Sensor frame.
    field_T
        ``(3,)`` field, T.
    covariance
        3 diagonal entries or 3x3, T²; None: zeros (unknown).

    Returns
    -------
    object
        The message.

    """
    return _T[MAGNETIC_FIELD](header=_header(stamp_ns, frame_id),
                              magnetic_field=_vector3(field_T),
                              magnetic_field_covariance=_covariance(covariance, 3))


def range_message(stamp_ns: int, frame_id: str, range_m: float, min_range_m: float,
                  max_range_m: float, field_of_view_rad: float = 0.0,
                  variance_m2: float = 0.0, radiation_type: int = 0) -> Any:
    """
    Build a ``sensor_msgs/Range``.

    Parameters
    ----------
    stamp_ns
        Header stamp, ns.
    frame_id
        Sensor frame.
    range_m
        Reading, m (``-inf``/``+inf`` out of span, REP-117).
    min_range_m, max_range_m
        The sensor's span, m.
    field_of_view_rad
        Beam width, rad.
    variance_m2
        Reading variance, m² (0: unknown).
    radiation_type
        ``ULTRASOUND`` (0) or ``INFRARED`` (1); the message has no radar type.

    Returns
    -------
    object
        The message.

    """
    return _T[RANGE](header=_header(stamp_ns, frame_id), radiation_type=int(radiation_type),
                     field_of_view=float(field_of_view_rad), min_range=float(min_range_m),
                     max_range=float(max_range_m), range=float(range_m),
                     variance=float(variance_m2))


def odometry_message(stamp_ns: int, frame_id: str, child_frame_id: str, position_m: Any,
                     orientation_wxyz: Any, linear_velocity_m_s: Any,
                     angular_velocity_rad_s: Any, pose_covariance: Any = None,
                     twist_covariance: Any = None) -> Any:
    """
    Build a ``nav_msgs/Odometry``.

    Parameters
    ----------
    stamp_ns
        Header stamp, ns.
    frame_id
        Frame of the pose.
    child_frame_id
        Frame of the body (REP-105: the frame of the twist).
    position_m
        ``(3,)`` in ``frame_id``.
    orientation_wxyz
        ``[w, x, y, z]``, child to parent.
    linear_velocity_m_s, angular_velocity_rad_s
        ``(3,)`` each, in the axes the topic documents.
    pose_covariance, twist_covariance
        6 diagonal entries or 6x6; None: zeros.

    Returns
    -------
    object
        The message.

    """
    pose = _PoseWithCovariance(
        pose=_Pose(position=_Point(x=float(position_m[0]), y=float(position_m[1]),
                                   z=float(position_m[2])),
                   orientation=_quaternion(orientation_wxyz)),
        covariance=_covariance(pose_covariance, 6))
    twist = _TwistWithCovariance(
        twist=_Twist(linear=_vector3(linear_velocity_m_s),
                     angular=_vector3(angular_velocity_rad_s)),
        covariance=_covariance(twist_covariance, 6))
    return _T[ODOMETRY](header=_header(stamp_ns, frame_id), child_frame_id=child_frame_id,
                        pose=pose, twist=twist)


def pose_stamped_message(stamp_ns: int, frame_id: str, position_m: Any,
                         orientation_wxyz: Any) -> Any:
    """
    Build a ``geometry_msgs/PoseStamped``.

    Parameters
    ----------
    stamp_ns
        Header stamp, ns.
    frame_id
        Frame of the pose.
    position_m
        ``(3,)``.
    orientation_wxyz
        ``[w, x, y, z]``.

    Returns
    -------
    object
        The message.

    """
    return _T[POSE_STAMPED](
        header=_header(stamp_ns, frame_id),
        pose=_Pose(position=_Point(x=float(position_m[0]), y=float(position_m[1]),
                                   z=float(position_m[2])),
                   orientation=_quaternion(orientation_wxyz)))


def clock_message(stamp_ns: int) -> Any:
    """Build a ``rosgraph_msgs/Clock`` for time ``stamp_ns`` (ns)."""
    sec, nanosec = divmod(int(stamp_ns), _NS)
    return _T[CLOCK](clock=_Time(sec=sec, nanosec=nanosec))


# ---------------------------------------------------------------------------------------
# message -> numpy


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
        BagError
            A name is missing.

        """
        index = {n: i for i, n in enumerate(self.names)}
        missing = [n for n in names if n not in index]
        if missing:
            raise BagError(f'joint state has no entry {", ".join(map(repr, missing))} '
                           f'(it has: {", ".join(self.names) or "none"})')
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
    return JointStateRecord(_ns(m.header.stamp), m.header.frame_id, tuple(m.name),
                            np.asarray(m.position, dtype=float),
                            np.asarray(m.velocity, dtype=float),
                            np.asarray(m.effort, dtype=float))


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
    BagError
        A type this module does not convert.

    """
    msgtype = msgtype or getattr(msg, '__msgtype__', None)
    try:
        return _CONVERTERS[msgtype](msg)
    except KeyError:
        raise BagError(f'cannot convert {msgtype!r} messages (supported: '
                       f'{", ".join(SUPPORTED_TYPES)})') from None


# ---------------------------------------------------------------------------------------
# stacking


@dataclass(frozen=True)
class TopicArrays:
    """
    One topic stacked into arrays, one row per message, in log-time order.

    ``stamp_ns`` (int64 header stamps), ``log_time_ns`` (when recorded) and named fields:
    Imu ``angular_velocity_rad_s``, ``linear_acceleration_m_s2`` (n, 3),
    ``orientation_wxyz`` (n, 4, NaN without an orientation); JointState ``position``,
    ``velocity`` (n, k; NaN where empty) with ``names``; MagneticField ``field_T``;
    Range ``range_m``, ``min_range_m``, ``max_range_m``; Odometry ``position_m``,
    ``orientation_wxyz``, ``linear_velocity_m_s``, ``angular_velocity_rad_s``;
    PoseStamped ``position_m``, ``orientation_wxyz``.
    """

    topic: str
    msgtype: str
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    fields: dict[str, np.ndarray]
    names: tuple[str, ...] = ()
    frame_id: str = ''

    def __getitem__(self, name: str) -> np.ndarray:
        """Field by name."""
        try:
            return self.fields[name]
        except KeyError:
            raise KeyError(f'{self.topic} ({self.msgtype}) has no field {name!r}; it has '
                           f'{", ".join(self.fields)}') from None

    def __len__(self) -> int:
        """Return the number of messages."""
        return len(self.stamp_ns)

    @property
    def stamp_s(self) -> np.ndarray:
        """Header stamps in s."""
        return self.stamp_ns * 1e-9


def _stack(topic: str, msgtype: str, log_times: list[int], records: list[Any]) -> TopicArrays:
    stamps = np.array([r.stamp_ns for r in records], dtype=np.int64)
    logs = np.array(log_times, dtype=np.int64)
    frame = getattr(records[0], 'frame_id', '') if records else ''

    def rows(attr: str, width: int) -> np.ndarray:
        return np.array([getattr(r, attr) for r in records], dtype=float).reshape(-1, width)

    names: tuple[str, ...] = ()
    if msgtype == IMU:
        orient = np.array([r.orientation_wxyz if r.orientation_wxyz is not None
                           else np.full(4, np.nan) for r in records]).reshape(-1, 4)
        fields = {'angular_velocity_rad_s': rows('angular_velocity_rad_s', 3),
                  'linear_acceleration_m_s2': rows('linear_acceleration_m_s2', 3),
                  'orientation_wxyz': orient}
    elif msgtype == JOINT_STATE:
        names = records[0].names if records else ()
        k = len(names)
        position = np.full((len(records), k), np.nan)
        velocity = np.full((len(records), k), np.nan)
        for i, r in enumerate(records):
            if r.names != names:
                raise BagError(f'{topic}: message {i} has entries {r.names}, the first had '
                               f'{names}; stack by name with records() instead')
            position[i] = r.position
            if r.velocity.size:
                velocity[i] = r.velocity
        fields = {'position': position, 'velocity': velocity}
    elif msgtype == MAGNETIC_FIELD:
        fields = {'field_T': rows('field_T', 3)}
    elif msgtype == RANGE:
        fields = {'range_m': rows('range_m', 1)[:, 0],
                  'min_range_m': rows('min_range_m', 1)[:, 0],
                  'max_range_m': rows('max_range_m', 1)[:, 0]}
    elif msgtype == ODOMETRY:
        fields = {'position_m': rows('position_m', 3),
                  'orientation_wxyz': rows('orientation_wxyz', 4),
                  'linear_velocity_m_s': rows('linear_velocity_m_s', 3),
                  'angular_velocity_rad_s': rows('angular_velocity_rad_s', 3)}
    elif msgtype == POSE_STAMPED:
        fields = {'position_m': rows('position_m', 3),
                  'orientation_wxyz': rows('orientation_wxyz', 4)}
    else:
        fields = {}
    return TopicArrays(topic, msgtype, stamps, logs, fields, names, frame)


# ---------------------------------------------------------------------------------------
# reading


class BagReader:
    """
    A rosbag2 directory (MCAP or sqlite3), read with ``rosbags``.

    Use as a context manager::

        with BagReader('bags/experiment1_seed1') as bag:
            bag.require({'imu/data': IMU})
            for topic, log_time_ns, record in bag.records(['imu/data', 'altimeter']):
                ...
            imu = bag.arrays('imu/data', IMU)

    Topic names may be given with or without the leading slash.

    Parameters
    ----------
    path
        The bag directory.

    Raises
    ------
    BagError
        Not a readable bag.

    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'no bag at {self.path}')
        if self.path.is_dir() and not (self.path / 'metadata.yaml').is_file():
            raise BagError(f'{self.path} is not a rosbag2 directory (no metadata.yaml)')
        try:
            self._reader = AnyReader([self.path], default_typestore=TYPESTORE)
            self._reader.open()
        except Exception as exc:  # noqa: B902  rosbags raises many types; name the bag
            raise BagError(f'cannot open bag {self.path}: {exc}') from exc
        self._connections = {}
        for c in self._reader.connections:
            self._connections.setdefault(topic_name(c.topic), []).append(c)

    def __enter__(self) -> BagReader:
        """Return self."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Close the bag."""
        self.close()

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()

    @property
    def topics(self) -> dict[str, str]:
        """Topic (fully qualified) -> message type."""
        return {t: cs[0].msgtype for t, cs in self._connections.items()}

    def message_count(self, topic: str) -> int:
        """Count the messages on a topic (0 if absent)."""
        return sum(c.msgcount for c in self._connections.get(topic_name(topic), ()))

    @property
    def start_ns(self) -> int:
        """Log time of the first message, ns."""
        return int(self._reader.start_time)

    @property
    def end_ns(self) -> int:
        """Log time of the last message, ns (rosbags' end time is exclusive)."""
        return int(self._reader.end_time) - 1

    @property
    def custom_data(self) -> dict[str, str]:
        """Return ``custom_data`` of ``metadata.yaml`` (empty if none, or not rosbag2)."""
        try:
            with open(self.path / 'metadata.yaml', encoding='utf-8') as stream:
                info = yaml.safe_load(stream)['rosbag2_bagfile_information']
        except (OSError, KeyError, TypeError, yaml.YAMLError):
            return {}
        return dict(info.get('custom_data') or {})

    def require(self, expected: Mapping[str, str] | Iterable[str]) -> None:
        """
        Check that topics exist, and have the given types.

        Parameters
        ----------
        expected
            Topic -> message type, or just topics.

        Raises
        ------
        BagError
            A topic is missing or has another type; the message lists what the bag has.

        """
        wanted = (dict(expected) if isinstance(expected, Mapping)
                  else dict.fromkeys(expected))
        have = self.topics
        for topic, msgtype in wanted.items():
            name = topic_name(topic)
            if name not in have:
                listing = ', '.join(f'{t} ({m})' for t, m in sorted(have.items()))
                raise BagError(f'bag {self.path} has no topic {name!r}; it has: '
                               f'{listing or "no topics"}')
            if msgtype is not None and have[name] != msgtype:
                raise BagError(f'topic {name!r} in bag {self.path} has type {have[name]}, '
                               f'expected {msgtype}')
            if have[name] not in _CONVERTERS:
                raise BagError(f'topic {name!r} in bag {self.path} has type {have[name]}, '
                               f'which tethered_ukf.bag does not convert')

    def records(self, topics: Mapping[str, str] | Iterable[str] | None = None
                ) -> Iterator[tuple[str, int, Record]]:
        """
        Typed records of some topics, in log-time order.

        Parameters
        ----------
        topics
            Topic -> expected type, or topics, or None for every topic of a supported type.
            Each is checked first (:meth:`require`).

        Yields
        ------
        tuple
            ``(topic, log_time_ns, record)`` with the topic fully qualified.

        """
        if topics is None:
            names = [t for t, m in self.topics.items() if m in _CONVERTERS]
        else:
            self.require(topics)
            names = [topic_name(t) for t in topics]
        connections = [c for t in names for c in self._connections[t]]
        for connection, log_time, raw in self._reader.messages(connections=connections):
            msg = self._reader.deserialize(raw, connection.msgtype)
            yield topic_name(connection.topic), int(log_time), _CONVERTERS[connection.msgtype](msg)

    def raw_messages(self, topics: Mapping[str, str] | Iterable[str] | None = None, *,
                     start_ns: int | None = None, stop_ns: int | None = None
                     ) -> Iterator[tuple[str, int, str, bytes]]:
        """
        Yield the serialised messages of some topics in log-time order, undeserialised.

        Unlike :meth:`records` this takes topics of any type (a bag player or a copy needs
        no converter), so only presence and, when given, the type are checked.

        Parameters
        ----------
        topics
            Topic -> expected type, or topics, or None for every topic.
        start_ns, stop_ns
            Only messages logged in ``[start_ns, stop_ns)``; None: from the start / to the end.

        Yields
        ------
        tuple
            ``(topic, log_time_ns, msgtype, data)`` with the topic fully qualified and
            ``data`` the CDR bytes as stored.

        Raises
        ------
        BagError
            A topic is missing or has another type than the one given.

        """
        have = self.topics
        if topics is None:
            names = list(have)
        else:
            wanted = dict(topics) if isinstance(topics, Mapping) else dict.fromkeys(topics)
            names = []
            for topic, msgtype in wanted.items():
                name = topic_name(topic)
                if name not in have:
                    listing = ', '.join(f'{t} ({m})' for t, m in sorted(have.items()))
                    raise BagError(f'bag {self.path} has no topic {name!r}; it has: '
                                   f'{listing or "no topics"}')
                if msgtype is not None and have[name] != msgtype:
                    raise BagError(f'topic {name!r} in bag {self.path} has type '
                                   f'{have[name]}, expected {msgtype}')
                names.append(name)
        connections = [c for t in names for c in self._connections[t]]
        for connection, log_time, raw in self._reader.messages(
                connections=connections, start=start_ns, stop=stop_ns):
            yield topic_name(connection.topic), int(log_time), connection.msgtype, bytes(raw)

    def offered_qos(self, topic: str) -> list[Qos]:
        """
        Return the QoS profiles offered by a topic's recorded publishers (empty: unknown).

        Parameters
        ----------
        topic
            The topic.

        Returns
        -------
        list
            ``rosbags.interfaces.Qos`` profiles, as ``metadata.yaml`` stores them.

        """
        profiles: list[Qos] = []
        for connection in self._connections.get(topic_name(topic), ()):
            profiles += list(getattr(connection.ext, 'offered_qos_profiles', None) or ())
        return profiles

    def read(self, topic: str, msgtype: str | None = None) -> list[Record]:
        """
        Every record of one topic, in log-time order.

        Parameters
        ----------
        topic
            The topic.
        msgtype
            Its expected type (None: any supported type).

        Returns
        -------
        list
            The records.

        """
        return [r for _, _, r in self.records({topic: msgtype} if msgtype else [topic])]

    def arrays(self, topic: str, msgtype: str | None = None) -> TopicArrays:
        """
        Stack one topic into numpy arrays, as :class:`TopicArrays` describes.

        Parameters
        ----------
        topic
            The topic.
        msgtype
            Its expected type (None: any supported type).

        Returns
        -------
        TopicArrays
            The stacked messages.

        """
        self.require({topic: msgtype} if msgtype else [topic])
        name = topic_name(topic)
        logs, records = [], []
        for _, log_time, record in self.records([name]):
            logs.append(log_time)
            records.append(record)
        return _stack(name, self.topics[name], logs, records)


# ---------------------------------------------------------------------------------------
# writing

_ZERO = QosTime(0, 0)


def _qos(reliable: bool, transient_local: bool = False, depth: int = 10) -> Qos:
    return Qos(QosHistory.KEEP_LAST, depth,
               QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
               _ZERO, _ZERO, QosLiveliness.AUTOMATIC, _ZERO, False)


#: Offered QoS recorded with a topic: what ``ros2 bag play`` will publish with.
QOS_PROFILES = {
    'sensor': _qos(reliable=False, depth=5),     # rclpy's qos_profile_sensor_data
    'reliable': _qos(reliable=True),
    'latched': _qos(reliable=True, transient_local=True, depth=1),
}


class BagWriter:
    """
    Write a new rosbag2 directory with ``rosbags``.

    Parameters
    ----------
    path
        The bag directory to create (it must not exist).
    topics
        ``(topic, msgtype)`` or ``(topic, msgtype, qos)`` with ``qos`` a key of
        :data:`QOS_PROFILES`; topics are stored fully qualified.
    storage
        ``mcap`` (default) or ``sqlite3``.
    compress
        zstd compression: of each MCAP chunk (storage-level, readable by every MCAP
        reader), or of each message for sqlite3.
    custom_data
        String key -> string value, stored in ``metadata.yaml``.

    """

    def __init__(self, path: str | os.PathLike, topics: Iterable[Sequence[str]],
                 storage: str = 'mcap', compress: bool = True,
                 custom_data: Mapping[str, str] | None = None) -> None:
        plugins = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise BagError(f'unknown storage {storage!r}; use mcap or sqlite3')
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'{self.path} exists already; not overwriting it')
        self._writer = Writer(self.path, version=Writer.VERSION_LATEST,
                              storage_plugin=plugins[storage])
        if compress:
            mode = CompressionMode.STORAGE if storage == 'mcap' else CompressionMode.MESSAGE
            self._writer.set_compression(mode, CompressionFormat.ZSTD)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._topics = [tuple(t) for t in topics]
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}

    def __enter__(self) -> BagWriter:
        """Open the bag and add the topics."""
        self._writer.open()
        for entry in self._topics:
            topic, msgtype = entry[0], entry[1]
            qos = QOS_PROFILES[entry[2]] if len(entry) > 2 else QOS_PROFILES['reliable']
            name = topic_name(topic)
            self._connections[name] = self._writer.add_connection(
                name, msgtype, typestore=TYPESTORE, offered_qos_profiles=[qos])
            self.counts[name] = 0
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        """Finish the bag (or abandon it after an error)."""
        if exc_type is None:
            self._writer.close()
        else:
            self._writer.abort()

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """
        Write one message.

        Parameters
        ----------
        topic
            A topic given to the constructor.
        stamp_ns
            Log time, ns (the simulator uses the header stamp).
        msg
            A :data:`TYPESTORE` message (or its CDR bytes).

        """
        name = topic_name(topic)
        try:
            connection = self._connections[name]
        except KeyError:
            raise BagError(f'topic {name!r} was not declared to the writer') from None
        data = msg if isinstance(msg, (bytes, bytearray, memoryview)) else serialize(msg)
        self._writer.write(connection, int(stamp_ns), data)
        self.counts[name] += 1
