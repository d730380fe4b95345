"""
The compiled SR-UKF step (tethered_ukf.srukf_kernel) equals the numpy path to 1e-10.

Per phase on random states, covariances and inputs with every sensor subset the estimator
fuses (the model's ``h`` and the fusion's stacked ``h``, at a sample's own stamp, with
the magnetometer's tangent plane), and chained over 15 s of the shipped bag in both
platform modes, the published covariances included (compiled too; per call in
test_outputs_kernel); the numpy path when forced, when numba is missing and for another model;
the numpy path's errors when the compiled result fails. The kernel is loaded once for the
module (compiled on a machine's first run, about 6 s, then read from numba's cache).
"""

from collections import Counter
import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from test_equality import bag_estimates as run_bag, PUBLISHED
from tethered_ukf import fusion, model, srukf_kernel
from tethered_ukf import quaternion as quat
from tethered_ukf.config import ConfigError, ESTIMATOR_PARAMS, load_parameters
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.gating import InnovationGates
from tethered_ukf.integrity import IntegrityMonitor
from tethered_ukf.samples import AltimeterSample, EncoderSample, MagnetometerSample
from tethered_ukf.srukf import DowndateError, SquareRootUKF

pytest.importorskip('numba', reason='numba is not installed (the fast extra)')

TOLERANCE = 1e-10
SUBSETS = [(e, a, m) for e in (True, False) for a in (True, False) for m in (True, False)
           if e or a or m]


@pytest.fixture(scope='module')
def kernel():
    k = srukf_kernel.kernel_for('numba')
    assert k.wait(600.0), k.failed
    return k


@pytest.fixture(scope='module')
def settings():
    return EstimatorSettings.load()


def assert_close(new, ref, what):
    """Each row of ``new`` within TOLERANCE of ``ref``, relative to the row's scale."""
    new, ref = np.atleast_2d(new), np.atleast_2d(ref)
    assert new.shape == ref.shape, what
    scale = np.maximum(np.abs(ref).max(axis=1, keepdims=True), 1e-300)
    err = float((np.abs(new - ref) / scale).max())
    assert err <= TOLERANCE, (what, err)


def random_filter(rng, settings, angle_rad=0.4):
    """Return ``(x, S)``: a random state near hover and a random lower factor."""
    x = np.zeros(model.NX)
    x[model.P] = [rng.uniform(-angle_rad, angle_rad), rng.uniform(-angle_rad, angle_rad),
                  rng.uniform(3.0, 30.0)]
    x[model.V] = rng.normal(0.0, 1.0, 3)
    x[model.Q] = quat.normalise(rng.normal(0.0, 1.0, 4))
    x[model.BA] = rng.normal(0.0, 0.05, 3)
    x[model.BG] = rng.normal(0.0, 0.005, 3)
    x[model.BM] = rng.normal(0.0, 2e-6, 3)
    std = settings.initial_std * rng.uniform(0.05, 1.0, model.NX)
    # correlated: a random unit-diagonal lower factor, scaled by the standard deviations
    C = np.tril(rng.normal(0.0, 0.3, (model.NX, model.NX)), -1) + np.eye(model.NX)
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    return x, std[:, None] * C


def random_inputs(rng, settings):
    q_platform = quat.normalise(np.array([1.0, *rng.normal(0.0, 0.05, 3)]))
    gyro = rng.normal(0.0, 0.3, 3)
    process = model.ProcessInput(
        accel_m_s2=np.array([0.0, 0.0, settings.model.gravity_m_s2]) + rng.normal(0.0, 1.0, 3),
        gyro_rad_s=gyro, gyro_prev_rad_s=gyro + rng.normal(0.0, 0.01, 3),
        dt_s=rng.uniform(0.002, 0.02), platform_velocity_enu_m_s=rng.normal(0.0, 1.0, 3),
        platform_quat=q_platform,
        angular_accel_rad_s2=None if rng.uniform() < 0.5 else rng.normal(0.0, 2.0, 3))
    return process, q_platform


def pair(x, S, settings, kernel, alpha=None):
    """Return the same filter twice: on the numpy path and with the kernel."""
    made = []
    for k in (None, kernel):
        ukf = SquareRootUKF(x, S, np.diag(settings.process_noise_std),
                            np.diag(settings.measurement_noise_std),
                            settings.alpha if alpha is None else alpha, settings.beta,
                            settings.kappa)
        ukf.kernel = k
        made.append(ukf)
    return made


