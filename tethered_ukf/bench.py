"""
``tethered-ukf bench``: time the filter on this machine and print the figures.

It times, with BLAS held to one thread (as the node runs it):

* one ``SquareRootUKF.step`` of the 19-state tethered model with the encoders alone
  (the paper's 100 Hz step) and with every sensor (the 10 Hz step);
* one ``Estimator.tick`` (the step plus the published quantities and their covariances);

and compares the means with the paper's task execution times (3.5 ms and 4.2 ms on
their flight computer). Speed is judged here, never in unit tests.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np
from threadpoolctl import threadpool_limits

from . import model
from . import quaternion as quat
from .estimator import Estimator, EstimatorSettings
from .samples import AltimeterSample, EncoderSample, ImuSample, MagnetometerSample
from .srukf import SquareRootUKF

PAPER_MS = {'step_100hz': 3.5, 'step_10hz': 4.2}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``bench`` options."""
    parser.add_argument('--repeats', type=int, default=2000,
                        help='timed steps per figure (default 2000)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def _stats(seconds: list[float]) -> dict[str, float]:
    ms = np.asarray(seconds) * 1e3
    return {'mean_ms': float(ms.mean()), 'median_ms': float(np.median(ms)),
            'p99_ms': float(np.percentile(ms, 99)), 'max_ms': float(ms.max())}


def _hover_inputs(settings: EstimatorSettings) -> tuple[np.ndarray, model.StepInput,
                                                        model.StepInput, np.ndarray]:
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


def measure(repeats: int = 2000) -> dict[str, dict[str, float]]:
    """Time the steps; return ``{name: {mean_ms, median_ms, p99_ms, max_ms}}``."""
    settings = EstimatorSettings.load()
    m = model.TetheredHelicopterModel(settings.model)
    x0, enc, full, y_full = _hover_inputs(settings)
    ukf = SquareRootUKF(x0, np.diag(settings.initial_std), np.diag(settings.process_noise_std),
                        np.diag(settings.measurement_noise_std), settings.alpha,
                        settings.beta, settings.kappa)
    results = {}
    for name, u, y in (('step_100hz', enc, y_full[:2]), ('step_10hz', full, y_full)):
        times = []
        for _ in range(repeats + 50):
            start = time.perf_counter()
            ukf.step(m.f, m.h, y, u)
            times.append(time.perf_counter() - start)
        results[name] = _stats(times[50:])

    est = Estimator(settings)
    q = x0[model.Q]
    field = quat.rotate_inverse(q, settings.model.earth_field_enu_T)
    times = []
    for k in range(repeats + 50):
        t = 1000.0 + 0.01 * k
        est.add(ImuSample(t, enc.process.accel_m_s2, enc.process.gyro_rad_s))
        est.add(EncoderSample(t, x0[0], x0[1]))
        if k % 10 == 0:
            est.add(MagnetometerSample(t, field))
            est.add(AltimeterSample(t, y_full[2]))
        start = time.perf_counter()
        est.tick()
        times.append(time.perf_counter() - start)
    results['estimator_tick'] = _stats(times[50:])
    return results


def run(args: argparse.Namespace) -> int:
    """Print the timing figures."""
    with threadpool_limits(limits=1):
        results = measure(args.repeats)
    if args.json:
        print(json.dumps({'results': results, 'paper_ms': PAPER_MS}, indent=2))
        return 0
    L = model.NX + model.NV + model.NN
    print(f'SR-UKF, {model.NX} states, L = {L}, {2 * L + 1} sigma points, 1 BLAS thread, '
          f'{args.repeats} steps each')
    print(f'{"":24}{"mean":>9}{"median":>9}{"p99":>9}{"max":>9}   paper (mean)')
    for name, label in (('step_100hz', 'ukf.step, encoders'),
                        ('step_10hz', 'ukf.step, all sensors'),
                        ('estimator_tick', 'Estimator.tick')):
        r = results[name]
        paper = PAPER_MS.get(name)
        ratio = f'{paper:.1f} ms (ours {paper / r["mean_ms"]:.1f}x faster)' if paper else ''
        print(f'{label:24}' + ''.join(f'{r[k]:8.3f} ' for k in
                                      ('mean_ms', 'median_ms', 'p99_ms', 'max_ms'))
              + f'  {ratio}')
    print('times in ms')
    return 0 if all(math.isfinite(r['mean_ms']) for r in results.values()) else 1
