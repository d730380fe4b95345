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
topic into numpy arrays (:meth:`BagReader.arrays`). A damaged bag is read as far as it
goes: bad messages are skipped and counted, a cut MCAP file is salvaged up to its last
whole chunk, and :attr:`BagReader.problems` (:class:`ReadProblems`) says what was lost.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .arrays import TopicArrays
from .errors import BagError, RecordError
from .messages import (CLOCK, clock_message, IMU, imu_message, jazzy_typestore, JOINT_STATE,
                       joint_state_message, MAGNETIC_FIELD, magnetic_field_message, ODOMETRY,
                       odometry_message, POSE_STAMPED, pose_stamped_message,
                       POSE_WITH_COVARIANCE_STAMPED, pose_with_covariance_stamped_message,
                       RANGE, range_message, serialize, topic_name, VECTOR3_STAMPED,
                       vector3_stamped_message)
from .records import (ClockRecord, ImuRecord, JointStateRecord, MagneticFieldRecord,
                      OdometryRecord, PoseRecord, RangeRecord, Record, record_from_cdr,
                      record_from_message, SUPPORTED_TYPES)
from ..lazy_names import lazy_names

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

    from .reader import BagReader, ReadProblems
    from .writer import BagWriter, QOS_PROFILES

    TYPESTORE: Typestore

# Imported when first used (PEP 562): the reader and the writer bring rosbags' bag
# classes and the MCAP library, the type store every distribution's definitions, 0.3 s of
# a live node's start that only decodes and converts messages.
_LAZY = {'BagReader': 'reader', 'ReadProblems': 'reader', 'BagWriter': 'writer',
         'QOS_PROFILES': 'writer', 'TYPESTORE': 'messages'}

__getattr__, __dir__ = lazy_names(__name__, _LAZY, globals())


__all__ = [
    'CLOCK', 'IMU', 'JOINT_STATE', 'MAGNETIC_FIELD', 'ODOMETRY', 'POSE_STAMPED',
    'POSE_WITH_COVARIANCE_STAMPED', 'QOS_PROFILES', 'RANGE', 'VECTOR3_STAMPED',
    'SUPPORTED_TYPES', 'TYPESTORE', 'BagError', 'BagReader',
    'BagWriter', 'ClockRecord', 'ImuRecord', 'ReadProblems', 'RecordError',
    'JointStateRecord', 'MagneticFieldRecord', 'OdometryRecord', 'PoseRecord', 'RangeRecord',
    'Record', 'TopicArrays', 'clock_message', 'imu_message', 'joint_state_message',
    'magnetic_field_message', 'odometry_message', 'pose_stamped_message',
    'pose_with_covariance_stamped_message', 'range_message', 'record_from_cdr',
    'jazzy_typestore', 'record_from_message', 'serialize', 'topic_name',
    'vector3_stamped_message',
]
