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
from tethered_ukf.estimator import EstimatorSettings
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
    return [replay(simulated(tmp, 'experiment1', seed, 'hard_vibration.yaml'), settings)
            for seed in SEEDS]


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


def test_a_calm_start_does_not_report_a_scatter(tmp_path):
    settings = EstimatorSettings.load(None, {'platform_motion': 'known'})
    r = replay(simulated(tmp_path, 'experiment1', 1, seconds=2.0), settings)
    assert r.counts.get('start_accel_scatter_high', 0) == 0
    assert not [e for e in r.events if 'scattered' in e.message]
    # a calm start's tilt: well within its sigma (the bias and the allowed acceleration)
    values = first_second_nees(r)
    assert values.mean() < 42.3
    assert math.isfinite(values.mean())
