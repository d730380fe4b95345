"""Sensor mounting: a rotated IMU and magnetometer, configured right and wrong; frame ids."""

from dataclasses import replace
import math

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.bag.tf import tf_message, transform_from_message
from tethered_ukf.commands.evaluate import simulate_seed
from tethered_ukf.config import ConfigError, ESTIMATOR_PARAMS, load_parameters
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.mounting import (Mounting, mounting_parameters_from_transforms,
                                   quaternion_from_rpy_deg, rotation_from_rpy_deg,
                                   SampleConverter, sensor_transforms)
from tethered_ukf.replay import replay
from tethered_ukf.report import score
from tethered_ukf.samples import ImuSample, MagnetometerSample

DURATION_S = 15.0
FRD = '[180.0, 0.0, 0.0]'
YAW90 = '[0.0, 0.0, 90.0]'


def settings(**overrides):
    """Return estimator settings with the given dotted-name overrides."""
    return EstimatorSettings.from_parameters(
        load_parameters(ESTIMATOR_PARAMS, overrides=overrides))


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    """Experiment 1, seed 1, 15 s: mounted along base_link, FRD, and turned 90 deg in yaw."""
    root = tmp_path_factory.mktemp('mounting')
    made = {}
    for name, sim_set in (('plain', []),
                          ('frd', [f'mounting.imu_rpy_deg={FRD}',
                                   f'mounting.magnetometer_rpy_deg={FRD}']),
                          ('yaw90', [f'mounting.imu_rpy_deg={YAW90}',
                                     f'mounting.magnetometer_rpy_deg={YAW90}'])):
        made[name] = simulate_seed('experiment1', 1, False, sim_set, DURATION_S,
                                   str(root / name))
    return made


def test_rotation_convention_is_tf2_rpy():
    # FRD: x forward stays, y right is -y left, z down is -z up.
    np.testing.assert_array_equal(rotation_from_rpy_deg([180, 0, 0]),
                                  np.diag([1.0, -1.0, -1.0]))
    # yaw 90: the sensor's x axis points along base_link's y (left).
    np.testing.assert_allclose(rotation_from_rpy_deg([0, 0, 90]) @ [1, 0, 0], [0, 1, 0],
                               atol=1e-15)
    # fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll), and the quaternion is the same
    rpy = [10.0, -20.0, 30.0]
    r = rotation_from_rpy_deg(rpy)
    rx = rotation_from_rpy_deg([10, 0, 0])
    ry = rotation_from_rpy_deg([0, -20, 0])
    rz = rotation_from_rpy_deg([0, 0, 30])
    np.testing.assert_allclose(r, rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(quat.rotation_matrix(quaternion_from_rpy_deg(rpy)), r,
                               atol=1e-15)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)


def test_mounting_rotates_imu_and_magnetometer_into_base_link():
    values = load_parameters(ESTIMATOR_PARAMS, overrides={
        'mounting.imu_rpy_deg': [180.0, 0.0, 0.0], 'mounting.magnetometer_rpy_deg':
        [0.0, 0.0, 90.0]})
    mounting = Mounting.from_parameters(values)
    # An FRD IMU at rest reads -g on its z (down) axis: +g up in base_link.
    sample = mounting.apply(ImuSample(1.0, np.array([0.1, 0.2, -9.8]),
                                      np.array([0.01, 0.02, 0.03]), stamp_ns=10**9))
    np.testing.assert_array_equal(sample.accel_m_s2, [0.1, -0.2, 9.8])
    np.testing.assert_array_equal(sample.gyro_rad_s, [0.01, -0.02, -0.03])
    assert sample.stamp_ns == 10**9
    field = mounting.apply(MagnetometerSample(1.0, np.array([20e-6, 0.0, -40e-6])))
    np.testing.assert_allclose(field.field_T, [0.0, 20e-6, -40e-6], atol=1e-20)


def test_mounting_parameter_is_validated():
    with pytest.raises(ConfigError, match=r"'mounting.imu_rpy_deg'.*has 2 elements"):
        load_parameters(ESTIMATOR_PARAMS, overrides={'mounting.imu_rpy_deg': [180.0, 0.0]})
    with pytest.raises(ConfigError, match='out of range'):
        load_parameters(ESTIMATOR_PARAMS, overrides={'mounting.imu_rpy_deg': [400.0, 0, 0]})


