"""``replay --plots`` on a bag without truth: the estimates, the NIS and the health figures."""

import math
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from tethered_ukf.cli import main as cli_main
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.evaluation import EstimateSeries
from tethered_ukf.plots import _running_mean, EXPERIMENT1_MARKERS, scenario_markers
from tethered_ukf.replay import replay
from tethered_ukf.sim.parameters import load_scenario_parameters

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope='module')
def untruthful(tmp_path_factory):
    """Return a 10 s experiment 1 without its truth: the estimator's inputs alone."""
    tmp = tmp_path_factory.mktemp('plots')
    scenario = tmp / 'short.yaml'
    text = (ROOT / 'config' / 'experiment1.yaml').read_text()
    scenario.write_text(text.replace('duration_s: 50.0', 'duration_s: 10.0'))
    assert cli_main(['simulate', '--scenario', str(scenario), '--seed', '3', '--out',
                     str(tmp / 'sim')]) == 0
    settings = EstimatorSettings.load(overrides={'platform_motion': 'known'})
    replay(tmp / 'sim', settings, out=tmp / 'inputs', copy_inputs=True)
    return tmp / 'inputs'


def test_a_bag_without_truth_gets_estimates_nis_and_timing(untruthful, tmp_path, capsys):
    figures = tmp_path / 'figures'
    assert cli_main(['replay', str(untruthful), '--no-out', '--plots', str(figures)]) == 0
    printed = capsys.readouterr().out
    names = sorted(p.name for p in figures.iterdir())
    # No truth, so no error figures (3 and 4); everything else is drawn.
    assert names == ['fig7_tet.png', 'replay_estimates.png', 'replay_nis.png']
    for name in names:
        assert f'figure: {figures / name}' in printed
    height, width, _ = matplotlib.image.imread(figures / 'replay_estimates.png').shape
    assert (width, height) == (1430, 1210)


def test_streamed_euler_sigmas_settle_and_match_the_covariances(untruthful):
    settings = EstimatorSettings.load(overrides={'platform_motion': 'known'})
    result = replay(untruthful, settings, keep_estimates=True)
    full = EstimateSeries.from_estimates(result.estimates)
    sigma_deg = np.degrees(result.series.euler_std_rad)
    np.testing.assert_allclose(sigma_deg, np.degrees(full.euler_std_rad), rtol=1e-12)
    # the start's sigmas are the initialisation map's: the tilt from gravity as good as
    # the accelerometer bias and the vehicle's allowed acceleration let it be (this start
    # is at rest: initial.accel_bias_m_s2 0.1 and initial.rest_acceleration_m_s2 0.01 over
    # g, 0.59 deg; 1.30 with the in-flight 0.2), the yaw from the magnetometer through that
    # tilt and its bias; a fraction of them at 10 s.
    assert result.counts['starts_at_rest'] == 1
    assert sigma_deg[0][:2] == pytest.approx([np.degrees(math.hypot(0.1, 0.01) / 9.81)] * 2,
                                             rel=0.15)
    assert 1.0 < sigma_deg[0][2] < 5.0
    assert np.all(sigma_deg[-1] < 1.0) and np.all(sigma_deg[-1] > 0.01)


def test_running_mean_is_the_mean_over_the_window():
    t = np.arange(10) * 0.5
    values = np.arange(10.0)
    # the window (t - 1, t]: the sample itself and the one before it
    np.testing.assert_allclose(_running_mean(t, values, 1.0),
                               [0.0] + [k - 0.5 for k in range(1, 10)])


def test_experiment1_markers_say_what_the_platform_does():
    assert scenario_markers(load_scenario_parameters('experiment1')) == EXPERIMENT1_MARKERS
    assert all(math.isfinite(t) for t, _ in EXPERIMENT1_MARKERS)
