"""
Message types, CDR and message builders: numpy -> ``rosbags`` Jazzy messages.

Quaternions are scalar-first ``[w, x, y, z]`` on the numpy side and ``x, y, z, w`` in
messages; stamps are integer nanoseconds.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import threading
from typing import Any, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    'CLOCK', 'IMU', 'JOINT_STATE', 'MAGNETIC_FIELD', 'ODOMETRY', 'POSE_STAMPED',
    'POSE_WITH_COVARIANCE_STAMPED', 'RANGE', 'TYPESTORE', 'VECTOR3_STAMPED', 'clock_message',
    'jazzy_typestore',
    'imu_message', 'joint_state_message', 'magnetic_field_message', 'odometry_message',
    'pose_stamped_message', 'pose_with_covariance_stamped_message', 'range_message',
    'serialize', 'topic_name', 'vector3_stamped_message',
]

#: The ROS 2 Jazzy message definitions of ``rosbags``: :func:`jazzy_typestore`, read
#: through this module's ``__getattr__`` so that importing the module does not build it.
TYPESTORE: Typestore


_STORE: list[Typestore] = []
_STORE_LOCK = threading.Lock()


def jazzy_typestore() -> Typestore:
    """
    Return the ROS 2 Jazzy message definitions of ``rosbags`` (``TYPESTORE``).

    Built on first use, not at import: the store imports every ROS 2 distribution's
    definitions (0.2 s here), which a live node that decodes its messages with
    :mod:`tethered_ukf.bag.cdr` does not need before its first estimate.
    """
    if not _STORE:
        with _STORE_LOCK:       # one build (0.2 s) when threads ask at once
            if not _STORE:
                from rosbags.typesys import get_typestore, Stores
                _STORE.append(get_typestore(Stores.ROS2_JAZZY))
    return _STORE[0]


def __getattr__(name: str) -> Any:
    # PEP 562: TYPESTORE is built when first read
    if name == 'TYPESTORE':
        return jazzy_typestore()
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


IMU = 'sensor_msgs/msg/Imu'
JOINT_STATE = 'sensor_msgs/msg/JointState'
MAGNETIC_FIELD = 'sensor_msgs/msg/MagneticField'
RANGE = 'sensor_msgs/msg/Range'
ODOMETRY = 'nav_msgs/msg/Odometry'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
POSE_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/PoseWithCovarianceStamped'
VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
CLOCK = 'rosgraph_msgs/msg/Clock'


class _JazzyTypes:
    """``TYPESTORE.types``, looked up when a message is built."""

    def __getitem__(self, msgtype: str) -> Any:
        return jazzy_typestore().types[msgtype]


def _builder(msgtype: str) -> Callable[..., Any]:
    def build(**fields: Any) -> Any:
        return _T[msgtype](**fields)
    return build


_T = _JazzyTypes()
_Time = _builder('builtin_interfaces/msg/Time')
_Header = _builder('std_msgs/msg/Header')
_Vector3 = _builder('geometry_msgs/msg/Vector3')
_Point = _builder('geometry_msgs/msg/Point')
_Quaternion = _builder('geometry_msgs/msg/Quaternion')
_Pose = _builder('geometry_msgs/msg/Pose')
_PoseWithCovariance = _builder('geometry_msgs/msg/PoseWithCovariance')
_Twist = _builder('geometry_msgs/msg/Twist')
_TwistWithCovariance = _builder('geometry_msgs/msg/TwistWithCovariance')
_NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)
_NS = 1_000_000_000


def topic_name(topic: str) -> str:
    """Fully qualified topic name, as rosbag2 stores it: ``imu/data`` -> ``/imu/data``."""
    return topic if topic.startswith('/') else '/' + topic


def serialize(msg: Any) -> bytes:
    """CDR bytes of a message (what a bag stores and what rclpy can publish raw)."""
    return bytes(jazzy_typestore().serialize_cdr(msg, msg.__msgtype__))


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


def pose_with_covariance_stamped_message(stamp_ns: int, frame_id: str, position_m: Any,
                                         orientation_wxyz: Any, covariance: Any) -> Any:
    """
    Build a ``geometry_msgs/PoseWithCovarianceStamped``.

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
    covariance
        6 diagonal entries or 6x6 (x, y, z, rotation about x, y, z).

    Returns
    -------
    object
        The message.

    """
    return _T[POSE_WITH_COVARIANCE_STAMPED](
        header=_header(stamp_ns, frame_id),
        pose=_PoseWithCovariance(
            pose=_Pose(position=_Point(x=float(position_m[0]), y=float(position_m[1]),
                                       z=float(position_m[2])),
                       orientation=_quaternion(orientation_wxyz)),
            covariance=_covariance(covariance, 6)))


def vector3_stamped_message(stamp_ns: int, frame_id: str, vector: Any) -> Any:
    """Build a ``geometry_msgs/Vector3Stamped`` of ``vector`` (3,)."""
    return _T[VECTOR3_STAMPED](header=_header(stamp_ns, frame_id), vector=_vector3(vector))


def clock_message(stamp_ns: int) -> Any:
    """Build a ``rosgraph_msgs/Clock`` for time ``stamp_ns`` (ns)."""
    sec, nanosec = divmod(int(stamp_ns), _NS)
    return _T[CLOCK](clock=_Time(sec=sec, nanosec=nanosec))
