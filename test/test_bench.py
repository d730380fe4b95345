"""``tethered-ukf bench`` runs and reports every figure (speed is judged there, not here)."""

import json
import os
import subprocess
import sys

import pytest

KEYS = ('tick_enc_us', 'tick_full_us', 'step_enc_us', 'step_full_us', 'filterpy_step_us',
        'ratio_vs_filterpy', 'ratio_vs_paper_100hz', 'ratio_vs_paper_10hz',
        'replay_realtime_factor', 'montecarlo_20_s')


def bench(*words, hide_filterpy=False):
    # filterpy hidden as a missing package is: its import raises ImportError
    code = ('import sys; ' + ("sys.modules['filterpy'] = None; " if hide_filterpy else '')
            + 'from tethered_ukf.cli import main; sys.exit(main(sys.argv[1:]))')
    done = subprocess.run([sys.executable, '-c', code, 'bench', *words], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_bench_reports_every_figure():
    report = json.loads(bench('--repeats', '30', '--filterpy-repeats', '5', '--json'))
    assert report['paper_ms'] == {'step_100hz': 3.5, 'step_10hz': 4.2}
    assert set(KEYS) <= set(report)
    for figures in report['results'].values():
        assert 0.0 < figures['median_ms'] <= figures['p99_ms'] <= figures['max_ms']
    for key in ('tick_enc_us', 'tick_full_us', 'step_enc_us', 'step_full_us',
                'tick_published_enc_us', 'tick_published_full_us'):
        assert 0.0 < report[key]['median'] <= report[key]['p99']
    # the figures are the results' in another unit
    assert report['tick_enc_us']['median'] == pytest.approx(
        report['results']['tick_100hz']['median_ms'] * 1e3)
    assert report['ratio_vs_paper_10hz'] == pytest.approx(
        4.2 / report['results']['tick_10hz']['median_ms'])
    # the shipped bag: 50 s of data replayed, one estimate per IMU sample
    assert report['replay']['data_s'] == pytest.approx(50.0, abs=0.1)
    assert report['replay']['estimates'] > 4900
    assert report['replay_realtime_factor'] > 0.0
    assert report['montecarlo_20_s'] is None           # only with --montecarlo
    # both step paths in one run; the step figures are those of the path the estimator takes
    kernel = report['kernel']
    assert kernel['step_enc_us']['numpy']['median'] > 0.0
    try:
        import numba  # noqa: F401
    except ImportError:
        assert kernel['path'] == 'numpy' and kernel['step_enc_us']['numba'] is None
    else:
        assert kernel['path'] == 'numba' and kernel['load_s'] > 0.0
        assert kernel['described'].startswith('numba kernel (loaded in')
    path = kernel['path']
    for kind in ('enc', 'full'):
        assert kernel[f'step_{kind}_us'][path] == report[f'step_{kind}_us']
    assert report['ratio_vs_filterpy'] in (None, kernel['ratio_vs_filterpy'][path])
    try:
        import filterpy  # noqa: F401
    except ImportError:
        assert report['filterpy_step_us'] is None and 'not installed' in report['filterpy']
    else:
        assert report['filterpy_step_us']['median'] > 0.0 and report['ratio_vs_filterpy'] > 0


def test_bench_forced_to_numpy_times_the_numpy_path_alone():
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'bench', '--repeats', '20',
                           '--no-replay', '--json'], capture_output=True, text=True,
                          timeout=600, env={**os.environ, 'TETHERED_UKF_KERNEL': 'numpy'})
    assert done.returncode == 0, done.stderr
    kernel = json.loads(done.stdout)['kernel']
    assert kernel['path'] == 'numpy' and kernel['described'] == 'numpy (ukf.kernel numpy)'
    assert kernel['step_enc_us']['numba'] is None and kernel['load_s'] is None
    assert kernel['step_full_us']['numpy']['median'] > 0.0


def test_bench_says_when_filterpy_is_missing():
    text = bench('--repeats', '20', '--no-replay', hide_filterpy=True)
    assert 'filterpy is not installed: no comparison' in text
    assert 'Estimator.tick, all sensors' in text
    report = json.loads(bench('--repeats', '20', '--no-replay', '--json', hide_filterpy=True))
    assert report['filterpy_step_us'] is None and report['ratio_vs_filterpy'] is None
    assert report['replay_realtime_factor'] is None