def test_simulated_frd_imu_reports_in_its_own_axes(bags):
    with bag.BagReader(bags['plain']) as plain, bag.BagReader(bags['frd']) as frd:
        a = [r for _, _, r in plain.records({'/imu/data': bag.IMU})][:50]
        b = [r for _, _, r in frd.records({'/imu/data': bag.IMU})][:50]
    accel_a = np.array([r.linear_acceleration_m_s2 for r in a])
    accel_b = np.array([r.linear_acceleration_m_s2 for r in b])
    # hover: +g up in base_link, -g along the FRD IMU's z (down); the same draws
    assert np.mean(accel_a[:, 2]) == pytest.approx(9.8, abs=0.3)
    np.testing.assert_allclose(accel_b, accel_a * [1.0, -1.0, -1.0], atol=1e-12)


@pytest.mark.parametrize('name, rpy', [('frd', [180.0, 0.0, 0.0]), ('yaw90', [0.0, 0.0, 90.0])])
def test_right_mounting_gives_the_unrotated_accuracy(bags, name, rpy):
    plain = score(replay(bags['plain'], settings()))
    mounted = score(replay(bags[name], settings(**{'mounting.imu_rpy_deg': rpy,
                                                   'mounting.magnetometer_rpy_deg': rpy})))
    # one estimate per IMU sample, less the start's 49 and the few before the first
    # magnetometer sample
    assert plain['estimates'] == mounted['estimates'] > int(DURATION_S * 100) - 60
    for key, value in plain['rms'].items():
        # the same samples up to the rounding of the rotation
        assert mounted['rms'][key] == pytest.approx(value, rel=1e-6, abs=1e-9), key
    assert plain['rms']['q1_deg'] < 0.1 and plain['rms']['yaw_deg'] < 1.0
    assert mounted['health']['error'] == 0.0
    assert mounted['frame_id_mismatches'] == {}


def test_frd_imu_configured_as_flu_never_starts(bags):
    result = replay(bags['frd'], settings())
    # gravity seen pointing down through the body: no attitude fits both it and the field
    assert result.count == 0
    assert result.counts['initialisation_failures'] > 1000
    assert any('cannot initialise yet' in e.message for e in result.events)


def test_turned_imu_configured_unturned_is_caught_by_nis_and_health(bags):
    summary = score(replay(bags['yaw90'], settings()))
    # gyro x and y swapped: the filter's motion disagrees with the encoders and the field
    assert summary['rms']['yaw_deg'] > 30.0
    # (5.7 per 2 degrees of freedom; above 6 while the filter started with a diagonal
    # covariance)
    assert summary['nis']['magnetometer']['mean'] > 2.5 * 2
    assert summary['nis']['encoders']['mean'] > 1.5 * 2
    # WARN or ERROR for most of the run (the unrotated bag: OK after the first 3 s, 80 %),
    # ERROR at times (5 % of the run)
    assert summary['health']['error'] > 0.02
    assert summary['health']['ok'] < 0.3
    assert any('magnetometer' in reason for reason in summary['health']['reasons'])


def test_frame_id_mismatch_is_counted_and_warned_once(bags):
    result = replay(bags['plain'], settings(**{'frames.imu': 'imu_frd',
                                               'frames.magnetometer': 'mag_link'}))
    summary = score(result)
    with bag.BagReader(bags['plain']) as reader:
        imu_count = reader.message_count('/imu/data')
        mag_count = reader.message_count('/magnetic_field')
    assert summary['frame_id_mismatches'] == {'imu': imu_count, 'magnetometer': mag_count}
    warnings = [e for e in result.events if 'frame_id' in e.message]
    assert len(warnings) == 2
    assert "'imu_link'" in warnings[0].message and "'imu_frd'" in warnings[0].message
    # warned, not rejected: the estimates are those of the matching frames
    assert result.count > int(DURATION_S * 100) - 60          # the start window: 49
    assert not result.rejected
    unchecked = replay(bags['plain'], settings(**{'frames.imu': 'imu_frd',
                                                  'frames.check_frame_ids': False}))
    assert not any(k.startswith('frame_id') for k in unchecked.counts)


