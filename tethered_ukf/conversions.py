"""
Messages <-> estimator: input records to samples, estimates to output messages.

Both the live node and the offline replay go through these functions, so that they feed
the estimator and publish its results identically. Inputs arrive as the typed records of
:mod:`tethered_ukf.bag` (made from a rosbags or an rclpy message alike by
:func:`tethered_ukf.bag.record_from_message`); outputs are built as rosbags messages,
which a bag stores and which rclpy publishes as serialised CDR bytes.

Conventions: ``platform/odom`` follows REP-105, its twist in the child frame (the
platform's own axes); the platform velocity vS of eq. 46 is that twist rotated to ENU by
the platform attitude qS.

Outputs: ``tethered_ukf/odom`` (nav_msgs/Odometry: pose of ``base_link`` in
``tether_anchor`` with its covariance; the twist is in ``base_link`` axes as REP-105 asks,
but it is the inertial velocity of HO, relative to the world, not to the moving
anchor frame: REP-105's parent-relative twist would need the platform velocity, unknown in
``unknown`` mode), ``tethered_ukf/pose`` (PoseStamped), ``tethered_ukf/pose_with_covariance``
(PoseWithCovarianceStamped, the same pose and covariance as the odometry),
``tethered_ukf/tether`` (JointState, names ``encoder_joint_names`` plus
``tether_length_joint_name``: by default ``tether_q1``, ``tether_q2`` (rad), ``tether_q3``
(m), the names of the encoder input and of the simulator's truth; ``effort`` still holds
their standard deviations for the controllers of 0.1.0, deprecated) and
``tethered_ukf/tether_std`` (geometry_msgs/Vector3Stamped: x, y, z the standard deviations
of q1, q2 in rad and q3 in m).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
import math
from typing import Any

import numpy as np

from . import bag
from . import quaternion as quat
from .bag import cdr
from .bag.tf import Transform
from .estimator import Estimate
from .samples import (AltimeterSample, EncoderSample, ImuSample, MagnetometerSample,
                      PlatformSample, Sample)

__all__ = ['INPUT_TOPIC_PARAMETERS', 'INPUT_TYPES', 'OUTPUT_TYPES', 'TETHER_NAMES', 'Frames',
           'estimate_cdr', 'estimate_cdr_with_tf', 'estimate_messages', 'estimate_transforms',
           'sample_from_record']

#: Estimator input -> its message type.
INPUT_TYPES: dict[str, str] = {
    'imu': bag.IMU,
    'encoders': bag.JOINT_STATE,
    'magnetometer': bag.MAGNETIC_FIELD,
    'altimeter': bag.RANGE,
    'platform': bag.ODOMETRY,
}
#: Estimator input -> the parameter naming its topic.
INPUT_TOPIC_PARAMETERS: dict[str, str] = {
    'imu': 'topics.imu',
    'encoders': 'topics.encoders',
    'magnetometer': 'topics.magnetometer',
    'altimeter': 'topics.altimeter',
    'platform': 'topics.platform_odom',
}
#: Estimator output -> its message type.
OUTPUT_TYPES: dict[str, str] = {
    'odom': bag.ODOMETRY,
    'pose': bag.POSE_STAMPED,
    'tether': bag.JOINT_STATE,
    'pose_with_covariance': bag.POSE_WITH_COVARIANCE_STAMPED,
    'tether_std': bag.VECTOR3_STAMPED,
}
#: The default joint names of ``tethered_ukf/tether`` (those of the inputs and the truth;
#: 0.1.0 published ``q1``, ``q2``, ``q3``).
TETHER_NAMES = ('tether_q1', 'tether_q2', 'tether_q3')


def sample_from_record(sensor: str, record: Any,
                       joint_names: Sequence[str] = ('tether_q1', 'tether_q2')) -> Sample:
    """
    Convert the record of one input message to the estimator's sample.

    Parameters
    ----------
    sensor
        A key of :data:`INPUT_TYPES`.
    record
        The :mod:`tethered_ukf.bag` record of that sensor's message.
    joint_names
        The JointState entries holding q1 and q2.

    Returns
    -------
    Sample
        The sample; its values are not checked here (the estimator rejects bad ones).

    Raises
    ------
    tethered_ukf.bag.RecordError
        A JointState without the named entries (reason ``missing joint names``) or
        without positions (``no joint positions``).

    """
    t = record.stamp_s
    if sensor == 'imu':
        return ImuSample(t, record.linear_acceleration_m_s2, record.angular_velocity_rad_s,
                         stamp_ns=record.stamp_ns)
    if sensor == 'encoders':
        q1, q2 = record.positions(joint_names)
        return EncoderSample(t, float(q1), float(q2))
    if sensor == 'magnetometer':
        return MagnetometerSample(t, record.field_T)
    if sensor == 'altimeter':
        return AltimeterSample(t, record.range_m, record.min_range_m, record.max_range_m)
    if sensor == 'platform':
        q = record.orientation_wxyz
        # numpy.linalg.norm without its wrapper: the same dot of the raveled array, and sqrt
        flat = np.asarray(q, dtype=float).ravel()
        norm = math.sqrt(flat.dot(flat))
        velocity = _rotate(q / norm, record.linear_velocity_m_s) if norm > 0 else \
            np.full(3, np.nan)
        return PlatformSample(t, velocity, q)
    raise ValueError(f'unknown sensor {sensor!r}; one of {", ".join(INPUT_TYPES)}')


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """
    Return :func:`tethered_ukf.quaternion.rotate` of one quaternion and one vector, bit for bit.

    The same operations in the same order (``t = 2 u × v``, ``v + q0 t + u × t``) on
    Python floats, which round as numpy's float64 scalars do: quaternion.rotate's two
    column-wise cross products of (3,) arrays cost 15 µs a platform sample, this 3.7 µs.
    Any other shape goes to quaternion.rotate.
    """
    if np.shape(q) != (4,) or np.shape(v) != (3,):
        return quat.rotate(q, v)
    q0, u0, u1, u2 = np.asarray(q, dtype=float).tolist()
    v0, v1, v2 = np.asarray(v, dtype=float).tolist()
    t0 = 2.0 * (u1 * v2 - u2 * v1)
    t1 = 2.0 * (u2 * v0 - u0 * v2)
    t2 = 2.0 * (u0 * v1 - u1 * v0)
    return np.array((v0 + q0 * t0 + (u1 * t2 - u2 * t1), v1 + q0 * t1 + (u2 * t0 - u0 * t2),
                     v2 + q0 * t2 + (u0 * t1 - u1 * t0)))


@dataclass(frozen=True)
class Frames:
    """Frame ids of the outputs, and the joint names of ``tethered_ukf/tether``."""

    anchor: str = 'tether_anchor'
    base_link: str = 'base_link'
    tether_names: tuple[str, str, str] = TETHER_NAMES

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> Frames:
        """
        Take them from the estimator parameters.

        ``frames.anchor``, ``frames.base_link``, ``encoder_joint_names`` and
        ``tether_length_joint_name``.
        """
        names = (*values['encoder_joint_names'], values['tether_length_joint_name'])
        return cls(values['frames.anchor'], values['frames.base_link'], names)


def estimate_messages(estimate: Estimate, frames: Frames = Frames()) -> dict[str, Any]:
    """
    Build the output messages of one estimate, stamped with its data time.

    Returns
    -------
    dict
        ``{'odom': nav_msgs/Odometry, 'pose': geometry_msgs/PoseStamped,
        'tether': sensor_msgs/JointState, 'pose_with_covariance':
        geometry_msgs/PoseWithCovarianceStamped, 'tether_std': geometry_msgs/Vector3Stamped}``
        as rosbags messages (keys of :data:`OUTPUT_TYPES`).

    """
    stamp_ns = estimate.stamp_ns
    odom = bag.odometry_message(
        stamp_ns, frames.anchor, frames.base_link, estimate.position_enu_m,
        estimate.quaternion, estimate.velocity_body_m_s, estimate.angular_rate_body_rad_s,
        pose_covariance=estimate.pose_covariance, twist_covariance=estimate.twist_covariance)
    pose = bag.pose_stamped_message(stamp_ns, frames.anchor, estimate.position_enu_m,
                                    estimate.quaternion)
    tether = bag.joint_state_message(stamp_ns, frames.base_link, frames.tether_names,
                                     estimate.tether, effort=estimate.tether_std)
    pose_cov = bag.pose_with_covariance_stamped_message(
        stamp_ns, frames.anchor, estimate.position_enu_m, estimate.quaternion,
        estimate.pose_covariance)
    tether_std = bag.vector3_stamped_message(stamp_ns, frames.base_link, estimate.tether_std)
    return {'odom': odom, 'pose': pose, 'tether': tether, 'pose_with_covariance': pose_cov,
            'tether_std': tether_std}


def estimate_cdr(estimate: Estimate, frames: Frames = Frames(),
                 keys: Iterable[str] | None = None) -> dict[str, bytes]:
    """
    Return the CDR of :func:`estimate_messages`, byte for byte, without the message objects.

    What the replay writes (:mod:`tethered_ukf.bag.cdr`: building and serialising the five
    messages with ``rosbags`` cost 60 µs an estimate). ``keys`` (of :data:`OUTPUT_TYPES`;
    None: all five) picks the outputs to encode: the node encodes only those with a
    subscriber. Two or more come from :func:`estimate_cdr_with_tf`'s one buffer (31 µs for
    all six messages against about 16 µs for each encoder by itself).
    """
    if keys is None:
        return estimate_cdr_with_tf(estimate, frames)[0]
    keys = list(keys)
    if len(keys) > 1:
        every = estimate_cdr_with_tf(estimate, frames)[0]
        return {key: every[key] for key in keys}
    return {key: _ESTIMATE_CDR[key](estimate, frames) for key in keys}


def estimate_cdr_with_tf(estimate: Estimate, frames: Frames = Frames()
                         ) -> tuple[dict[str, bytes], bytes]:
    """
    Return :func:`estimate_cdr` of all five outputs and the CDR of the estimate's ``/tf``.

    The ``/tf`` message is :func:`tethered_ukf.bag.tf.tf_message` of
    :func:`estimate_transforms`. All six come from one buffer of the estimate's values
    (:class:`tethered_ukf.bag.cdr.EstimateLayout`), or, for values of other sizes, from
    the encoders one by one, which say what is wrong.
    """
    try:
        layout = _layout(frames)
    except TypeError:            # unhashable names (a list): laid out message by message
        layout = None
    e = estimate
    data = layout.encode(e.stamp_ns, e.position_enu_m, e.quaternion, e.velocity_body_m_s,
                         e.angular_rate_body_rad_s, e.pose_covariance, e.twist_covariance,
                         e.tether, e.tether_std) if layout is not None else None
    if data is None:
        return ({key: encode(e, frames) for key, encode in _ESTIMATE_CDR.items()},
                cdr.tf_cdr(estimate_transforms(e, frames)))
    return dict(zip(_ESTIMATE_CDR, data[:5])), data[5]


@lru_cache(maxsize=16)
def _layout(frames: Frames) -> cdr.EstimateLayout | None:
    """Return the output layout of ``frames`` (None: not three tether names)."""
    try:
        return cdr.EstimateLayout(frames.anchor, frames.base_link, frames.tether_names)
    except ValueError:
        return None


def _odom_cdr(e: Estimate, frames: Frames) -> bytes:
    return cdr.odometry_cdr(e.stamp_ns, frames.anchor, frames.base_link, e.position_enu_m,
                            e.quaternion, e.velocity_body_m_s, e.angular_rate_body_rad_s,
                            e.pose_covariance, e.twist_covariance)


def _pose_cdr(e: Estimate, frames: Frames) -> bytes:
    return cdr.pose_stamped_cdr(e.stamp_ns, frames.anchor, e.position_enu_m, e.quaternion)


def _tether_cdr(e: Estimate, frames: Frames) -> bytes:
    return cdr.joint_state_cdr(e.stamp_ns, frames.base_link, frames.tether_names, e.tether,
                               effort=e.tether_std)


def _pose_with_covariance_cdr(e: Estimate, frames: Frames) -> bytes:
    return cdr.pose_with_covariance_stamped_cdr(e.stamp_ns, frames.anchor, e.position_enu_m,
                                                e.quaternion, e.pose_covariance)


def _tether_std_cdr(e: Estimate, frames: Frames) -> bytes:
    return cdr.vector3_stamped_cdr(e.stamp_ns, frames.base_link, e.tether_std)


#: The encoder of each output, in the order of :data:`OUTPUT_TYPES`.
_ESTIMATE_CDR: dict[str, Callable[[Estimate, Frames], bytes]] = {
    'odom': _odom_cdr, 'pose': _pose_cdr, 'tether': _tether_cdr,
    'pose_with_covariance': _pose_with_covariance_cdr, 'tether_std': _tether_std_cdr}


def estimate_transforms(estimate: Estimate, frames: Frames = Frames()) -> list[Transform]:
    """
    Return the TF of one estimate: ``anchor -> base_link``, stamped with its data time.

    The translation is the estimated position of HO from the anchor PS (ENU axes), the
    rotation the estimated attitude: the pose of ``tethered_ukf/odom``.
    """
    return [Transform(estimate.stamp_ns, frames.anchor, frames.base_link,
                      np.asarray(estimate.position_enu_m, dtype=float),
                      np.asarray(estimate.quaternion, dtype=float))]