def compare_step(numpy_ukf, kernel_ukf, f, h_of, u, y):
    """Run predict, predict_measurement and update on both; compare every output."""
    p_ref, p_new = numpy_ukf.predict(f, u), kernel_ukf.predict(f, u)
    for name in ('prior', 'points', 'deviations', 'x', 'S', 'noise'):
        assert_close(getattr(p_new, name), getattr(p_ref, name), name)
    mp_ref = numpy_ukf.predict_measurement(p_ref, h_of(p_ref), u)
    mp_new = kernel_ukf.predict_measurement(p_new, h_of(p_new), u)
    for name in ('y', 'Sy', 'Pxy'):
        assert_close(getattr(mp_new, name), getattr(mp_ref, name), name)
    numpy_ukf.update(mp_ref, y)
    kernel_ukf.update(mp_new, y)
    assert_close(kernel_ukf.x[:, None], numpy_ukf.x[:, None], 'x')
    assert_close(kernel_ukf.S, numpy_ukf.S, 'S')
    assert_close(kernel_ukf.innovation, numpy_ukf.innovation, 'innovation')
    assert kernel_ukf.nis() == pytest.approx(numpy_ukf.nis(), rel=TOLERANCE)


@pytest.mark.parametrize('subset', SUBSETS, ids=lambda s: '+'.join(
    n for n, on in zip(('encoders', 'altimeter', 'magnetometer'), s) if on))
def test_each_phase_equals_the_numpy_path_with_the_models_h(kernel, settings, subset):
    encoders, altimeter, magnetometer = subset
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(sum(2 ** i * on for i, on in enumerate(subset)))
    served = kernel.served
    for _ in range(8):
        x, S = random_filter(rng, settings)
        process, q_platform = random_inputs(rng, settings)
        mu = model.MeasurementInput(altimeter=altimeter, magnetometer=magnetometer,
                                    platform_quat=q_platform, encoders=encoders)
        u = model.StepInput(process, mu)
        y = tethered.h(x, None, u) + rng.normal(0.0, 1e-3, mu.size)
        compare_step(*pair(x, S, settings, kernel), tethered.f, lambda p: tethered.h, u, y)
    assert kernel.served - served == 8 * 3          # every phase compiled, none declined


@pytest.mark.parametrize('sensors', [('encoders',), ('encoders', 'altimeter'),
                                     ('encoders', 'magnetometer'), ('altimeter',),
                                     ('magnetometer',), ('encoders', 'altimeter', 'magnetometer'),
                                     ('altimeter', 'magnetometer')])
def test_each_phase_equals_the_numpy_path_with_the_stacked_h_of_the_fusion(
        kernel, settings, sensors):
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(len(sensors) * 7 + len(sensors[0]))
    served = kernel.served
    fractions = []
    for _ in range(8):
        x, S = random_filter(rng, settings)
        process, q_platform = random_inputs(rng, settings)
        start, end = 10.0, 10.0 + process.dt_s
        samples = []
        for sensor in sensors:
            # stamped inside the step (interpolated points) or at its end
            stamp = end if rng.uniform() < 0.3 else rng.uniform(start, end)
            if sensor == 'encoders':
                samples.append((sensor, EncoderSample(stamp, *rng.normal(0.0, 0.2, 2))))
            elif sensor == 'altimeter':
                samples.append((sensor, AltimeterSample(stamp, rng.uniform(5.0, 20.0))))
            else:
                field = quat.rotate_inverse(x[model.Q], settings.model.earth_field_enu_T)
                samples.append((sensor, MagnetometerSample(
                    stamp, field + rng.normal(0.0, 5e-7, 3))))
        samples.sort(key=lambda s: s[1].stamp_s)
        (batch,) = fusion.batches(start, end, samples)
        parts = fusion.measurement_parts(batch, start, q_platform)
        fractions += [p.fraction for p in parts]
        y = np.concatenate([p.y for p in parts])
        compare_step(*pair(x, S, settings, kernel), tethered.f,
                     lambda p: fusion.stacked_h(tethered, p, parts), process, y)
    assert kernel.served - served == 8 * 3
    assert min(fractions) < 0.9 and max(fractions) == 1.0      # inside the step and at its end


