"""The posterior Cramér-Rao bound (tethered_ukf/bound.py) and ``evaluate --bound``."""

import math
from pathlib import Path

import numpy as np
import pytest
from tethered_ukf import bound
from tethered_ukf import quaternion as quat


def _linear_gaussian(steps: int = 60):
    """Return a 3-state tracking problem: F, Q, H, R (time-varying H, 2 sensors)."""
    rng = np.random.default_rng(7)
    dt = 0.1
    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 0.98]])
    G = np.array([[0.0], [0.0], [1.0]])
    Q = 0.3 ** 2 * G @ G.T + 1e-6 * np.eye(3)
    H_pos = np.array([[1.0, 0.0, 0.0]])
    H_both = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    R_pos = np.array([[0.5 ** 2]])
    R_both = np.array([[0.5 ** 2, 0.01], [0.01, 0.2 ** 2]])
    Hs, Rs = [], []
    for k in range(steps):
        if k % 5 == 0:
            Hs.append(H_both)
            Rs.append(R_both)
        elif k % 7 == 3:
            Hs.append(None)      # no measurement this step
            Rs.append(None)
        else:
            Hs.append(H_pos)
            Rs.append(R_pos)
    P0 = np.diag([1.0, 0.5, 0.2])
    return F, Q, Hs, Rs, P0, rng


def _whitened(H, R):
    if H is None:
        return None
    L = np.linalg.cholesky(R)
    return np.linalg.solve(L, H)


def test_bound_of_a_linear_gaussian_problem_is_the_kalman_covariance_and_is_attained():
    F, Q, Hs, Rs, P0, rng = _linear_gaussian()
    steps = len(Hs)
    Fs = np.repeat(F[np.newaxis], steps, axis=0)
    Qs = np.repeat(Q[np.newaxis], steps, axis=0)
    filtered, predicted = bound.riccati(P0, Fs, Qs, [_whitened(H, R) for H, R in zip(Hs, Rs)])
    smoothed = bound.rts_smoother(filtered, predicted, Fs)

    # The textbook Kalman filter (unwhitened R, standard update) gives the same covariances.
    P = P0.copy()
    for k in range(steps):
        if k:
            P = F @ P @ F.T + Q
        np.testing.assert_allclose(predicted[k], P, rtol=1e-10, atol=1e-14)
        if Hs[k] is not None:
            S = Hs[k] @ P @ Hs[k].T + Rs[k]
            K = P @ Hs[k].T @ np.linalg.inv(S)
            P = P - K @ S @ K.T
        np.testing.assert_allclose(filtered[k], P, rtol=1e-10, atol=1e-14)

    # Monte Carlo: the Kalman filter's and the RTS smoother's mean squared errors are the
    # two bounds (attained, since the problem is linear-Gaussian), within sampling error.
    runs = 4000
    x = rng.multivariate_normal(np.zeros(3), P0, runs).T            # (3, runs)
    xs, ys = [], []
    for k in range(steps):
        if k:
            x = F @ x + rng.multivariate_normal(np.zeros(3), Q, runs).T
        xs.append(x)
        ys.append(None if Hs[k] is None else
                  Hs[k] @ x + rng.multivariate_normal(np.zeros(len(Rs[k])), Rs[k], runs).T)
    m = np.zeros((3, runs))
    P = P0.copy()
    means, covs, preds, pred_covs = [], [], [], []
    for k in range(steps):
        if k:
            m, P = F @ m, F @ P @ F.T + Q
        preds.append(m)
        pred_covs.append(P)
        if Hs[k] is not None:
            S = Hs[k] @ P @ Hs[k].T + Rs[k]
            K = P @ Hs[k].T @ np.linalg.inv(S)
            m = m + K @ (ys[k] - Hs[k] @ m)
            P = P - K @ S @ K.T
        means.append(m)
        covs.append(P)
    smooth = [None] * steps
    smooth[-1] = means[-1]
    for k in range(steps - 2, -1, -1):
        C = covs[k] @ F.T @ np.linalg.inv(pred_covs[k + 1])
        smooth[k] = means[k] + C @ (smooth[k + 1] - preds[k + 1])
    mse_f = np.array([np.mean((means[k] - xs[k]) ** 2, axis=1) for k in range(steps)])
    mse_s = np.array([np.mean((smooth[k] - xs[k]) ** 2, axis=1) for k in range(steps)])
    # time-averaged, the relative sampling error of a mean square over 4000 runs is ~2 %
    ratio_f = mse_f.mean(0) / np.einsum('kii->ki', filtered).mean(0)
    ratio_s = mse_s.mean(0) / np.einsum('kii->ki', smoothed).mean(0)
    np.testing.assert_allclose(ratio_f, 1.0, atol=0.06)
    np.testing.assert_allclose(ratio_s, 1.0, atol=0.06)
    # and the smoother is never worse than the filter, clearly better on average
    d_s, d_f = np.einsum('kii->ki', smoothed), np.einsum('kii->ki', filtered)
    assert np.all(d_s <= d_f + 1e-12)
    assert np.all(d_s.mean(0) < 0.8 * d_f.mean(0))