def test_converter_passes_base_link_samples_unchanged():
    est = Estimator(settings())
    converter = SampleConverter.from_parameters(settings().parameters)
    record = bag.record_from_message(bag.imu_message(
        5 * 10**9, 'imu_link', [0.01, 0.02, 0.03], [0.0, 0.0, 9.81],
        [1e-6] * 3, [1e-4] * 3), bag.IMU)
    sample = converter.convert(est, 'imu', record)
    np.testing.assert_array_equal(sample.accel_m_s2, [0.0, 0.0, 9.81])
    assert sample.stamp_s == pytest.approx(5.0)
    assert not est.counts and not est.pop_events()
    assert math.isclose(float(np.linalg.norm(sample.gyro_rad_s)), math.sqrt(14e-4))


def tf_static_of(values):
    """Return the sensors' /tf_static as a TransformStamped reader gets them (via CDR)."""
    msg = tf_message(sensor_transforms(values, 5 * 10 ** 9))
    data = bag.serialize(msg)
    return [transform_from_message(t) for t in
            bag.TYPESTORE.deserialize_cdr(data, 'tf2_msgs/msg/TFMessage').transforms]


@pytest.mark.parametrize('imu_rpy, mag_rpy', [([10.0, -20.0, 30.0], [0.0, 0.0, 90.0]),
                                              ([180.0, 0.0, 0.0], [180.0, 0.0, 0.0]),
                                              ([0.0, 90.0, 0.0], [-45.0, 0.0, 0.0])])
def test_mounting_from_tf_static_equals_the_parameter_path(imu_rpy, mag_rpy):
    values = load_parameters(ESTIMATOR_PARAMS, overrides={
        'mounting.imu_rpy_deg': imu_rpy, 'mounting.magnetometer_rpy_deg': mag_rpy,
        'geometry.imu_from_com_m': [0.05, -0.02, 0.1]})
    by_child = {t.child: t for t in tf_static_of(values)}
    frame_ids = {s: values[f'frames.{s}'] for s in ('imu', 'magnetometer')}
    got = mounting_parameters_from_transforms(
        {s: by_child[f] for s, f in frame_ids.items()}, 'base_link', frame_ids)
    assert set(got) == {'mounting.imu_rpy_deg', 'mounting.magnetometer_rpy_deg',
                        'geometry.imu_from_com_m'}
    np.testing.assert_allclose(got['geometry.imu_from_com_m'], [0.05, -0.02, 0.1], atol=1e-15)
    from_tf = Mounting.from_parameters({**values, **got})
    from_parameters = Mounting.from_parameters(values)
    for sensor in ('imu', 'magnetometer'):
        np.testing.assert_allclose(from_tf.rotations[sensor], from_parameters.rotations[sensor],
                                   atol=1e-12)
    # The samples the converter makes are the same to rounding.
    imu = ImuSample(1.0, np.array([0.3, -0.2, 9.7]), np.array([0.01, -0.02, 0.03]))
    a, b = from_tf.apply(imu), from_parameters.apply(imu)
    np.testing.assert_allclose(a.accel_m_s2, b.accel_m_s2, atol=1e-12)
    np.testing.assert_allclose(a.gyro_rad_s, b.gyro_rad_s, atol=1e-14)


def test_mounting_from_tf_refuses_a_transform_it_cannot_use():
    values = load_parameters(ESTIMATOR_PARAMS)
    imu = next(t for t in tf_static_of(values) if t.child == 'imu_link')
    ids = {'imu': 'imu_link'}
    with pytest.raises(ValueError, match="'base_link' -> 'imu_link'"):
        mounting_parameters_from_transforms({'imu': imu}, 'base_footprint', ids)
    with pytest.raises(ValueError, match="is not 'base_link' -> 'imu_frd'"):
        mounting_parameters_from_transforms({'imu': imu}, 'base_link', {'imu': 'imu_frd'})
    half = replace(imu, rotation_wxyz=imu.rotation_wxyz * 0.5)
    with pytest.raises(ValueError, match='norm 0.5, not 1'):
        mounting_parameters_from_transforms({'imu': half}, 'base_link', ids)
    nan = replace(imu, translation_m=np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match='non-finite'):
        mounting_parameters_from_transforms({'imu': nan}, 'base_link', ids)
