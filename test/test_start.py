"""
A start on a vibrating or moving airframe is honest (issues 9 and 13).

The simulator makes the conditions: rotor vibration on the IMU (config/hard_vibration.yaml)
and a start in gusts. Before the start averaged its accelerometer and took the samples'
scatter and the vehicle's own acceleration into its covariance, its first estimate was
12-27 sigma off in tilt with rotor vibration (NEES 130-700 over the first second, 18
dof) while the innovations looked normal.
"""

import math

import numpy as np
import pytest

from tethered_ukf.cli import main as cli_main
from tethered_ukf.config import default_config_path
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.evaluation import nees, nees_band
from tethered_ukf.replay import replay
import yaml

SEEDS = (1, 2, 3)


def short_copy(directory, name, seconds):
    """Write a copy of a shipped scenario cut to ``seconds``; return its path."""
    document = yaml.safe_load(default_config_path(f'{name}.yaml').read_text())
    document['scenario']['ros__parameters']['duration_s'] = seconds
    path = directory / f'{name}_{seconds:g}s.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def simulated(directory, name, seed, sim_config=None, seconds=4.0):
    """Simulate ``seconds`` of a scenario into a bag; return its path."""
    out = directory / f'{name}_{seed}'
    args = ['simulate', '--scenario', str(short_copy(directory, name, seconds)), '--seed',
            str(seed), '--out', str(out), '--quiet']
    if sim_config is not None:
        args += ['--config', str(default_config_path(sim_config))]
    assert cli_main(args) == 0
    return out


def first_second_nees(result):
    stamps, values = nees(result.series, result.truth)
    return values[stamps - stamps[0] < 1.0]


@pytest.fixture(scope='module')
def vibrating(tmp_path_factory):
    """Return the replays of 4 s of experiment 1 with rotor vibration, seeds 1-3."""
    tmp = tmp_path_factory.mktemp('vibrating')
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    return [replay(simulated(tmp, 'experiment1', seed, 'hard_vibration.yaml'), settings,
                   keep_estimates=True) for seed in SEEDS]


def test_a_start_with_rotor_vibration_is_consistent(vibrating):
    # over the first second the averaged NEES of three runs within the 99 % band's top
    first = np.concatenate([first_second_nees(r) for r in vibrating])
    _, hi = nees_band(len(SEEDS), confidence=0.99)
    assert first.mean() < hi, first.mean()
    # and per run no first-second NEES beyond the 99.9 % point of one 18-dof draw (42.3)
    for r in vibrating:
        assert first_second_nees(r).max() < 42.3


def test_the_start_waits_for_its_window_and_reports_the_vibration(vibrating):
    settings = EstimatorSettings.load(None)
    assert settings.start_window_samples == 50          # 0.5 s at 100 Hz
    for r in vibrating:
        assert r.counts['initialisations'] == 1
        assert r.counts['start_accel_scatter_high'] == 1
        warned = [e for e in r.events if 'accelerometer scattered' in e.message]
        assert len(warned) == 1 and warned[0].level == 'warn'
        ratio = float(warned[0].message.split('scattered ')[1].split('x')[0])
        # 0.85-1.22 m/s^2 of vibration on a configured 0.039 m/s^2 per sample: 20-40x
        assert 15.0 < ratio < 60.0, ratio
        started = [e for e in r.events if e.message.startswith('initialised')]
        assert '50 accelerometer samples averaged' in started[0].message
        # the filter starts at its 50th IMU sample, 0.49 s after the first; its first
        # estimate is propagated to the newest sample, the fusion lag ahead
        assert r.series.stamp_s[0] - r.truth.stamp_s[0] == pytest.approx(
            0.49 + settings.fusion_lag_s, abs=0.011)


def test_the_vibration_is_reported_for_the_whole_flight(vibrating):
    # the filter's noise settings are 25-35x below the IMU's shaking: never OK
    for r in vibrating:
        assert all(e.health == 'warn' for e in r.estimates)
        flagged = [any(x.startswith('IMU vibration') for x in e.health_reasons)
                   for e in r.estimates]
        # from its first full averaging window (1 s, from the first IMU sample) on
        stamps = np.array([e.stamp_s for e in r.estimates]) - r.truth.stamp_s[0]
        assert all(f for f, t in zip(flagged, stamps) if t > 1.1)