def test_a_mistuned_kalman_filter_has_the_error_covariance_tuned_filter_says():
    F, Q, Hs, Rs, P0, rng = _linear_gaussian()
    Hs[0] = Rs[0] = None          # tuned_filter: step 0 is the initialisation
    steps = len(Hs)
    Fs = np.repeat(F[np.newaxis], steps, axis=0)
    Qs = np.repeat(Q[np.newaxis], steps, axis=0)
    exact = bound.riccati(P0, Fs, Qs, [_whitened(H, R) for H, R in zip(Hs, Rs)])[0]
    rows = [None if H is None else (H, R, R) for H, R in zip(Hs, Rs)]
    same = bound.tuned_filter(P0, Fs, Qs, Qs, rows, P0)
    np.testing.assert_allclose(same, exact, rtol=1e-9, atol=1e-14)
    # a filter that thinks its sensors 3x noisier and its process 4x quieter
    Qa, P0a = Qs / 16.0, 4.0 * P0
    rows = [None if H is None else (H, R, 9.0 * R) for H, R in zip(Hs, Rs)]
    predicted = bound.tuned_filter(P0, Fs, Qs, Qa, rows, P0a)
    assert np.all(np.einsum('kii->ki', predicted).mean(0)
                  > 1.05 * np.einsum('kii->ki', exact).mean(0))
    runs = 4000
    x = rng.multivariate_normal(np.zeros(3), P0, runs).T
    m, Pa = np.zeros((3, runs)), P0a.copy()
    mse = []
    for k in range(steps):
        if k:
            x = F @ x + rng.multivariate_normal(np.zeros(3), Q, runs).T
            m, Pa = F @ m, F @ Pa @ F.T + Qa[k]
            if rows[k] is not None:
                H, R, Ra = rows[k]
                y = H @ x + rng.multivariate_normal(np.zeros(len(R)), R, runs).T
                K = Pa @ H.T @ np.linalg.inv(H @ Pa @ H.T + Ra)
                m = m + K @ (y - H @ m)
                Pa = (np.eye(3) - K @ H) @ Pa @ (np.eye(3) - K @ H).T + K @ Ra @ K.T
        mse.append(np.mean((m - x) ** 2, axis=1))
    ratio = np.mean(mse, axis=0) / np.einsum('kii->ki', predicted).mean(0)
    np.testing.assert_allclose(ratio, 1.0, atol=0.06)


def test_retract_and_difference_are_inverse():
    q = quat.quaternion_from_euler(0.1, -0.2, 2.0)
    x = np.concatenate(([0.01, -0.02, 10.0], [0.1, 0.2, -0.1], q, np.arange(9) * 1e-3))
    delta = np.random.default_rng(1).normal(0.0, 1e-2, (bound.ERROR_SIZE, 5))
    np.testing.assert_allclose(bound.difference(bound.retract(x, delta), x), delta,
                               atol=1e-12)


@pytest.fixture(scope='module')
def short_run(tmp_path_factory):
    """Seed 4, 20 s of experiment 1: its bag, replay with the platform known, and bound."""
    from tethered_ukf.commands.evaluate import simulate_seed
    from tethered_ukf.estimator import EstimatorSettings
    from tethered_ukf.evaluation import rms_errors
    from tethered_ukf.replay import replay

    out = tmp_path_factory.mktemp('bound') / 'seed4'
    bag_dir = Path(simulate_seed('experiment1', 4, False, [], 20.0, str(out)))
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    result = replay(bag_dir, settings)
    assert result.counts['starts_at_rest'] == 1
    # the prior averages the filter's start window, as the filter does
    b = bound.pcrb(bound.trajectory_from_bag(bag_dir), lag_steps=5,
                   tuning=bound.FilterTuning.from_settings(settings, at_rest=True))
    return bag_dir, rms_errors(result.series, result.truth), b


