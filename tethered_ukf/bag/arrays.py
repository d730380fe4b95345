"""One topic's records stacked into numpy arrays (:class:`TopicArrays`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import BagError
from .messages import IMU, JOINT_STATE, MAGNETIC_FIELD, ODOMETRY, POSE_STAMPED, RANGE

__all__ = ['TopicArrays']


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


def _stack(topic: str, msgtype: str, log_times: list[int], records: list[Any],
           first_index: int = 0, joint_names: tuple[str, ...] | None = None) -> TopicArrays:
    """
    Stack records of one topic; ``first_index``, ``joint_names``: those of an earlier chunk.

    A JointState topic must name the same joints in every message (``joint_names``, when
    given, are the first message's, from the first chunk).
    """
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
        names = joint_names if joint_names is not None else (
            records[0].names if records else ())
        k = len(names)
        position = np.full((len(records), k), np.nan)
        velocity = np.full((len(records), k), np.nan)
        for i, r in enumerate(records):
            if r.names != names:
                raise BagError(f'{topic}: message {first_index + i} has entries {r.names}, '
                               'the first had '
                               f'{names}; stack by name with records() instead')
            if r.position.size:     # empty (legal in a JointState) stays NaN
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


def _concatenate(chunks: list[TopicArrays]) -> TopicArrays:
    """Join chunks of one topic stacked by :func:`_stack`, in order (at least one)."""
    if len(chunks) == 1:
        return chunks[0]
    first = chunks[0]
    return TopicArrays(first.topic, first.msgtype,
                       np.concatenate([c.stamp_ns for c in chunks]),
                       np.concatenate([c.log_time_ns for c in chunks]),
                       {k: np.concatenate([c.fields[k] for c in chunks]) for k in first.fields},
                       first.names, first.frame_id)