def random_parts(rng, settings, x, process, q_platform, sensors):
    """Return ``(batch, parts)``: a sample per sensor stamped inside the step or at its end."""
    start, end = 10.0, 10.0 + process.dt_s
    samples = []
    for sensor in sensors:
        stamp = end if rng.uniform() < 0.3 else rng.uniform(start, end)
        if sensor == 'encoders':
            samples.append((sensor, EncoderSample(stamp, *(x[:2] + rng.normal(0.0, 0.01, 2)))))
        elif sensor == 'altimeter':
            height = model.altimeter_range(x[model.P], x[model.Q], q_platform, settings.model)
            samples.append((sensor, AltimeterSample(stamp, float(height) + rng.normal(0.0, 0.01))))
        else:
            field = (quat.rotate_inverse(x[model.Q], settings.model.earth_field_enu_T)
                     + x[model.BM])
            samples.append((sensor, MagnetometerSample(stamp, field + rng.normal(0.0, 5e-8, 3))))
    samples.sort(key=lambda s: s[1].stamp_s)
    (batch,) = fusion.batches(start, end, samples)
    return batch, fusion.measurement_parts(batch, start, q_platform)


@pytest.mark.parametrize('sensors', [('encoders',), ('encoders', 'altimeter'),
                                     ('encoders', 'magnetometer'), ('altimeter', 'magnetometer'),
                                     ('encoders', 'altimeter', 'magnetometer')])
def test_the_gated_step_is_its_phases_in_one_call_and_judges_each_part_as_numpy(
        kernel, settings, sensors):
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(11 + len(sensors) + len(sensors[0]))
    worst = {}
    for trial in range(8):
        x, S = random_filter(rng, settings, angle_rad=0.2)
        process, q_platform = random_inputs(rng, settings)
        batch, parts = random_parts(rng, settings, x, process, q_platform, sensors)
        y = fusion.stacked_y(parts)
        ends = np.cumsum([fusion.MEASUREMENT_ROWS[p.sensor] for p in parts], dtype=np.int64)
        numpy_ukf = pair(x, S, settings, kernel)[0]
        phases, fused = pair(x, S, settings, kernel)[1], pair(x, S, settings, kernel)[1]
        # the numpy path's NIS of each part, as the gate judges it (its rows of the stack)
        p_ref = numpy_ukf.predict(tethered.f, process)
        mp_ref = numpy_ukf.predict_measurement(p_ref, fusion.stacked_h(tethered, p_ref, parts))
        starts = np.concatenate(([0], ends[:-1]))
        values = [mp_ref.nis(y, slice(a, b)) for a, b in zip(starts, ends)]
        # every gate open (trial 0-3) or the last part's just below its NIS: gated
        gates = np.full(len(parts), 1e9)
        gated = trial >= 4
        if gated:
            gates[-1] = 0.5 * values[-1]
        x0, S0 = fused.x.copy(), fused.S.copy()
        served = kernel.served
        nis, prediction = kernel.gated_step(fused, tethered, process, parts, y, ends, gates)
        assert kernel.served - served == 1                       # one compiled call
        np.testing.assert_allclose(nis, values, rtol=1e-10, atol=1e-14)
        p_new = phases.predict(tethered.f, process)
        if gated:
            # nothing committed: the time update is the caller's, equal to predict's
            assert prediction is not None
            assert np.array_equal(fused.x, x0) and np.array_equal(fused.S, S0)
            for name in ('prior', 'points', 'deviations', 'x', 'S', 'noise'):
                assert_close(getattr(prediction, name), getattr(p_new, name), name)
            continue
        assert prediction is None
        mp_new = phases.predict_measurement(p_new, fusion.stacked_h(tethered, p_new, parts))
        phases.update(mp_new, y)
        # the same compiled phases, one after the other (compiled together: to rounding)
        for name in ('x', 'S', 'innovation', 'Sy', 'y_predicted'):
            new, ref = getattr(fused, name), getattr(phases, name)
            assert_close(new if new.ndim == 2 else new[:, None],
                         ref if ref.ndim == 2 else ref[:, None], name)
            worst[name] = max(worst.get(name, 0.0), float(np.abs(new - ref).max()))
        assert fused.nis() == pytest.approx(phases.nis(), rel=1e-12)
    print('largest differences from the phases one by one:', worst)