def test_bound_of_a_short_run_is_below_the_filter_and_within_a_plausible_factor(short_run):
    _, rms, b = short_run
    root = bound.summarise([b])
    for key in bound.BOUND_KEYS:
        # no estimator beats the smoothing bound; the fusion lag costs a little
        assert root['smoothing'][key] < root['filtering'][key] <= root['lagged'][key], key
        # a working filter is within a small factor of the bound (README: 1.0-1.2 over
        # 20 seeds). The bound is of the expected mean square; one seed's scatters about
        # it, its attitude set early by its one draw of the accelerometer and magnetometer
        # biases: this seed's q2 is at 0.92 of it, its roll at 0.58, so two-sided, looser
        # for the attitude.
        low = 0.8 if key in ('q1_deg', 'q2_deg', 'q3_m') else 0.5
        assert low * root['filtering'][key] < rms[key] < 2.5 * root['filtering'][key], (
            key, rms[key], root['filtering'][key])
    # the bound starts at the prior (the first samples) and tightens as data come in
    first, last = np.sqrt(b.filtering[0]), np.sqrt(b.filtering[-1])
    assert np.all(last < first)
    # the initial tilt is the accelerometer bias over g, ~0.26 deg for the draw's std
    assert 0.15 < first[3] < 0.4 and 0.15 < first[4] < 0.4


def test_the_tuning_matched_to_the_run_in_all_its_assumptions_is_the_bound(short_run):
    bag_dir, _, b = short_run
    from tethered_ukf.estimator import EstimatorSettings

    t = bound.trajectory_from_bag(bag_dir)
    tuning = bound.FilterTuning.from_settings(
        EstimatorSettings.load(None, {'platform_motion': 'known'}), at_rest=True)
    m = bound.pcrb(t, tuning=tuning, matched=bound.TUNING_ASSUMPTIONS + ('all',))
    # every assumption as the run drew it: the filter's gains are the bound's own
    np.testing.assert_allclose(m.matched['all'], m.filtering, rtol=1e-9)
    # the tuning itself, and each assumption alone, is above the bound, and none of them
    # is the bound (each changes something the run contradicts)
    ms = m.mean_square()
    for name in bound.TUNING_ASSUMPTIONS:
        for key in bound.BOUND_KEYS:
            assert ms[f'tuned:{name}'][key] > ms['filtering'][key] * (1 - 1e-9), (name, key)
        assert not np.allclose(m.matched[name], m.tuned), name
    np.testing.assert_allclose(m.tuned, b.tuned, rtol=1e-12)
    # the matching itself
    one = bound.matched_tuning(t, tuning, ['bias_prior', 'start_velocity'])
    np.testing.assert_array_equal(one.initial_std[9:], t.bias_prior_std)
    np.testing.assert_array_equal(one.initial_std[3:6], 1e-3)
    np.testing.assert_array_equal(one.process_noise_std, tuning.process_noise_std)
    noise = bound.matched_tuning(t, tuning, ['process_noise', 'bias_walk'])
    np.testing.assert_allclose(noise.process_noise_std[0:3], t.accel_std_m_s2 * 0.1)
    np.testing.assert_allclose(noise.process_noise_std[3:6], t.gyro_std_rad_s * 0.1)
    assert not noise.process_noise_std[6:].any()
    with pytest.raises(ValueError, match='unknown tuning assumptions'):
        bound.matched_tuning(t, tuning, ['wind'])


def test_bound_refuses_a_bag_without_noise(tmp_path):
    from tethered_ukf.commands.evaluate import simulate_seed

    bag_dir = simulate_seed('experiment1', 1, True, [], 0.5, str(tmp_path / 'ideal'))
    with pytest.raises(ValueError, match='ideal sensors have no noise'):
        bound.trajectory_from_bag(bag_dir)


def test_evaluate_bound_json_and_table(capsys):
    import json

    from tethered_ukf.cli import main

    assert main(['evaluate', '--seeds', '1', '--jobs', '1', '--duration', '4', '--bound',
                 '--json']) == 0
    summary = json.loads(capsys.readouterr().out)
    for mode in ('known', 'unknown'):
        m = summary['modes'][mode]
        assert set(m['bound']) == {'filtering', 'smoothing', 'lagged'}
        if mode == 'known':
            assert set(m['linearised_filter_rms']) == set(bound.BOUND_KEYS)
        for kind in m['bound'].values():
            assert set(kind) == set(m['rms']) == set(bound.BOUND_KEYS)
        for key in bound.BOUND_KEYS:
            f, s = m['bound']['filtering'][key], m['bound']['smoothing'][key]
            assert 0.0 < s < f
            # one seed: the root mean square over the seeds is that seed's RMS
            assert m['efficiency'][key] == pytest.approx(m['rms'][key]['mean'] / f, rel=1e-12)
            # one seed: the paper's value is above all of our seeds or none
            below = m['rms'][key]['mean'] < summary['paper'][mode][key]
            assert m['paper_percentile'][key] == (100.0 if below else 0.0)
    assert main(['evaluate', '--seeds', '1', '--jobs', '1', '--duration', '4',
                 '--bound', '--tuning-costs']) == 0
    out = capsys.readouterr().out
    assert 'filtering bound' in out and 'known: RMS / filtering bound' in out
    assert '  start velocity as drawn' in out and '  all as drawn' in out
    # one seed has no distribution to place the paper's value in: the JSON only
    assert "the paper's value is above this percent of our seeds" not in out


