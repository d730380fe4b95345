"""
TF in bags: ``/tf`` and ``/tf_static`` as ``tf2_msgs/TFMessage``, written with ``rosbags``.

A :class:`Transform` is one ``parent -> child`` transform at a stamp (numpy, scalar-first
quaternion); :func:`tf_message` makes the message a bag stores, :class:`TfWriter` declares
the two topics to a :class:`~tethered_ukf.bag.BagWriter` (``/tf`` reliable, ``/tf_static``
transient local as ``tf2_ros``'s static broadcaster offers it) and writes them, so that
Foxglove's 3D panel or RViz can place every frame of a replayed or simulated bag. The live
node publishes the same transforms (:mod:`tethered_ukf.nodes.estimator_node`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
import math
from typing import Any, TYPE_CHECKING

import numpy as np

from .cdr import tf_cdr
from .messages import _header, _quaternion, _T, _vector3
from .records import OdometryRecord

if TYPE_CHECKING:
    from .writer import BagWriter

__all__ = ['TF_MESSAGE', 'TF_STATIC_TOPIC', 'TF_TOPIC', 'TF_TOPICS', 'TfWriter', 'Transform',
           'odometry_transforms', 'tf_message', 'transform_from_message']

TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
TF_TOPIC = '/tf'
TF_STATIC_TOPIC = '/tf_static'
#: ``(topic, msgtype, qos)`` for :class:`~tethered_ukf.bag.BagWriter`.
TF_TOPICS = ((TF_TOPIC, TF_MESSAGE, 'reliable'), (TF_STATIC_TOPIC, TF_MESSAGE, 'latched'))
#: Scalar-first quaternion -> its conjugate, elementwise.
_CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Transform:
    """
    The pose of ``child`` in ``parent`` at ``stamp_ns``: what one TransformStamped carries.

    ``translation_m`` (3,) is the child's origin in parent axes; ``rotation_wxyz`` (4,)
    rotates child axes to parent axes (a vector in the child is ``R v`` in the parent).
    """

    stamp_ns: int
    parent: str
    child: str
    translation_m: np.ndarray
    rotation_wxyz: np.ndarray


def tf_message(transforms: Iterable[Transform]) -> Any:
    """Build a ``tf2_msgs/TFMessage`` (rosbags) of some transforms."""
    stamped = [_T['geometry_msgs/msg/TransformStamped'](
        header=_header(t.stamp_ns, t.parent), child_frame_id=t.child,
        transform=_T['geometry_msgs/msg/Transform'](
            translation=_vector3(t.translation_m), rotation=_quaternion(t.rotation_wxyz)))
        for t in transforms]
    return _T[TF_MESSAGE](transforms=stamped)


def transform_from_message(msg: Any) -> Transform:
    """Read one ``geometry_msgs/TransformStamped`` (rosbags or rclpy) into a Transform."""
    stamp = msg.header.stamp
    tr, rot = msg.transform.translation, msg.transform.rotation
    return Transform(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec), msg.header.frame_id,
                     msg.child_frame_id, np.array([tr.x, tr.y, tr.z]),
                     np.array([rot.w, rot.x, rot.y, rot.z]))


def odometry_transforms(record: OdometryRecord, anchor: str | None = None,
                        include_odometry: bool = True) -> list[Transform]:
    """
    Return the platform chain a platform odometry message gives.

    Parameters
    ----------
    record
        A ``platform/odom`` record: pose of the platform (``child_frame_id``) in
        ``frame_id`` (the world).
    anchor
        The anchor frame (ENU axes at the platform's origin), or None: none.
    include_odometry
        Give ``frame_id -> child_frame_id`` itself (a bag; live, whoever publishes the
        platform odometry owns it).

    Returns
    -------
    list of Transform
        ``world -> platform`` and/or ``platform -> anchor`` (no translation, the inverse of
        the platform attitude, so that the anchor keeps the world's axes).

    """
    q = np.asarray(record.orientation_wxyz, dtype=float)
    # numpy.linalg.norm without its wrapper: the same dot of the raveled array, and sqrt
    flat = q.ravel()
    norm = math.sqrt(flat.dot(flat))
    if not np.isfinite(q).all() or norm == 0.0:
        return []
    q = q / norm
    out = []
    if include_odometry:
        out.append(Transform(record.stamp_ns, record.frame_id, record.child_frame_id,
                             np.asarray(record.position_m, dtype=float), q))
    if anchor is not None and anchor != record.child_frame_id:
        out.append(Transform(record.stamp_ns, record.child_frame_id, anchor, np.zeros(3),
                             q * _CONJUGATE))
    return out


class TfWriter:
    """
    Write transforms to the ``/tf`` and ``/tf_static`` topics of a bag.

    Parameters
    ----------
    writer
        An open bag writer to which :data:`TF_TOPICS` were declared.

    """

    def __init__(self, writer: BagWriter) -> None:
        self._writer = writer
        self.written_static = False

    @staticmethod
    def topics() -> Sequence[tuple[str, str, str]]:
        """Return the ``(topic, msgtype, qos)`` entries to declare to the bag writer."""
        return TF_TOPICS

    def write(self, transforms: Sequence[Transform], log_ns: int | None = None) -> None:
        """Write one ``/tf`` message of ``transforms`` (log time: the first stamp)."""
        if transforms:
            stamp = transforms[0].stamp_ns if log_ns is None else log_ns
            # the CDR of tf_message(transforms), written directly (tethered_ukf.bag.cdr)
            self._writer.write(TF_TOPIC, stamp, tf_cdr(transforms))

    def write_static(self, transforms: Sequence[Transform], log_ns: int) -> None:
        """Write the one ``/tf_static`` message (latched: a late subscriber still gets it)."""
        if transforms:
            # tf_message(transforms)'s CDR (rosbags' serialiser for it is generated on its
            # first use, 33 ms here)
            self._writer.write(TF_STATIC_TOPIC, log_ns, tf_cdr(transforms))
            self.written_static = True
