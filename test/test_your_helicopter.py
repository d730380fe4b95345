"""The worked example of docs/your_helicopter.md: someone else's helicopter, by the guide."""

from pathlib import Path

import pytest
from tethered_ukf.cli import main as cli_main
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.evaluation import PAPER_TABLE_II, RMS_KEYS
from tethered_ukf.replay import replay
from tethered_ukf.report import score

ROOT = Path(__file__).resolve().parent.parent
GUIDE = ROOT / 'docs' / 'your_helicopter.md'
CONFIG = ROOT / 'config' / 'example_helicopter.yaml'


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    """Return the example's flight, shortened to 30 s (the three platform moves)."""
    out = tmp_path_factory.mktemp('yours') / 'example_helicopter'
    sim = ROOT / 'config' / 'example_helicopter_sim.yaml'
    assert cli_main(['simulate', '--config', str(sim), '--scenario', 'experiment1', '--seed',
                     '7', '--duration', '30', '--out', str(out), '--quiet']) == 0
    return out


def test_the_guide_names_its_files_and_commands():
    text = GUIDE.read_text()
    for name in ('config/example_helicopter_sim.yaml', 'config/example_helicopter.yaml',
                 'test/test_your_helicopter.py', '--seed 7'):
        assert name in text


def test_the_defaults_refuse_the_renamed_topics(flight, capsys):
    assert cli_main(['replay', str(flight), '--no-out']) == 2
    assert "has no topic '/imu/data'" in capsys.readouterr().err


def test_the_guide_s_configuration_reaches_the_paper_s_accuracy(flight):
    settings = EstimatorSettings.load(CONFIG, {'platform_motion': 'known'})
    summary = score(replay(flight, settings))
    # Normal accuracy: within half again the paper's known-mode Table II (30 s: 0.031,
    # 0.057, 0.017, 0.138, 0.237, 0.858; the yaw is noisier at Trondheim's weak horizontal
    # field, 13 uT against Seville's 27 uT).
    for key in RMS_KEYS:
        assert summary['rms'][key] < 1.5 * PAPER_TABLE_II['known'][key], key
    assert summary['health']['reasons'] == {'initialising': 295}
    assert 0.1 < summary['nis']['magnetometer']['mean'] < 2.0


def test_seville_s_field_at_trondheim_is_an_error_the_diagnostics_name(flight):
    # the wmm section left out: the defaults, the paper's Seville in 2012
    overrides = {'platform_motion': 'known', 'wmm.model': 'WMM2010',
                 'wmm.latitude_deg': 37.41, 'wmm.longitude_deg': -5.99, 'wmm.altitude_m': 0.0,
                 'wmm.decimal_year': 2012.5}
    summary = score(replay(flight, EstimatorSettings.load(CONFIG, overrides)))
    # the yaw pays (5.3 deg); the roll no longer (0.25 deg, above 1 deg while the filter
    # started with a 5 deg tilt sigma that the wrong field's inclination then pulled)
    assert summary['rms']['yaw_deg'] > 3.0
    assert summary['health']['error'] > 0.05
    # its tilt known to the accelerometer's noise, the filter gates every magnetometer
    # sample (before: fused with a mean NIS above 4) and says so
    assert 'magnetometer' not in summary['nis']
    # (on 2985 of the 2994 estimates of the 30 s)
    assert summary['health']['reasons']['magnetometer: # rejected by the innovation gate'] \
        > 2500


@pytest.mark.slow
def test_the_frd_imu_left_unconfigured_never_initialises(flight, capsys):
    # the mounting line left out: gravity reads upside down, no attitude fits it
    result = replay(flight, EstimatorSettings.load(CONFIG, {
        'platform_motion': 'known', 'mounting.imu_rpy_deg': [0.0, 0.0, 0.0]}))
    assert result.count == 0
    assert cli_main(['replay', str(flight), '--config', str(CONFIG), '--no-out', '--set',
                     'mounting.imu_rpy_deg=[0, 0, 0]']) == 2
    assert 'the estimator never started' in capsys.readouterr().err