def test_evaluate_bound_refuses_ideal_sensors(capsys):
    from tethered_ukf.cli import main

    assert main(['evaluate', '--seeds', '1', '--bound', '--ideal-sensors']) == 2
    assert 'noise-free sensors have no bound' in capsys.readouterr().err


def _hover_state(length_m=10.0):
    """Return the filter state of a level hover over the anchor, tether vertical."""
    from tethered_ukf import model

    x = np.zeros(model.NX)
    x[model.P] = [0.0, 0.0, length_m]
    x[model.Q] = [1.0, 0.0, 0.0, 0.0]
    return x


def _model():
    from tethered_ukf import model

    return model.TetheredHelicopterModel(model.ModelParameters(
        com_above_joint_m=0.3, imu_from_com_m=np.array([0.05, 0.0, 0.1]),
        altimeter_from_joint_m=np.array([0.25, 0.0, 0.05]), gravity_m_s2=9.80665,
        earth_field_enu_T=np.array([0.0, 2.4e-5, -3.3e-5])))


def test_platform_velocity_noise_enters_the_tether_state_as_dt_over_the_length():
    from tethered_ukf import model

    m = _model()
    u = model.ProcessInput(accel_m_s2=np.array([0.0, 0.0, 9.80665]), gyro_rad_s=np.zeros(3),
                           gyro_prev_rad_s=np.zeros(3), dt_s=0.01,
                           platform_velocity_enu_m_s=np.zeros(3),
                           platform_quat=np.array([1.0, 0.0, 0.0, 0.0]))
    G = bound._platform_velocity_map(m, _hover_state(10.0), u)
    # the anchor moving at 1 m/s for 10 ms turns a 10 m tether by 1 mrad, shortens it 1 cm
    np.testing.assert_allclose(np.sort(np.abs(G[0:2, 0:2]).ravel()), [0, 0, 1e-3, 1e-3],
                               atol=2e-6)
    assert G[2, 2] == pytest.approx(-0.01, rel=1e-3)
    # nothing else of the state feels the platform's velocity within one step
    assert np.abs(G[3:]).max() < 1e-9


def test_platform_tilt_moves_the_range_by_the_altimeters_horizontal_offset():
    # PA is 0.25 m forward of the anchor's vertical: a tilt of the deck by 1 mrad about
    # north moves the plane under it by 0.25 mm; about east and up it moves nothing
    gain = bound._altimeter_platform_gain(_model(), _hover_state(), np.array([1., 0, 0, 0]))
    assert gain == pytest.approx(0.25, rel=1e-4)


@pytest.fixture(scope='module')
def noisy_bags(tmp_path_factory):
    """6 s of experiment 1, seed 2: plain, with vibration, with noisy odometry."""
    from tethered_ukf.commands.evaluate import simulate_seed
    from tethered_ukf.config import default_config_path

    root = tmp_path_factory.mktemp('noisy')
    files = {'plain': None, 'vibration': 'hard_vibration.yaml',
             'platform_odometry_noise': 'hard_platform_odometry_noise.yaml',
             'realistic_timing': 'sim_realistic_timing.yaml'}
    return {name: Path(simulate_seed('experiment1', 2, False, [], 6.0, str(root / name),
                                     file and str(default_config_path(file))))
            for name, file in files.items()}


def test_the_bound_of_realistic_timing_starts_from_the_first_samples_a_step_late(noisy_bags):
    # the aiding sensors sampled 2-7 ms after the IMU: their first samples are at step 1
    late = bound.trajectory_from_bag(noisy_bags['realistic_timing'])
    assert not (late.encoders[0] or late.altimeter[0] or late.magnetometer[0])
    assert late.encoders[1] and late.altimeter[1] and late.magnetometer[1]
    late_bound = bound.summarise([bound.pcrb(late)])['filtering']
    on_grid = bound.summarise([bound.pcrb(bound.trajectory_from_bag(
        noisy_bags['plain']))])['filtering']
    for key in bound.BOUND_KEYS:
        # the same seed's noise and drops of 0.2 %: at or a little above the synchronous
        # sensors' bound (measured 1.027, 1.034, 1.005, attitude 1.000)
        assert 0.995 < late_bound[key] / on_grid[key] < 1.06, (key, late_bound, on_grid)