def test_a_calm_start_does_not_report_a_scatter(tmp_path):
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    r = replay(simulated(tmp_path, 'experiment1', 1, seconds=2.0), settings,
               keep_estimates=True)
    assert r.counts.get('start_accel_scatter_high', 0) == 0
    assert not [e for e in r.events if 'scattered' in e.message]
    reasons = {x for e in r.estimates for x in e.health_reasons}
    assert reasons == {'initialising'}                           # no vibration either
    # a calm start is conservative: the allowed acceleration is not there (first second's
    # NEES 4.9 on seed 1, below the 18 degrees of freedom, and never beyond the 95 % point
    # of one draw, 28.9)
    values = first_second_nees(r)
    assert 1.0 < values.mean() < 18.0
    assert values.max() < 28.9


def feed_hover(est, hover, ks, imu_nan=(), encoders_from=0, mag_until=None):
    """Feed samples ``ks`` of a test_estimator Hover, with NaN IMU samples and gaps."""
    from tethered_ukf.samples import (AltimeterSample, EncoderSample, ImuSample,
                                      MagnetometerSample, PlatformSample)
    G = 9.80665
    starts = []
    for k in ks:
        t = hover.t0 + 0.01 * k
        rot, q1, q2, range_m = hover.truth(k)
        R = rot.as_matrix()
        w = np.array([0.0, 0.0, hover.rate])
        accel = R.T @ np.array([0.0, 0.0, G]) + np.cross(w, np.cross(
            w, hover.prm.imu_from_com_m))
        if k in imu_nan:
            accel = np.full(3, np.nan)
        est.add(ImuSample(t, accel, w))
        if k >= encoders_from:
            est.add(EncoderSample(t, q1, q2))
        if k % 10 == 0:
            if mag_until is None or k < mag_until:
                est.add(MagnetometerSample(t, R.T @ hover.prm.earth_field_enu_T))
            est.add(AltimeterSample(t, range_m, 0.2, 100.0))
        est.add(PlatformSample(t, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])))
        before = est.counts['initialisations']
        e = est.tick()
        if est.counts['initialisations'] > before:
            starts.append((k, e))
    return starts


def attitude_error_deg(hover, e):
    from scipy.spatial.transform import Rotation
    k = round((e.stamp_s - hover.t0) * 100)
    q = e.quaternion
    turn = hover.truth(k)[0] * Rotation.from_quat([q[1], q[2], q[3], q[0]]).inv()
    return math.degrees(np.linalg.norm(turn.as_rotvec()))


def test_a_cold_start_is_not_made_on_a_held_imu_sample():
    # Spinning at 30 deg/s, the IMU NaN (held) over 0.55-0.99 s, the encoders first at
    # 0.80 s: the window was full at 0.54 s; a start on a held sample at 0.80 s would have
    # put the attitude 0.26 s (7.8 deg of turn) behind its stamp.
    from test_estimator import Hover
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    hover = Hover(settings, ideal=True, yaw_rate_deg_s=30.0)
    est = Estimator(settings)
    starts = feed_hover(est, hover, range(300), imu_nan=range(55, 100), encoders_from=80)
    assert est.counts['imu_samples_held'] == 45
    (k, e), = starts
    assert k >= 100                       # the first real sample after the held ones
    assert attitude_error_deg(hover, est.last_estimate) < 0.2


def test_a_cold_start_waits_for_a_fresh_magnetometer_sample():
    # After a reset with the magnetometer gone silent, its last sample (1.5 s old) is not
    # a heading: the filter waits (counted) until the magnetometer is back.
    from test_estimator import Hover
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    hover = Hover(settings, ideal=True, yaw_rate_deg_s=30.0)
    est = Estimator(settings)
    feed_hover(est, hover, range(200), mag_until=150)
    assert est.counts['initialisations'] == 1
    est.reset('test')
    waiting = est.counts['ticks_waiting_for_sensors']
    starts = feed_hover(est, hover, range(200, 500), mag_until=150)
    assert starts == [] and not est.initialised
    assert est.counts['ticks_waiting_for_sensors'] - waiting == 300
    starts = feed_hover(est, hover, range(500, 700))
    (k, e), = starts
    # the window is full already: the first fresh magnetometer sample (at 500) starts it
    # when the fusion horizon, 5 samples behind, releases it
    assert k == 505
    assert attitude_error_deg(hover, est.last_estimate) < 0.2
