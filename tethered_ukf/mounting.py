"""
Sensor mounting and frame ids: where a sensor's message becomes a ``base_link`` sample.

The estimator works in ``base_link`` (FLU, REP-103). An IMU or a magnetometer mounted
rotated (an FRD flight controller, a board turned by 90°) reports its vectors in its own
axes; :class:`SampleConverter` rotates them into ``base_link`` by the mounting of
``mounting.imu_rpy_deg`` and ``mounting.magnetometer_rpy_deg`` as each message is
converted, and both the live node and the offline replay convert every input message
through it, so the mounting is applied in this one place.

Convention: the angles are those of the static transform ``base_link -> <sensor frame>``
as ``tf2`` and URDF give it (``static_transform_publisher --roll R --pitch P --yaw Y``):
fixed-axis roll about x, then pitch about y, then yaw about z, ``R = Rz(yaw) Ry(pitch)
Rx(roll)``, and a vector in sensor axes is ``v_base = R v_sensor``. An FRD sensor is
``[180, 0, 0]``. The IMU's lever arm stays ``geometry.imu_from_com_m`` (base_link axes).

From TF (``mounting.from_tf``, live with tf2_ros): :func:`mounting_parameters_from_transforms`
turns the static transforms ``base_link -> <the messages' frame_id>`` into the very
parameter values above (``mounting.<sensor>_rpy_deg`` and, for the IMU, the lever arm
``geometry.imu_from_com_m``), so a TF-given mounting takes the parameters' path; the node
only looks the transforms up (``tethered_ukf/nodes/estimator_node.py``).

Frame ids: every input message's ``header.frame_id`` is compared with ``frames.<sensor>``
(when ``frames.check_frame_ids`` is true). A mismatch does not reject the sample, since the
configured mounting is what the estimator uses whatever the message says; it is counted
(``Estimator.counts['frame_id_mismatch.<sensor>']``) and reported once per sensor as a
warning event, so a wrong mounting or a misconfigured driver is seen.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
import math
from typing import Any

import numpy as np

from . import quaternion as quat
from .bag.tf import Transform
from .conversions import sample_from_record
from .covariance import check_covariance, check_variance, INVALID, VALID
from .estimator import Estimator
from .samples import ImuSample, MagnetometerSample, Sample

__all__ = ['FRAME_SENSORS', 'MOUNTED_SENSORS', 'Mounting', 'SampleConverter',
           'mounting_parameters_from_transforms', 'quaternion_from_rpy_deg',
           'rotation_from_rpy_deg', 'rpy_deg_from_rotation', 'sensor_transforms']

#: Sensors whose vectors are rotated by a mounting (``mounting.<sensor>_rpy_deg``).
MOUNTED_SENSORS = ('imu', 'magnetometer')
#: Sensors whose message frame id is checked against ``frames.<sensor>``.
FRAME_SENSORS = ('imu', 'encoders', 'magnetometer', 'altimeter')


def rotation_from_rpy_deg(rpy_deg: Sequence[float]) -> np.ndarray:
    """
    Return the rotation matrix of a mounting's roll, pitch, yaw.

    Parameters
    ----------
    rpy_deg
        Roll, pitch, yaw in degrees, as ``tf2``'s ``setRPY`` (fixed axes x, y, z).

    Returns
    -------
    numpy.ndarray
        (3, 3) ``R = Rz(yaw) Ry(pitch) Rx(roll)``: sensor axes to base_link axes.

    """
    roll, pitch, yaw = (math.radians(float(a)) for a in rpy_deg)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    rotation = rz @ ry @ rx
    # cos(180 deg) is -1 exactly but sin(180 deg) is 1.2e-16: snap what rounding left so
    # an axis swap is an exact permutation (an FRD IMU then gives bit-equal samples).
    rotation[np.abs(rotation) < 1e-15] = 0.0
    return rotation


def quaternion_from_rpy_deg(rpy_deg: Sequence[float]) -> np.ndarray:
    """
    Return the unit quaternion ``[w, x, y, z]`` of :func:`rotation_from_rpy_deg`.

    Parameters
    ----------
    rpy_deg
        Roll, pitch, yaw in degrees (fixed axes x, y, z).

    Returns
    -------
    numpy.ndarray
        (4,) scalar first, ``w >= 0``: what a ``/tf_static`` transform carries.

    """
    roll, pitch, yaw = (0.5 * math.radians(float(a)) for a in rpy_deg)
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # qz(yaw) ⊗ qy(pitch) ⊗ qx(roll)
    q = np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                  cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])
    return q if q[0] >= 0 else -q


def rpy_deg_from_rotation(rotation: np.ndarray) -> tuple[float, float, float]:
    """
    Return the roll, pitch, yaw (deg) of a rotation: the inverse of :func:`rotation_from_rpy_deg`.

    At pitch +-90 deg (gimbal lock) the roll is 0 and the yaw carries the rest.
    """
    r = np.asarray(rotation, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -r[2, 0])))
    if abs(r[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    return tuple(math.degrees(a) for a in (roll, pitch, yaw))


def mounting_parameters_from_transforms(transforms: Mapping[str, Transform],
                                        base_link: str,
                                        frame_ids: Mapping[str, str]) -> dict[str, Any]:
    """
    Convert static transforms ``base_link -> sensor frame`` into the mounting parameters.

    Parameters
    ----------
    transforms
        Sensor (``imu``, ``magnetometer``) -> its transform (a TransformStamped read by
        :func:`tethered_ukf.bag.tf.transform_from_message`): the sensor frame's origin in
        base_link (m) and the rotation of its axes into base_link's.
    base_link
        ``frames.base_link``: every transform's parent.
    frame_ids
        Sensor -> the frame id its messages carry: every transform's child.

    Returns
    -------
    dict
        ``mounting.<sensor>_rpy_deg`` for each sensor given, and for the IMU
        ``geometry.imu_from_com_m`` (the translation; base_link's origin is the centre of
        mass). The magnetometer's translation is not used (a uniform field).

    Raises
    ------
    ValueError
        A transform with another parent or child, a non-finite entry, or a rotation
        quaternion whose norm is not 1 (to 1e-3).

    """
    out: dict[str, Any] = {}
    for sensor, t in transforms.items():
        if sensor not in MOUNTED_SENSORS:
            raise ValueError(f'no mounting for {sensor!r}; one of {", ".join(MOUNTED_SENSORS)}')
        if t.parent != base_link or t.child != frame_ids[sensor]:
            raise ValueError(f'{sensor}: the transform {t.parent!r} -> {t.child!r} is not '
                             f'{base_link!r} -> {frame_ids[sensor]!r}')
        q = np.asarray(t.rotation_wxyz, dtype=float)
        translation = np.asarray(t.translation_m, dtype=float)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(translation))):
            raise ValueError(f'{sensor}: the transform {t.parent} -> {t.child} has non-finite '
                             'entries')
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f'{sensor}: the transform {t.parent} -> {t.child} has a rotation '
                             f'quaternion of norm {norm:.6g}, not 1')
        rotation = quat.rotation_matrix(q / norm)
        out[f'mounting.{sensor}_rpy_deg'] = list(rpy_deg_from_rotation(rotation))
        if sensor == 'imu':
            out['geometry.imu_from_com_m'] = translation.tolist()
    return out


def sensor_transforms(values: Mapping[str, Any], stamp_ns: int) -> list[Transform]:
    """
    Return the static transforms of the sensor frames from base_link (``/tf_static``).

    Parameters
    ----------
    values
        Validated estimator or simulator parameters: ``frames.base_link``,
        ``frames.imu``, ``frames.magnetometer``, ``frames.altimeter``, ``mounting.*`` and
        ``geometry.*`` (the two schemas share these names).
    stamp_ns
        Their stamp.

    Returns
    -------
    list of Transform
        ``base_link -> imu`` (at ``geometry.imu_from_com_m``, axes by
        ``mounting.imu_rpy_deg``), ``base_link -> magnetometer`` (axes by its mounting;
        at the origin: its position does not matter in a uniform field and no parameter
        gives it), ``base_link -> altimeter`` (at PA, ``geometry.altimeter_from_joint_m``
        from the tether joint ``geometry.com_above_joint_m`` below HO, its x axis, the
        beam of a sensor_msgs/Range, down along -h3).

    """
    base = values['frames.base_link']
    altimeter_m = (np.asarray(values['geometry.altimeter_from_joint_m'], dtype=float)
                   - [0.0, 0.0, values['geometry.com_above_joint_m']])
    return [
        Transform(stamp_ns, base, values['frames.imu'],
                  np.asarray(values['geometry.imu_from_com_m'], dtype=float),
                  quaternion_from_rpy_deg(values['mounting.imu_rpy_deg'])),
        Transform(stamp_ns, base, values['frames.magnetometer'], np.zeros(3),
                  quaternion_from_rpy_deg(values['mounting.magnetometer_rpy_deg'])),
        Transform(stamp_ns, base, values['frames.altimeter'], altimeter_m,
                  quaternion_from_rpy_deg([0.0, 90.0, 0.0])),
    ]


@dataclass(frozen=True)
class Mounting:
    """
    The rotation of each mounted sensor's axes into base_link.

    Attributes
    ----------
    rotations
        Sensor (``imu``, ``magnetometer``) -> (3, 3) rotation, sensor axes to base_link.
    rpy_deg
        The same as roll, pitch, yaw in degrees (as configured).

    """

    rotations: Mapping[str, np.ndarray]
    rpy_deg: Mapping[str, tuple[float, float, float]]
    # asked once per sample (the node's and the replay's every IMU message): decided once
    _identity: frozenset[str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, '_identity', frozenset(
            s for s, r in self.rotations.items() if np.array_equal(r, np.eye(3))))

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> Mounting:
        """Take ``mounting.<sensor>_rpy_deg`` of validated parameters."""
        rpy = {s: tuple(float(a) for a in values[f'mounting.{s}_rpy_deg'])
               for s in MOUNTED_SENSORS}
        return cls({s: rotation_from_rpy_deg(a) for s, a in rpy.items()}, rpy)

    def is_identity(self, sensor: str) -> bool:
        """Whether ``sensor`` is mounted along base_link (its samples pass unchanged)."""
        return sensor in self._identity

    def apply(self, sample: Sample) -> Sample:
        """
        Rotate an IMU or magnetometer sample from its sensor axes into base_link.

        Parameters
        ----------
        sample
            A converted sample in its sensor's axes; other sensors pass unchanged.

        Returns
        -------
        Sample
            The sample in base_link axes (the same object when the mounting is the
            identity). Non-finite values stay non-finite: the estimator rejects them.

        """
        if isinstance(sample, ImuSample) and not self.is_identity('imu'):
            r = self.rotations['imu']
            return replace(sample, accel_m_s2=r @ np.asarray(sample.accel_m_s2, dtype=float),
                           gyro_rad_s=r @ np.asarray(sample.gyro_rad_s, dtype=float),
                           accel_cov_m2_s4=_rotated(r, sample.accel_cov_m2_s4),
                           gyro_cov_rad2_s2=_rotated(r, sample.gyro_cov_rad2_s2))
        if isinstance(sample, MagnetometerSample) and not self.is_identity('magnetometer'):
            r = self.rotations['magnetometer']
            return replace(sample, field_T=r @ np.asarray(sample.field_T, dtype=float),
                           field_cov_T2=_rotated(r, sample.field_cov_T2))
        return sample


def _rotated(r: np.ndarray, covariance: np.ndarray | None) -> np.ndarray | None:
    """Return ``R C R^T`` (a covariance from sensor axes to base_link), or None."""
    return None if covariance is None else r @ covariance @ r.T


class SampleConverter:
    """
    Input message records to base_link samples: conversion, mounting, frame-id check.

    Parameters
    ----------
    mounting
        The sensors' mounting.
    frames
        Sensor -> the frame id its messages should carry; a sensor missing here is not
        checked.
    joint_names
        The JointState entries holding q1 and q2.
    use_covariance
        Carry the messages' valid covariances in the samples
        (``inputs.use_message_covariance``, :mod:`tethered_ukf.covariance`).

    """

    def __init__(self, mounting: Mounting, frames: Mapping[str, str],
                 joint_names: Sequence[str] = ('tether_q1', 'tether_q2'),
                 use_covariance: bool = False) -> None:
        self.mounting = mounting
        self.frames = dict(frames)
        self.joint_names = tuple(joint_names)
        self.use_covariance = bool(use_covariance)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> SampleConverter:
        """Build from the estimator's validated parameters (``mounting.*``, ``frames.*``)."""
        frames = ({s: values[f'frames.{s}'] for s in FRAME_SENSORS}
                  if values['frames.check_frame_ids'] else {})
        return cls(Mounting.from_parameters(values), frames, values['encoder_joint_names'],
                   values['inputs.use_message_covariance'])

    def convert(self, estimator: Estimator, sensor: str, record: Any) -> Sample:
        """
        Convert one input record to the estimator's base_link sample.

        Parameters
        ----------
        estimator
            Counts a frame-id mismatch (``counts['frame_id_mismatch.<sensor>']``) and
            gets a warning event for the first one of each sensor.
        sensor
            A key of :data:`tethered_ukf.conversions.INPUT_TYPES`.
        record
            The :mod:`tethered_ukf.bag` record of the message.

        Returns
        -------
        Sample
            The sample, rotated into base_link.

        Raises
        ------
        tethered_ukf.bag.RecordError
            As :func:`tethered_ukf.conversions.sample_from_record`.

        """
        sample = sample_from_record(sensor, record, self.joint_names)
        expected = self.frames.get(sensor)
        if expected is not None and record.frame_id != expected:
            key = f'frame_id_mismatch.{sensor}'
            if not estimator.counts[key]:
                estimator.note(sample.stamp_s, 'warn',
                               f'{sensor} messages carry frame_id {record.frame_id!r}, '
                               f'configured frames.{sensor} is {expected!r}: check the '
                               f'driver and the mounting (mounting.*); counted, not '
                               'rejected, warned once')
            estimator.counts[key] += 1
        if self.use_covariance:
            sample = self._with_covariance(estimator, sensor, record, sample)
        return self.mounting.apply(sample)

    def _with_covariance(self, estimator: Estimator, sensor: str, record: Any,
                         sample: Sample) -> Sample:
        """Attach the message's valid covariances; count and warn once on a bad one."""
        if sensor == 'imu':
            fields = {'gyro_cov_rad2_s2': check_covariance(record.angular_velocity_covariance),
                      'accel_cov_m2_s4': check_covariance(
                          record.linear_acceleration_covariance)}
        elif sensor == 'magnetometer':
            fields = {'field_cov_T2': check_covariance(record.covariance)}
        elif sensor == 'altimeter':
            fields = {'variance_m2': check_variance(record.variance_m2)}
        else:
            return sample                   # JointState has no covariance field
        bad = [name for name, (verdict, _) in fields.items() if verdict == INVALID]
        if bad:
            key = f'covariance_rejected.{sensor}'
            if not estimator.counts[key]:
                estimator.note(sample.stamp_s, 'warn',
                               f'{sensor} message covariance not usable (non-finite, '
                               'asymmetric or not positive definite): the configured noise '
                               'is used; counted, warned once')
            estimator.counts[key] += 1
        used = {name: value for name, (verdict, value) in fields.items() if verdict == VALID}
        return replace(sample, **used) if used else sample