def gated(ukf, tethered, process, parts, batch):
    """Step ``ukf`` through fresh gates of 25; return ``(fused, rejections, NIS)``."""
    sensors = ('encoders', 'altimeter', 'magnetometer')
    rejected, nis = Counter(), {}
    gates = InnovationGates(IntegrityMonitor(1.0, 3.0, 10.0, dict.fromkeys(sensors, 1.0)),
                            rejected)
    fused = gates.step(ukf, tethered, process, parts, batch, dict.fromkeys(sensors, 25.0), nis)
    return fused, rejected, nis


@pytest.mark.parametrize('spiked', ['encoders', 'altimeter', 'magnetometer'])
def test_a_gated_part_is_judged_counted_and_left_out_on_both_paths(kernel, settings, spiked):
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(len(spiked))
    sensors = ('encoders', 'altimeter', 'magnetometer')
    x, S = random_filter(rng, settings, angle_rad=0.2)
    S = S * 0.2                              # a filter that has converged somewhat
    process, q_platform = random_inputs(rng, settings)
    batch, parts = random_parts(rng, settings, x, process, q_platform, sensors)
    # the spiked sensor's rows far beyond any gate
    spike = {'encoders': np.array([0.3, -0.3]), 'altimeter': np.array([20.0]),
             'magnetometer': np.array([0.5, -0.5])}[spiked]
    parts = [dataclasses.replace(p, y=p.y + spike) if p.sensor == spiked else p
             for p in parts]
    results = []
    for k in (None, kernel):
        ukf = pair(x, S, settings, kernel)[0 if k is None else 1]
        served = kernel.served
        fused, rejected, nis = gated(ukf, tethered, process, parts, batch)
        if k is not None:
            # the gated step, then the kept parts' prediction and update: all compiled
            assert kernel.served - served == 3
        results.append((fused, ukf.x, ukf.S, ukf.innovation, dict(rejected), nis))
    (f_ref, x_ref, S_ref, e_ref, r_ref, n_ref), (f_new, x_new, S_new, e_new, r_new, n_new) = \
        results
    assert f_ref and f_new and r_ref == r_new == {(spiked, 'innovation gate'): 1}, (r_ref, n_ref)
    assert set(n_ref) == set(n_new) == set(sensors) - {spiked}
    for sensor in n_ref:
        assert n_new[sensor] == pytest.approx(n_ref[sensor], rel=1e-10)
    assert len(e_new) == len(e_ref) == 5 - fusion.MEASUREMENT_ROWS[spiked]
    assert_close(x_new[:, None], x_ref[:, None], 'x')
    assert_close(S_new, S_ref, 'S')


def test_all_parts_gated_commit_the_time_update_and_foreign_rows_are_declined(kernel, settings):
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(21)
    sensors = ('encoders', 'altimeter', 'magnetometer')
    x, S = random_filter(rng, settings, angle_rad=0.2)
    S = S * 0.2
    process, q_platform = random_inputs(rng, settings)
    batch, parts = random_parts(rng, settings, x, process, q_platform, sensors)
    spike = {'encoders': np.array([0.3, -0.3]), 'altimeter': np.array([20.0]),
             'magnetometer': np.array([0.5, -0.5])}
    spiked = [dataclasses.replace(p, y=p.y + spike[p.sensor]) for p in parts]
    results = []
    for k in (None, kernel):
        ukf = pair(x, S, settings, kernel)[0 if k is None else 1]
        reference = pair(x, S, settings, None)[0].predict(tethered.f, process)
        served = kernel.served
        fused, rejected, nis = gated(ukf, tethered, process, spiked, batch)
        # every part beyond its gate: the time update alone, committed
        assert not fused and nis == {} and ukf.innovation is None
        assert dict(rejected) == {(s, 'innovation gate'): 1 for s in sensors}
        assert_close(ukf.x[:, None], reference.x[:, None], 'x')
        assert_close(ukf.S, reference.S, 'S')
        assert kernel.served - served == (k is not None)          # the gated step alone
        results.append(ukf.x.copy())
    assert_close(results[1][:, None], results[0][:, None], 'x')
    # rows that are not the parts' (one too many): declined, nothing read or committed
    ukf = pair(x, S, settings, kernel)[1]
    y = fusion.stacked_y(parts)
    declined = kernel.declined
    for ends, gates in ((np.array([2, 3, 6]), np.full(3, 1e9)),
                        (np.array([2, 3, 5]), np.full(2, 1e9))):
        assert kernel.gated_step(ukf, tethered, process, parts, y, ends, gates) is None
    assert kernel.declined == declined + 2
    assert np.array_equal(ukf.x, x) and np.array_equal(ukf.S, S)


