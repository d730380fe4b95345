"""
``tethered-ukf bench``: time the filter on this machine and print the figures.

It times, with BLAS held to one thread (as the node runs it), on the same model and inputs:

* one ``SquareRootUKF.step`` of the 19-state tethered model with the encoders alone
  (the paper's 100 Hz step) and with every sensor (the 10 Hz step), on the numpy path and
  with the compiled kernel (:mod:`tethered_ukf.srukf_kernel`, when numba is importable
  and ``ukf.kernel`` / ``TETHERED_UKF_KERNEL`` is not ``numpy``); the ``step_*`` figures
  and the ratios are those of the path the estimator takes, the ``kernel`` entry has both;
* one ``Estimator.tick`` (the step plus the output predictor, the integrity monitor and
  the estimate, whose published covariances are computed when first read), separately
  for the ticks that fused the encoders alone and those that fused every sensor; and the
  tick with the CDR bytes of its published messages (what the node pays per IMU sample:
  the unscented transform of the pose and twist covariances is in it);
* the same model stepped by filterpy 2.0's ``UnscentedKalmanFilter`` (a Python peer, a
  benchmark-only dependency: ``pip install filterpy==2.0.0``, in the ``test`` extra);
* the offline replay of the shipped bag, decoding and writing included (real-time factor);
* with ``--montecarlo``, the wall time of ``tethered-ukf evaluate --seeds 20``;

and compares them with the paper's task execution times (3.5 ms and 4.2 ms on their
flight computer). Speed is judged here, never in unit tests.

filterpy has no augmented form: its ``UnscentedKalmanFilter`` with
``MerweScaledSigmaPoints`` (the estimator's alpha, beta, kappa) propagates the 2 nx + 1 = 39
points of the 19 states through the same ``f`` and ``h`` (noise-free, one point per call,
as filterpy calls them) and adds the noise as covariances: the process noise as the
unscented transform of the estimator's ``Sv`` through ``f`` at the start state, the
measurement noise as the estimator's ``Sn`` rows (the magnetometer's divided by ``|B0|``,
its effect on the unit vector).
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time
from typing import Any

# Only the standard library at import time: ``tethered-ukf --help`` imports every command
# module, and numpy and the estimator cost a second (they are imported in measure()).

PAPER_MS = {'step_100hz': 3.5, 'step_10hz': 4.2}
#: The shipped 50 s bag of experiment 1 (a source checkout's ``bags/``).
SHIPPED_BAG = Path(__file__).resolve().parents[1] / 'bags' / 'experiment1_seed1'
MONTECARLO_SEEDS = 20
FILTERPY_MISSING = ('filterpy is not installed: no comparison (pip install filterpy==2.0.0, '
                    "or the package's test extra)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``bench`` options."""
    parser.add_argument('--repeats', type=int, default=2000,
                        help='timed steps per figure (default 2000)')
    parser.add_argument('--filterpy-repeats', type=int, default=None, metavar='N',
                        help='timed filterpy steps per figure (default: repeats / 10, '
                             'at least 20; it is slow)')
    parser.add_argument('--bag', type=Path, default=SHIPPED_BAG,
                        help='bag for the replay figure (default: bags/experiment1_seed1)')
    parser.add_argument('--no-replay', action='store_true', help='skip the replay figure')
    parser.add_argument('--montecarlo', action='store_true',
                        help=f'also time tethered-ukf evaluate --seeds {MONTECARLO_SEEDS} '
                             '(minutes)')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                        help='processes of the Monte Carlo (default: the number of cores)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def _stats(seconds: list[float]) -> dict[str, float]:
    import numpy as np

    ms = np.asarray(seconds) * 1e3
    return {'mean_ms': float(ms.mean()), 'median_ms': float(np.median(ms)),
            'p99_ms': float(np.percentile(ms, 99)), 'max_ms': float(ms.max()),
            'count': int(ms.size)}


