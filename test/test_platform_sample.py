"""A platform odometry's sample: its velocity rotated to ENU as quaternion.rotate rotates it."""

import numpy as np
from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.conversions import _rotate, sample_from_record


def test_the_one_vector_rotation_is_quaternion_rotate_bit_for_bit():
    rng = np.random.default_rng(12)
    q = rng.standard_normal((5000, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    v = rng.standard_normal((5000, 3)) * 10.0 ** rng.integers(-8, 8, size=(5000, 1))
    for qi, vi in zip(q, v):
        assert _rotate(qi, vi).tobytes() == quat.rotate(qi, vi).tobytes()
    odd = [np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, -0.0, 1.0, 0.0])]
    for qi in odd:
        for vi in ([0.0, -0.0, 0.0], [np.nan, 1.0, 2.0], [np.inf, 0.0, -1.0], [1e308, 1e308, 0]):
            with np.errstate(all='ignore'):         # numpy warns of the inf and NaN
                a, b = _rotate(qi, np.array(vi)), quat.rotate(qi, np.array(vi))
            assert a.tobytes() == b.tobytes(), (qi, vi, a, b)
    # other shapes are quaternion.rotate's (columns), lists taken as arrays
    np.testing.assert_array_equal(_rotate(q[:3].T, v[:3].T), quat.rotate(q[:3].T, v[:3].T))
    assert _rotate(list(q[0]), list(v[0])).tobytes() == quat.rotate(q[0], v[0]).tobytes()


def test_a_platform_sample_is_the_normalised_attitude_and_the_enu_velocity():
    record = bag.record_from_message(bag.odometry_message(
        5, 'world', 'platform', [1.0, 2.0, 3.0], [2.0, 0.0, 0.0, 2.0], [1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0], np.zeros(36), np.zeros(36)))
    sample = sample_from_record('platform', record)
    # 90 degrees about up: body x is north
    np.testing.assert_allclose(sample.velocity_enu_m_s, [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_array_equal(sample.quat, [2.0, 0.0, 0.0, 2.0])


def test_the_platform_attitude_is_normalised_as_numpy_linalg_norm_does():
    from tethered_ukf.bag.tf import odometry_transforms
    rng = np.random.default_rng(5)
    for k in range(300):
        q = rng.standard_normal(4) * 10.0 ** rng.integers(-150, 150)
        v = rng.standard_normal(3)
        record = bag.record_from_message(bag.odometry_message(
            k, 'world', 'platform', v, q, v, v, np.zeros(36), np.zeros(36)))
        q = record.orientation_wxyz
        unit = q / float(np.linalg.norm(q))
        world, anchor = odometry_transforms(record, 'tether_anchor')
        assert world.rotation_wxyz.tobytes() == unit.tobytes()
        assert anchor.rotation_wxyz.tobytes() == (unit * [1.0, -1.0, -1.0, -1.0]).tobytes()
        sample = sample_from_record('platform', record)
        assert sample.velocity_enu_m_s.tobytes() == quat.rotate(unit, v).tobytes()
    for bad in ([0.0, 0.0, 0.0, 0.0], [np.nan, 1.0, 0.0, 0.0], [np.inf, 0.0, 0.0, 0.0]):
        record = bag.record_from_message(bag.odometry_message(
            0, 'world', 'platform', v, bad, v, v, np.zeros(36), np.zeros(36)))
        assert odometry_transforms(record, 'tether_anchor') == []