def test_a_negative_zeroth_weight_takes_the_downdate_of_eq_18_on_both_paths(kernel, settings):
    # alpha 0.5, L = 40: Wc_0 = -0.25, so eqs. 18 and 22 are downdates after the QR
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(11)
    served = kernel.served
    for _ in range(6):
        x, S = random_filter(rng, settings)
        process, q_platform = random_inputs(rng, settings)
        u = model.StepInput(process, model.MeasurementInput(
            altimeter=True, magnetometer=True, platform_quat=q_platform))
        y = tethered.h(x, None, u) + rng.normal(0.0, 1e-3, 6)
        numpy_ukf, kernel_ukf = pair(x, S, settings, kernel, alpha=0.5)
        assert numpy_ukf.Wc[0] == pytest.approx(-0.25)
        compare_step(numpy_ukf, kernel_ukf, tethered.f, lambda p: tethered.h, u, y)
    assert kernel.served - served == 6 * 3


@pytest.mark.parametrize('platform_motion', ['known', 'unknown'])
def test_a_chained_run_on_the_shipped_bag_equals_the_numpy_path(kernel, platform_motion):
    numpy_settings = EstimatorSettings.load(overrides={'platform_motion': platform_motion,
                                                       'ukf.kernel': 'numpy'})
    ref_est, ref = run_bag(numpy_settings)
    assert ref_est.kernel is None and ref_est._ukf.kernel is None
    served, declined = kernel.served, kernel.declined
    est, new = run_bag(dataclasses.replace(numpy_settings, kernel='numba'))
    assert est.kernel is kernel and est._ukf.kernel is kernel
    # every step of the run compiled: 1500 IMU steps, each a gated step (predict, the
    # measurement's prediction, its NIS and the update in one call) or a predict alone,
    # and the output predictor's follow
    assert kernel.served - served > 2 * 1400 and kernel.declined == declined
    assert len(new) == len(ref) > 1400
    assert [e.stamp_s for e in new] == [e.stamp_s for e in ref]
    assert [e.sensors for e in new] == [e.sensors for e in ref]
    # the gates' NIS, computed in the compiled step, as the numpy path's
    nis_new = np.array([v for e in new for v in e.nis.values()])
    nis_ref = np.array([v for e in ref for v in e.nis.values()])
    assert len(nis_ref) > 1400 and np.allclose(nis_new, nis_ref, rtol=1e-9, atol=1e-12)
    served = kernel.served
    for key in ('state', 'covariance', 'pose_covariance', 'twist_covariance') + PUBLISHED:
        a = np.array([getattr(e, key) for e in new])
        b = np.array([getattr(e, key) for e in ref])
        scale = np.maximum(np.abs(b).max(axis=0), 1e-300)
        err = float((np.abs(a - b) / scale).max())
        assert err <= TOLERANCE, (key, err)
    # the published covariances of the numba run compiled (tethered_ukf.outputs_numba),
    # once an estimate; the numpy run's on the numpy path
    assert kernel.served - served == len(new) and kernel.declined == declined


def oscillator(X, V, u):
    return np.vstack((X[0] + 0.05 * X[1] + 0.01 * V[0], X[1] - 0.05 * np.sin(X[0]) + V[1]))


def first(X, N, u):
    return X[:1] + 0.1 * N[:1]


def test_another_model_runs_on_the_numpy_path_to_the_bit(kernel):
    made = []
    for k in (None, kernel):
        ukf = SquareRootUKF(np.array([0.3, -0.1]), np.diag([0.2, 0.1]), np.diag([0.1, 0.05]),
                            np.diag([0.2]))
        ukf.kernel = k
        made.append(ukf)
    declined = kernel.declined
    for y in (0.31, 0.25, None, 0.2):
        for ukf in made:
            ukf.step(oscillator, first, None if y is None else np.array([y]))
    assert kernel.declined - declined == 4 + 3 + 3      # f each step, h and update thrice
    assert np.array_equal(made[0].x, made[1].x) and np.array_equal(made[0].S, made[1].S)