def test_the_bound_leaves_out_the_vibration_and_carries_the_odometry_noise(noisy_bags):
    from dataclasses import replace

    plain = bound.trajectory_from_bag(noisy_bags['plain'])
    shaken = bound.trajectory_from_bag(noisy_bags['vibration'])
    noisy = bound.trajectory_from_bag(noisy_bags['platform_odometry_noise'])
    # vibration left out of the bound (a true lower bound): the same seed's drawn noise
    np.testing.assert_array_equal(shaken.accel_std_m_s2, plain.accel_std_m_s2)
    np.testing.assert_array_equal(shaken.gyro_std_rad_s, plain.gyro_std_rad_s)
    assert not np.array_equal(shaken.accel_m_s2, plain.accel_m_s2)    # the bag is shaken
    assert (plain.platform_velocity_std_m_s, plain.platform_attitude_std_rad) == (0.0, 0.0)
    assert noisy.platform_velocity_std_m_s == 0.05
    assert noisy.platform_attitude_std_rad == pytest.approx(math.radians(0.1))
    with_noise = bound.summarise([bound.pcrb(noisy)])['filtering']
    exact = bound.summarise([bound.pcrb(replace(noisy, platform_velocity_std_m_s=0.0,
                                                platform_attitude_std_rad=0.0))])['filtering']
    for key in bound.BOUND_KEYS:
        assert with_noise[key] >= exact[key] * (1 - 1e-9), key
    # the velocity noise walks the tether angles, 0.05 m/s * 10 ms / 10 m = 0.003 deg a
    # step against 0.5 deg encoders at 100 Hz: over these 6 s q1 1.058x, q2 1.023x
    assert 1.03 * exact['q1_deg'] < with_noise['q1_deg'] < 1.10 * exact['q1_deg']
    assert 1.01 * exact['q2_deg'] < with_noise['q2_deg'] < 1.05 * exact['q2_deg']
    # the deck's 0.1 deg reaches the range as 0.25 m * 1.7 mrad = 0.4 mm, against the
    # altimeter's 0.1 m: nothing
    assert with_noise['q3_m'] < 1.01 * exact['q3_m']


def test_a_restart_bound_loses_the_attitude_and_regains_it(short_run):
    # A reset at 12 s of the 20 s run (an IMU outage's end) keeps only the biases (their
    # bound's covariance there): the restart's bound starts far above the run's in the
    # tilt and comes back within 2x of it in RMS, every variable at once, within seconds
    # (README "Faults": 1.3-3.3 s on seeds 1-10 of the fault suite's outage).
    from tethered_ukf.restart_bound import bound_recovery_s, restart_bound, trajectory_from
    bag_dir, _, _ = short_run
    t = bound.trajectory_from_bag(bag_dir)
    tail = trajectory_from(t, 1200)
    assert len(tail.time_s) == len(t.time_s) - 1200 and tail.time_s[0] == t.time_s[1200]
    assert np.array_equal(tail.state, t.state[1200:]) and tail.params is t.params
    full, restart = restart_bound(t, 12.0, 0.5)
    assert restart.time_s[0] == pytest.approx(t.time_s[0] + 12.0, abs=1e-6)
    assert full.bias_covariance.shape == (len(t.time_s), 9, 9)
    same = full.filtering[1200:]
    ratio = np.sqrt(restart.filtering / same)
    # at the restart the tether and the yaw start again from one sample each: several
    # times the run's, converged over 12 s; the tilt, from one accelerometer sample less
    # its carried bias, above it (on this seed 1.14x roll, 1.72x pitch)
    assert np.all(ratio[0, [0, 1, 2, 5]] > 3.0) and np.all(ratio[0, 3:5] > 1.1), ratio[0]
    # it never knows more than the run that kept its data (to the linearisation's 2 %)
    assert ratio.min() > 0.98, ratio.min(axis=0)
    # and 8 s later, at the end of the run, within 2x of it (the roll the slowest: 1.76x)
    assert np.all(ratio[-100:].mean(axis=0) < 2.0), ratio[-100:].mean(axis=0)
    recovery = bound_recovery_s(full, restart)
    assert recovery is not None and 0.3 < recovery < 6.0, recovery
    # a bound is within 2x of itself at once
    assert bound_recovery_s(full, full) == 0.0
    with pytest.raises(ValueError, match='not inside the run'):
        restart_bound(t, 25.0, 0.5)
