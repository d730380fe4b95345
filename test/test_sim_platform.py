"""Platform motion: quintic moves, deck attitude and their derivatives."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tethered_ukf.sim.platform_motion import PlatformTrajectory, quintic


def test_quintic_is_a_smooth_unit_step():
    s, ds, dds = quintic(np.array([-1.0, 0.0, 0.5, 1.0, 2.0]))
    np.testing.assert_allclose(s, [0.0, 0.0, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(ds, [0.0, 0.0, 1.875, 0.0, 0.0])
    np.testing.assert_allclose(dds, [0.0, 0.0, 0.0, 0.0, 0.0], atol=1e-12)


def experiment1_platform():
    return PlatformTrajectory([1.0, 2.0, 0.0], [5.0, 15.0, 25.0],
                              [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]], 2.0)


def test_each_step_moves_two_metres_in_two_seconds():
    p = experiment1_platform()
    s = p.sample([0.0, 5.0, 6.0, 7.0, 14.0, 17.0, 27.0, 50.0])
    np.testing.assert_allclose(s.position_m, [[1, 2, 0], [1, 2, 0], [2, 2, 0], [3, 2, 0],
                                              [3, 2, 0], [3, 4, 0], [3, 4, 2], [3, 4, 2]])
    assert s.velocity_m_s[2, 0] == pytest.approx(1.875)        # peak of 2 m in 2 s
    assert np.abs(s.velocity_m_s[[0, 1, 3, 4, 5, 6, 7]]).max() < 1e-12
    for t in (4.0, 6.3, 16.1, 26.9):
        assert p.position(t) == pytest.approx(tuple(p.sample([t]).position_m[0]), abs=1e-12)
    assert not p.is_static and PlatformTrajectory([0, 0, 0]).is_static


def test_velocity_and_acceleration_are_the_derivatives_of_position():
    p = PlatformTrajectory([0, 0, 0], [1.0, 1.5], [[2.0, -1.0, 0.5], [0.0, 1.0, 1.0]], 2.0,
                           heave_amplitude_m=0.4, heave_period_s=3.0)
    # Off the move boundaries, where the jerk jumps and central differences would not hold.
    t = np.linspace(0.0013, 5.0, 500)
    h = 1e-5
    s, plus, minus = p.sample(t), p.sample(t + h), p.sample(t - h)
    np.testing.assert_allclose((plus.position_m - minus.position_m) / (2 * h),
                               s.velocity_m_s, atol=1e-6)
    np.testing.assert_allclose((plus.velocity_m_s - minus.velocity_m_s) / (2 * h),
                               s.acceleration_m_s2, atol=1e-5)


def test_deck_angular_velocity_matches_the_attitude_change():
    p = PlatformTrajectory([0, 0, 0], heading_rad=0.7, roll_amplitude_rad=0.2,
                           roll_period_s=5.0, pitch_amplitude_rad=0.15, pitch_period_s=3.0)
    t = np.linspace(0.0, 6.0, 61)
    h = 1e-5
    s = p.sample(t)
    r_plus = Rotation.from_quat(p.sample(t + h).quaternion[:, [1, 2, 3, 0]])
    r_minus = Rotation.from_quat(p.sample(t - h).quaternion[:, [1, 2, 3, 0]])
    # World-axes angular velocity: R(t+h) R(t-h)^T = exp([w] 2h).
    omega = (r_plus * r_minus.inv()).as_rotvec() / (2 * h)
    np.testing.assert_allclose(omega, s.angular_velocity_rad_s, atol=1e-6)
    yaw = Rotation.from_quat(s.quaternion[:, [1, 2, 3, 0]]).as_euler('ZYX')[:, 0]
    np.testing.assert_allclose(yaw, 0.7, atol=1e-12)
    assert np.abs(s.angular_velocity_rad_s).max() > 0.2


def test_inconsistent_steps_are_rejected():
    with pytest.raises(ValueError, match='2 step times but 1 step offsets'):
        PlatformTrajectory([0, 0, 0], [1.0, 2.0], [[1.0, 0.0, 0.0]])