def test_a_failed_compiled_result_leaves_the_numpy_paths_error(kernel, settings):
    tethered = model.TetheredHelicopterModel(settings.model)
    rng = np.random.default_rng(5)
    x, S = random_filter(rng, settings)
    process, _ = random_inputs(rng, settings)
    u = model.StepInput(process, model.MeasurementInput())
    # a tether of length 0: f divides by q3, so non-finite points
    x[2] = 0.0
    S[2] = 0.0
    declined = kernel.declined
    for ukf in pair(x, S, settings, kernel):
        with np.errstate(divide='ignore', invalid='ignore'), pytest.raises(
                ValueError, match='f returned non-finite values'):
            ukf.predict(tethered.f, u)
    assert kernel.declined == declined + 1
    # an impossible downdate (eq. 27): a cross covariance 100 times what the state's own
    # covariance allows; the compiled update sees it fail, the numpy one raises
    x, S = random_filter(rng, settings)
    for ukf in pair(x, S, settings, kernel):
        p = ukf.predict(tethered.f, u)
        mp = ukf.predict_measurement(p, tethered.h, u)
        if ukf.kernel is not None:   # the kernel's own measurement, with Pxy scaled
            mp.__dict__['Pxy'] = mp.Pxy * 100.0
        else:
            mp = dataclasses.replace(mp, Pxy=mp.Pxy * 100.0)
        declined = kernel.declined
        with pytest.raises(DowndateError, match='the downdate would make the factor lose '
                                                'positive definiteness'):
            ukf.update(mp, mp.y)
        assert kernel.declined == declined + (ukf.kernel is not None)
        assert np.array_equal(ukf.x, x)                  # nothing committed


def test_forced_numpy_never_loads_numba(monkeypatch):
    assert srukf_kernel.kernel_for('numpy') is None
    monkeypatch.setenv(srukf_kernel.ENVIRONMENT, 'numpy')
    assert srukf_kernel.kernel_for('numba') is None
    est = Estimator(EstimatorSettings.load(overrides={'ukf.kernel': 'numba'}))
    assert est.kernel is None
    assert srukf_kernel.describe(None) == 'numpy (ukf.kernel numpy)'
    monkeypatch.setenv(srukf_kernel.ENVIRONMENT, 'fast')
    with pytest.raises(ValueError, match='TETHERED_UKF_KERNEL must be one of auto, numpy, '
                                         "numba, got 'fast'"):
        srukf_kernel.kernel_for('auto')


def test_the_parameter_is_validated(tmp_path):
    path = tmp_path / 'estimator.yaml'
    path.write_text('estimator_node:\n  ros__parameters:\n    ukf: {kernel: fast}\n')
    with pytest.raises(ConfigError, match=r"'ukf.kernel' = 'fast' is not allowed; allowed: "
                                          r"str one of 'auto', 'numpy', 'numba'"):
        load_parameters(ESTIMATOR_PARAMS, path)
    assert EstimatorSettings.load().kernel == 'auto'


@pytest.mark.parametrize('mode', ['numba', 'auto'])
def test_without_numba_the_step_falls_back_to_numpy_with_one_log_line(mode):
    # a process where numba cannot be imported (as on a machine without the fast extra);
    # in the default mode too, where nothing configures logging (Python prints warnings)
    code = '\n'.join((
        'import sys', "sys.modules['numba'] = None",
        'import numpy as np',
        'from tethered_ukf import srukf_kernel',
        'from tethered_ukf.estimator import Estimator, EstimatorSettings',
        f"est = Estimator(EstimatorSettings.load(overrides={{'ukf.kernel': '{mode}'}}))",
        'k = est.kernel',
        "print(k.ready, k.failed is not None, srukf_kernel.describe(k), sep='|')",
    ))
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    ready, failed, described = done.stdout.strip().split('|')
    assert (ready, failed) == ('False', 'True')
    assert described.startswith('numpy (the numba kernel is unavailable: ModuleNotFoundError')
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and 'the numba kernel is unavailable' in lines[0], done.stderr
    assert 'runs its numpy path' in lines[0]


def test_the_kernel_reports_its_load(kernel):
    assert kernel.ready and kernel.failed is None and kernel.load_s > 0.0
    assert srukf_kernel.describe(kernel).startswith('numba kernel (loaded in ')
    assert math.isfinite(kernel.load_s)