def _hover_inputs(settings: Any) -> tuple[Any, Any, Any, Any]:
    import numpy as np

    from . import model
    from . import quaternion as quat

    prm = settings.model
    q = quat.quaternion_from_euler(0.02, -0.03, 0.3)
    accel = quat.rotate_inverse(q, np.array([0.0, 0.0, prm.gravity_m_s2]))
    process = model.ProcessInput(accel, np.array([0.01, -0.02, 0.005]),
                                 np.array([0.01, -0.02, 0.004]), 0.01)
    x = np.zeros(model.NX)
    x[model.P] = [0.05, -0.04, 10.0]
    x[model.Q] = q
    enc = model.StepInput(process, model.MeasurementInput())
    full = model.StepInput(process, model.MeasurementInput(altimeter=True, magnetometer=True))
    mag = quat.rotate_inverse(q, prm.earth_field_enu_T)
    altitude = float(model.altimeter_range(x[model.P], q, quat.IDENTITY, prm))
    y_full = np.concatenate((x[:2], [altitude], mag / np.linalg.norm(mag)))
    return x, enc, full, y_full


def _time_steps(step: Any, cases: list[tuple[str, Any, Any]], repeats: int,
                warmup: int = 20) -> dict[str, dict[str, float]]:
    """Time ``step(u, y)`` per case, the cases interleaved (a 100 Hz, 10 Hz rhythm)."""
    times: dict[str, list[float]] = {name: [] for name, _, _ in cases}
    for k in range(repeats + warmup):
        for name, u, y in cases:
            start = time.perf_counter()
            step(u, y)
            elapsed = time.perf_counter() - start
            if k >= warmup:
                times[name].append(elapsed)
    return {name: _stats(t) for name, t in times.items()}


def _filterpy_figures(settings: Any, repeats: int) -> dict[str, dict[str, float]] | None:
    """Time filterpy's UKF on the same model and inputs, or None when it is missing."""
    try:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
    except ImportError:
        return None
    import numpy as np

    from . import model

    m = model.TetheredHelicopterModel(settings.model)
    x0, enc, full, y_full = _hover_inputs(settings)
    nx = model.NX
    # the process noise as an additive covariance: the unscented transform of Sv through
    # f at the start state (filterpy has no augmented form)
    Sv = np.diag(settings.process_noise_std)
    gamma = math.sqrt(model.NV)
    V = np.hstack((np.zeros((model.NV, 1)), gamma * Sv, -gamma * Sv))
    X = m.f(np.repeat(x0[:, None], V.shape[1], axis=1), V, enc)
    dX = X[:, 1:] - X[:, :1]
    Q = dX @ dX.T / (2 * model.NV) + 1e-18 * np.eye(nx)
    std = np.asarray(settings.measurement_noise_std, dtype=float)
    field = float(np.linalg.norm(settings.model.earth_field_enu_T))
    R_full = np.diag(np.concatenate((std[:3], std[3:] / field)) ** 2)
    R_enc = R_full[:2, :2].copy()

    def fx(x: np.ndarray, dt: float, u: Any) -> np.ndarray:
        return m.f(x, None, u)

    def hx(x: np.ndarray, u: Any) -> np.ndarray:
        return m.h(x, None, u)

    points = MerweScaledSigmaPoints(nx, alpha=settings.alpha, beta=settings.beta,
                                    kappa=settings.kappa)
    ukf = UnscentedKalmanFilter(dim_x=nx, dim_z=6, dt=enc.process.dt_s, hx=hx, fx=fx,
                                points=points)
    ukf.x = x0.copy()
    ukf.P = np.diag(settings.initial_std ** 2)
    ukf.Q = Q

    def step(u: Any, y: np.ndarray) -> None:
        ukf.predict(u=u)
        ukf.update(y, R=R_enc if y.shape[0] == 2 else R_full, u=u)

    return _time_steps(step, [('filterpy_100hz', enc, y_full[:2]),
                              ('filterpy_10hz', full, y_full)], repeats, warmup=5)


