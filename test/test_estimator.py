"""
The multi-rate estimator on synthetic hover data built here from plain geometry.

The data use scipy's Rotation and the vertical-line/plane intersection directly, not the
filter's model; the simulator-based tests (experiment 1) live in test_replay.py.
"""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.samples import (AltimeterSample, EncoderSample, ImuSample,
                                  MagnetometerSample, PlatformSample)

G = 9.80665


class Hover:
    """
    A helicopter hovering above a still platform with the paper's sensors.

    It may spin about its own h3 axis at a constant rate: HO and the tether then stay fixed
    in space, the tether angles seen by the joint turn with the body, and the IMU, ahead
    of HO, feels the centripetal acceleration.
    """

    def __init__(self, settings, seed=1, ideal=False, rpy_deg=(1.0, -1.5, 20.0),
                 q1q2_deg=(3.0, -2.0), length_m=10.0, yaw_rate_deg_s=0.0, platform=True):
        self.platform = platform
        self.rng = np.random.default_rng(seed)
        self.ideal = ideal
        self.rot0 = Rotation.from_euler('XYZ', rpy_deg, degrees=True)
        self.rate = math.radians(yaw_rate_deg_s)
        q1, q2 = np.radians(q1q2_deg)
        self.q3 = length_m
        self.c3_n = self.rot0.apply([math.sin(q2), -math.sin(q1) * math.cos(q2),
                                     math.cos(q1) * math.cos(q2)])
        self.prm = settings.model
        self.accel_bias = 0 if ideal else np.array([0.05, -0.04, 0.03])
        self.gyro_bias = 0 if ideal else np.radians([0.06, -0.08, 0.04])
        self.mag_bias = 0 if ideal else np.array([0.5e-6, -0.3e-6, 0.2e-6])
        self.t0 = 1000.0

    def rotation(self, k):
        return self.rot0 * Rotation.from_rotvec([0.0, 0.0, self.rate * 0.01 * k])

    def truth(self, k):
        """Return (rotation, q1, q2, altimeter range) at sample k."""
        rot = self.rotation(k)
        c3_h = rot.inv().apply(self.c3_n)
        q2 = math.asin(c3_h[0])
        q1 = math.atan2(-c3_h[1], c3_h[2])
        pa = self.q3 * self.c3_n + rot.apply(self.prm.altimeter_from_joint_m)
        return rot, q1, q2, pa[2]             # the platform plane through PS is level

    @property
    def q1(self):
        return self.truth(0)[1]

    @property
    def q2(self):
        return self.truth(0)[2]

    @property
    def rot(self):
        return self.rot0

    def noise(self, sigma, n=None):
        if self.ideal:
            return 0.0 if n is None else np.zeros(n)
        return sigma * self.rng.standard_normal(n)

    def feed(self, est, k):
        t = self.t0 + 0.01 * k
        rot, q1, q2, range_m = self.truth(k)
        R = rot.as_matrix()
        w = np.array([0.0, 0.0, self.rate])
        centripetal = np.cross(w, np.cross(w, self.prm.imu_from_com_m))
        accel = R.T @ np.array([0.0, 0.0, G]) + centripetal + self.accel_bias \
            + self.noise(0.0392, 3)
        gyro = w + self.gyro_bias + self.noise(math.radians(0.05), 3)
        est.add(ImuSample(t, accel, gyro))
        est.add(EncoderSample(t, q1 + self.noise(math.radians(0.5)),
                              q2 + self.noise(math.radians(0.5))))
        if k % 10 == 0:
            est.add(MagnetometerSample(t, R.T @ self.prm.earth_field_enu_T + self.mag_bias
                                       + self.noise(0.4e-6, 3)))
            est.add(AltimeterSample(t, range_m + self.noise(0.1), 0.2, 100.0))
        if self.platform:
            # the platform is still, and its odometry says so: platform motion known
            est.add(PlatformSample(t, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
        return t


@pytest.fixture(scope='module')
def settings():
    return EstimatorSettings.load()


def run(settings, hover, seconds):
    est = Estimator(settings)
    estimates = []
    for k in range(int(seconds * 100)):
        hover.feed(est, k)
        e = est.tick()
        if e is not None:
            estimates.append(e)
    return est, estimates


def test_ideal_sensors_converge_to_the_truth(settings):
    hover = Hover(settings, ideal=True)
    est, estimates = run(settings, hover, 30.0)
    e = estimates[-1]
    assert est.counts['initialisations'] == 1 and est.counts['resets'] == 0
    # one per IMU sample once the horizon, a fusion lag behind, initialised the filter
    # from its first start window of accelerometer samples
    assert len(estimates) == 3000 - round(settings.fusion_lag_s * 100) \
        - (settings.start_window_samples - 1)
    np.testing.assert_allclose(e.tether[:2], [hover.q1, hover.q2], atol=math.radians(0.005))
    # q3 is seen only by the 0.1 m altimeter at 10 Hz: after 30 s the filter itself claims
    # a few mm, and the error from the initial transient is inside that.
    assert abs(e.tether[2] - hover.q3) < min(5e-3, 3.0 * e.tether_std[2])
    truth_rpy = hover.rot.as_euler('XYZ')
    np.testing.assert_allclose(e.euler_rad, truth_rpy, atol=math.radians(0.02))
    np.testing.assert_allclose(e.velocity_enu_m_s, 0.0, atol=1e-3)
    assert np.linalg.norm(e.quaternion) == pytest.approx(1.0, abs=1e-12)


def test_noisy_hover_is_accurate_and_the_covariance_honest(settings):
    hover = Hover(settings, seed=4)
    est, estimates = run(settings, hover, 30.0)
    tail = estimates[-1000:]
    err_q = np.array([e.tether[:2] - [hover.q1, hover.q2] for e in tail])
    assert np.degrees(np.sqrt(np.mean(err_q ** 2, axis=0))).max() < 0.15
    err_q3 = np.array([e.tether[2] - hover.q3 for e in tail])
    assert np.sqrt(np.mean(err_q3 ** 2)) < 0.06
    # Euler errors within three standard deviations of the filter's own rotation covariance.
    e = tail[-1]
    err_rot = (hover.rot * Rotation.from_quat(np.r_[e.quaternion[1:], e.quaternion[0]]).inv()
               ).as_rotvec()
    sigma_rot = np.sqrt(np.diag(e.pose_covariance)[3:])
    assert np.all(np.abs(err_rot) < 3.0 * sigma_rot + 1e-4), (err_rot, sigma_rot)
    # The gyro bias is observable at hover: within 3 sigma of the filter's own claim, which
    # is under 0.01 deg/s (about h3 it rests on the magnetometer's heading alone).
    sigma_bg = np.sqrt(np.diag(e.covariance)[13:16])
    assert np.all(sigma_bg < math.radians(0.01))
    assert np.all(np.abs(e.gyro_bias_rad_s - hover.gyro_bias) < 3.0 * sigma_bg)
    # Per-sensor NIS averages near their degrees of freedom.
    for sensor, dof in (('encoders', 2), ('altimeter', 1), ('magnetometer', 2)):
        values = [x.nis[sensor] for x in estimates[500:] if sensor in x.nis]
        assert 0.6 * dof < np.mean(values) < 1.4 * dof, (sensor, np.mean(values))


def test_ten_hertz_sensors_join_only_when_new(settings):
    hover = Hover(settings, ideal=True)
    # the filter starts at 0.49 s (its 50-sample window) and fuses up to 1.44 s
    est, estimates = run(settings, hover, 1.5)
    with_mag = [e for e in estimates[1:] if 'magnetometer' in e.sensors]
    assert len(with_mag) == 10                    # one per new 10 Hz sample, 0.5-1.4 s
    assert all(e.sensors == ('encoders',) for e in estimates[1:] if e not in with_mag)
    assert all(set(e.nis) == set(e.sensors) for e in estimates[1:])


def test_real_elapsed_time_is_used(settings):
    """Spinning at 30 deg/s with every other IMU sample dropped (20 ms steps)."""
    hover = Hover(settings, ideal=True, yaw_rate_deg_s=30.0)
    est = Estimator(settings)
    for k in range(1000):
        if k % 2 and k > 20:
            continue
        hover.feed(est, k)
        est.tick()
    e = est.last_estimate
    # 510 samples; the first 50 (1 s of them) fill the start's window, 2-3 are the lag
    assert 450 < est.counts['steps'] < 465
    yaw_truth = hover.rotation(998).as_euler('XYZ')[2]
    # A nominal 0.01 s step would integrate half the rotation: 15 deg/s of error.
    assert abs(math.degrees(e.euler_rad[2] - yaw_truth)) < 0.05
    assert e.tether[2] == pytest.approx(hover.q3, abs=5e-3)
    np.testing.assert_allclose(e.velocity_enu_m_s, 0.0, atol=0.01)


def test_spinning_hover_with_lever_arm_is_tracked(settings):
    hover = Hover(settings, seed=5, yaw_rate_deg_s=20.0)
    _, estimates = run(settings, hover, 20.0)
    errors = []
    for e in estimates[-500:]:
        rot, q1, q2, _ = hover.truth(round((e.stamp_s - hover.t0) * 100))
        errors.append(np.r_[np.degrees(e.tether[:2] - [q1, q2]), e.tether[2] - hover.q3])
    rms = np.sqrt(np.mean(np.array(errors) ** 2, axis=0))
    assert rms[0] < 0.15 and rms[1] < 0.15 and rms[2] < 0.06, rms


def test_bad_samples_are_counted_not_raised(settings):
    est = Estimator(settings)
    assert est.add(ImuSample(1.0, np.array([0.0, 0.0, G]), np.zeros(3)))
    assert not est.add(ImuSample(0.5, np.array([0.0, 0.0, G]), np.zeros(3)))
    assert not est.add(ImuSample(1.0, np.array([0.0, 0.0, G]), np.zeros(3)))
    assert not est.add(ImuSample(2.0, np.array([np.nan, 0.0, G]), np.zeros(3)))
    assert not est.add(ImuSample(2.0, np.array([0.0, 0.0, 500.0]), np.zeros(3)))
    assert not est.add(EncoderSample(2.0, 0.1, math.radians(95.0)))
    assert not est.add(MagnetometerSample(2.0, np.array([1e-3, 0.0, 0.0])))
    assert not est.add(AltimeterSample(2.0, 150.0, 0.2, 100.0))
    assert not est.add(AltimeterSample(2.0, math.inf, 0.2, 100.0))
    assert not est.add(PlatformSample(2.0, np.zeros(3), np.zeros(4)))
    assert est.rejected == {('imu', 'out of order'): 1, ('imu', 'duplicate stamp'): 1,
                            ('imu', 'non-finite'): 1, ('imu', 'out of range'): 1,
                            ('encoders', 'out of range'): 1,
                            ('magnetometer', 'out of range'): 1,
                            ('altimeter', 'out of range'): 2,
                            ('platform', 'not a unit quaternion'): 1}
    assert est.accepted == {'imu': 1}
    assert est.tick() is None and not est.initialised


def test_imu_gap_resets_and_reinitialises_with_an_event(settings):
    hover = Hover(settings, ideal=True)
    est = Estimator(settings)
    for k in range(100):
        hover.feed(est, k)
        est.tick()
    est.pop_events()
    for k in range(200, 300):                    # a 1 s gap
        hover.feed(est, k)
        est.tick()
    events = est.pop_events()
    assert est.counts['resets'] == 1 and est.counts['initialisations'] == 2
    assert any(ev.level == 'warn' and 'IMU stamps jumped forward by 1.010 s' in ev.message
               for ev in events)
    assert est.last_estimate.tether[2] == pytest.approx(hover.q3, abs=0.01)


def test_auto_platform_mode_switches_and_reports(settings):
    hover = Hover(settings, ideal=True, platform=False)
    est = Estimator(settings)
    for k in range(300):
        t = hover.feed(est, k)
        if k < 100:
            est.add(PlatformSample(t, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
        e = est.tick()
        if k == 80:
            assert e.platform_known
    assert not est.last_estimate.platform_known
    messages = [ev.message for ev in est.pop_events()]
    assert any('now known' in m for m in messages)
    assert any('now unknown' in m for m in messages)
    # Unknown platform motion adds the anchor's acceleration to the velocity process noise.
    accel_rows = np.diag(est._ukf.Sv)[:3]
    np.testing.assert_allclose(accel_rows, settings.process_noise_std_unknown_platform[:3])
    assert accel_rows[0] == pytest.approx(math.hypot(
        400e-6 * G, settings.parameters['noise.platform_accel_density_m_s2_rthz']))


def test_replay_is_deterministic(settings):
    a = [e.state for e in run(settings, Hover(settings, seed=9), 3.0)[1]]
    b = [e.state for e in run(settings, Hover(settings, seed=9), 3.0)[1]]
    np.testing.assert_array_equal(np.array(a), np.array(b))


def test_published_covariances_are_symmetric_positive_definite(settings):
    _, estimates = run(settings, Hover(settings, seed=2), 2.0)
    for e in estimates[::37]:
        for C in (e.covariance, e.pose_covariance, e.twist_covariance):
            np.testing.assert_allclose(C, C.T, atol=1e-12 * np.abs(C).max())
            assert np.linalg.eigvalsh(0.5 * (C + C.T)).min() > 0.0


def test_a_run_time_change_reaches_every_monitor_that_holds_a_threshold():
    # the node's parameter change: Estimator.set_noise with the new settings
    est, unchanged = Estimator(EstimatorSettings.load()), Estimator(EstimatorSettings.load())
    motion, vibration = est.motion, est.vibration
    t, accel, gyro = 1000.0, np.array([0.0, 0.0, 9.8]), np.zeros(3)
    for k in range(5):
        assert est.add(ImuSample(t + 0.01 * k, accel, gyro))
        assert unchanged.add(ImuSample(t + 0.01 * k, accel, gyro))
    est.set_noise(EstimatorSettings.load(overrides={
        'imu.max_angular_accel_rad_s2': 10.0, 'imu.max_accel_step_m_s2': 5.0,
        'imu.implausible_confirm': 3, 'integrity.nis_warn': 2.0, 'integrity.nis_error': 6.0,
        'integrity.encoders_stale_s': 0.3, 'stuck.encoders_s': 0.5}))
    # a gyro step of 20 rad/s^2: plausible under the default 300, held under the new 10
    jump = ImuSample(t + 0.05, accel, np.array([0.2, 0.0, 0.0]))
    assert est.add(jump) and unchanged.add(jump)
    assert est.counts['imu_samples_held'] == 1 and unchanged.counts['imu_samples_held'] == 0
    check, integrity = est._imu_check, est.integrity
    assert (check.max_accel_step_m_s2, check.confirm) == (5.0, 3)
    assert (integrity.nis_warn, integrity.nis_error) == (2.0, 6.0)
    assert integrity.stale_s['encoders'] == 0.3 and est._stuck['encoders'].stuck_s == 0.5
    # the IMU noise unchanged: the monitors measuring against it keep their history
    assert est.motion is motion and est.vibration is vibration
    est.set_noise(EstimatorSettings.load(overrides={'noise.gyro_rms_deg_s': 0.2}))
    assert est.motion is not motion and est.vibration is not vibration
    assert est._imu_check.max_angular_accel_rad_s2 == 300.0 and integrity.nis_warn == 3.0