def _tick_figures(settings: Any, repeats: int) -> dict[str, dict[str, float]]:
    """Time Estimator.tick at 100 Hz with a magnetometer and altimeter sample each 10th."""
    from . import model
    from . import quaternion as quat
    from .estimator import Estimator
    from .samples import AltimeterSample, EncoderSample, ImuSample, MagnetometerSample

    from .conversions import estimate_cdr

    x0, enc, _, y_full = _hover_inputs(settings)
    est = Estimator(settings)
    field = quat.rotate_inverse(x0[model.Q], settings.model.earth_field_enu_T)
    every, enc_only, full = [], [], []
    # the tick and the bytes of its published messages, what the node pays per IMU sample
    # (the published covariances are computed when first read: estimate_cdr reads them)
    published: dict[bool, list[float]] = {False: [], True: []}
    warmup = 100
    for k in range(10 * ((repeats + warmup) // 9 + 1)):
        t = 1000.0 + 0.01 * k
        est.add(ImuSample(t, enc.process.accel_m_s2, enc.process.gyro_rad_s))
        est.add(EncoderSample(t, x0[0], x0[1]))
        if k % 10 == 0:
            est.add(MagnetometerSample(t, field))
            est.add(AltimeterSample(t, y_full[2]))
        start = time.perf_counter()
        e = est.tick()
        elapsed = time.perf_counter() - start
        if k < warmup or e is None:
            continue
        estimate_cdr(e)
        total = time.perf_counter() - start
        every.append(elapsed)
        # the sensors the filter fused in this tick (the horizon lags the newest sample)
        fused_all = 'magnetometer' in e.sensors
        (full if fused_all else enc_only).append(elapsed)
        published[fused_all].append(total)
        if len(enc_only) >= repeats and len(full) >= max(repeats // 9, 1):
            break
    return {'estimator_tick': _stats(every), 'tick_100hz': _stats(enc_only),
            'tick_10hz': _stats(full), 'tick_published_100hz': _stats(published[False]),
            'tick_published_10hz': _stats(published[True])}


def measure(repeats: int = 2000, filterpy_repeats: int | None = None
            ) -> dict[str, dict[str, float]]:
    """Time the steps and ticks; return ``{name: {mean_ms, median_ms, p99_ms, max_ms}}``."""
    import numpy as np

    from . import model
    from . import srukf_kernel
    from .estimator import EstimatorSettings
    from .srukf import SquareRootUKF

    settings = EstimatorSettings.load()
    m = model.TetheredHelicopterModel(settings.model)
    x0, enc, full, y_full = _hover_inputs(settings)
    kernel = srukf_kernel.kernel_for(settings.kernel)
    paths = {'numpy': None}
    if kernel is not None and kernel.wait():
        paths['numba'] = kernel
    results = {}
    for path, k in paths.items():
        ukf = SquareRootUKF(x0, np.diag(settings.initial_std),
                            np.diag(settings.process_noise_std),
                            np.diag(settings.measurement_noise_std), settings.alpha,
                            settings.beta, settings.kappa)
        ukf.kernel = k
        results.update(_time_steps(lambda u, y: ukf.step(m.f, m.h, y, u),
                                   [(f'step_100hz_{path}', enc, y_full[:2]),
                                    (f'step_10hz_{path}', full, y_full)], repeats, warmup=50))
    # the figures of the path the estimator takes
    chosen = 'numba' if 'numba' in paths else 'numpy'
    results['step_100hz'] = results[f'step_100hz_{chosen}']
    results['step_10hz'] = results[f'step_10hz_{chosen}']
    results.update(_tick_figures(settings, repeats))
    peer = _filterpy_figures(settings, filterpy_repeats or max(repeats // 10, 20))
    if peer is not None:
        results.update(peer)
    return results


def replay_figures(path: Path) -> dict[str, float]:
    """
    Replay ``path`` writing its estimates; return the data and wall seconds.

    The data's seconds are the bag's span (its first to its last message), the time the
    replay stands in for, not the estimates' (which start after the start's window).
    """
    from . import bag
    from .estimator import EstimatorSettings
    from .replay import replay

    settings = EstimatorSettings.load()
    with bag.BagReader(path) as reader:
        data_s = (reader.end_ns - reader.start_ns) * 1e-9
    with tempfile.TemporaryDirectory(prefix='tethered-ukf-bench-') as tmp:
        start = time.perf_counter()
        result = replay(path, settings, out=Path(tmp) / 'estimates')
        wall = time.perf_counter() - start
    return {'data_s': data_s, 'wall_s': wall, 'estimates': result.count,
            'realtime_factor': data_s / wall}


def montecarlo_seconds(jobs: int) -> float:
    """Return the wall time of ``tethered-ukf evaluate --seeds 20`` in a new process, s."""
    env = dict(os.environ, OMP_NUM_THREADS='1', OPENBLAS_NUM_THREADS='1',
               MKL_NUM_THREADS='1')
    start = time.perf_counter()
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'evaluate', '--seeds',
                           str(MONTECARLO_SEEDS), '--jobs', str(jobs), '--json'],
                          capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        from .cli import CommandError
        raise CommandError(f'the Monte Carlo (evaluate) failed: {done.stderr.strip()[-300:]}')
    return wall


def _us(figures: dict[str, float] | None) -> dict[str, float] | None:
    if figures is None:
        return None
    return {'median': figures['median_ms'] * 1e3, 'p99': figures['p99_ms'] * 1e3}


def _ratio(a: dict[str, float] | None, b: dict[str, float] | None) -> float | None:
    return a['median_ms'] / b['median_ms'] if a is not None and b is not None else None


def kernel_figures(results: dict[str, dict[str, float]]) -> dict[str, Any]:
    """Return which step path the estimator takes and both paths' step figures, µs."""
    from . import srukf_kernel
    from .estimator import EstimatorSettings

    kernel = srukf_kernel.kernel_for(EstimatorSettings.load().kernel)
    fp100, fp10 = results.get('filterpy_100hz'), results.get('filterpy_10hz')
    return {
        'path': 'numba' if kernel is not None and kernel.ready else 'numpy',
        'described': srukf_kernel.describe(kernel),
        'load_s': None if kernel is None else kernel.load_s,
        **{f'step_{kind}_us': {path: _us(results.get(f'step_{rate}_{path}'))
                               for path in ('numpy', 'numba')}
           for kind, rate in (('enc', '100hz'), ('full', '10hz'))},
        'ratio_vs_filterpy': {path: _ratio(fp100, results.get(f'step_100hz_{path}'))
                              for path in ('numpy', 'numba')},
        'ratio_vs_filterpy_10hz': {path: _ratio(fp10, results.get(f'step_10hz_{path}'))
                                   for path in ('numpy', 'numba')},
    }


def summary(results: dict[str, dict[str, float]], replay_s: dict[str, float] | None,
            montecarlo_s: float | None) -> dict[str, Any]:
    """Return the issue's figures: µs medians and p99, the ratios, replay and Monte Carlo."""
    fp100, fp10 = results.get('filterpy_100hz'), results.get('filterpy_10hz')
    return {
        'kernel': kernel_figures(results),
        'step_enc_us': _us(results['step_100hz']), 'step_full_us': _us(results['step_10hz']),
        'tick_enc_us': _us(results['tick_100hz']), 'tick_full_us': _us(results['tick_10hz']),
        'tick_published_enc_us': _us(results.get('tick_published_100hz')),
        'tick_published_full_us': _us(results.get('tick_published_10hz')),
        'filterpy_step_us': _us(fp100), 'filterpy_step_full_us': _us(fp10),
        # the same work: one filter step of the same model, ours against filterpy's
        'ratio_vs_filterpy': _ratio(fp100, results['step_100hz']),
        'ratio_vs_filterpy_10hz': _ratio(fp10, results['step_10hz']),
        # the paper's figure is its whole estimation task: our tick
        'ratio_vs_paper_100hz': PAPER_MS['step_100hz'] / results['tick_100hz']['median_ms'],
        'ratio_vs_paper_10hz': PAPER_MS['step_10hz'] / results['tick_10hz']['median_ms'],
        'replay_realtime_factor': replay_s['realtime_factor'] if replay_s else None,
        'montecarlo_20_s': montecarlo_s,
        'filterpy': 'filterpy 2.0 UnscentedKalmanFilter' if fp100 else FILTERPY_MISSING,
    }


def run(args: argparse.Namespace) -> int:
    """Print the timing figures."""
    from threadpoolctl import threadpool_limits

    from .cli import CommandError

    if args.repeats < 1:
        raise CommandError(f'--repeats must be at least 1, got {args.repeats}')
    if not args.no_replay and not args.bag.exists():
        raise CommandError(f'no bag at {args.bag} for the replay figure (--bag PATH, or '
                           '--no-replay)')
    # threadpoolctl limits the BLAS libraries loaded when it is entered: numpy's and scipy's
    # OpenBLAS must be loaded first, or they run a thread per core (on a busy 2-core
    # machine a step then waits 10-50 ms for a descheduled BLAS thread)
    import numpy  # noqa: F401
    import scipy.linalg  # noqa: F401
    with threadpool_limits(limits=1):
        results = measure(args.repeats, args.filterpy_repeats)
        replay_s = None if args.no_replay else replay_figures(args.bag)
    montecarlo_s = montecarlo_seconds(args.jobs) if args.montecarlo else None
    figures = summary(results, replay_s, montecarlo_s)
    if args.json:
        print(json.dumps({**figures, 'results': results, 'replay': replay_s,
                          'paper_ms': PAPER_MS}, indent=2))
        return 0
    from . import model

    L = model.NX + model.NV + model.NN
    print(f'SR-UKF, {model.NX} states, L = {L}, {2 * L + 1} sigma points, 1 BLAS thread, '
          f'{args.repeats} steps each')
    print(f'SR-UKF step: {figures["kernel"]["described"]}')
    print(f'{"":34}{"mean":>9}{"median":>9}{"p99":>9}{"max":>9}')
    rows = (('step_100hz_numba', 'ukf.step, kernel, encoders'),
            ('step_10hz_numba', 'ukf.step, kernel, all sensors'),
            ('step_100hz_numpy', 'ukf.step, numpy, encoders'),
            ('step_10hz_numpy', 'ukf.step, numpy, all sensors'),
            ('tick_100hz', 'Estimator.tick, encoders'),
            ('tick_10hz', 'Estimator.tick, all sensors'),
            ('tick_published_100hz', 'tick + its messages, encoders'),
            ('tick_published_10hz', 'tick + its messages, all sensors'),
            ('filterpy_100hz', 'filterpy UKF, encoders'),
            ('filterpy_10hz', 'filterpy UKF, all sensors'))
    for name, label in rows:
        r = results.get(name)
        if r is not None:
            print(f'{label:34}' + ''.join(f'{r[k]:8.3f} ' for k in
                                          ('mean_ms', 'median_ms', 'p99_ms', 'max_ms')))
    print('times in ms')
    if figures['ratio_vs_filterpy'] is not None:
        kernel = figures['kernel']
        ratios = kernel['ratio_vs_filterpy'], kernel['ratio_vs_filterpy_10hz']
        for path in ('numba', 'numpy'):
            if ratios[0][path] is not None:
                print(f'filterpy / ours (median step, {path}): {ratios[0][path]:.1f}x (100 Hz), '
                      f'{ratios[1][path]:.1f}x (10 Hz)')
    else:
        print(FILTERPY_MISSING)
    print(f'paper / ours (median tick; paper 3.5 and 4.2 ms on its flight computer): '
          f'{figures["ratio_vs_paper_100hz"]:.1f}x (100 Hz), '
          f'{figures["ratio_vs_paper_10hz"]:.1f}x (10 Hz)')
    if replay_s is not None:
        print(f'replay of {args.bag} ({replay_s["data_s"]:.0f} s of data, estimates written): '
              f'{replay_s["wall_s"]:.2f} s, {replay_s["realtime_factor"]:.0f}x real time')
    if montecarlo_s is not None:
        print(f'Monte Carlo, evaluate --seeds {MONTECARLO_SEEDS} --jobs {args.jobs}: '
              f'{montecarlo_s:.1f} s')
    return 0 if all(math.isfinite(r['mean_ms']) for r in results.values()) else 1
