"""``use_mag`` and ``use_altimeter``: a switched-off sensor is not fused, missed or needed."""

import math
from pathlib import Path

import numpy as np
import pytest
from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.cli import main as cli_main
from tethered_ukf.estimator import Estimator, EstimatorSettings
from tethered_ukf.initialisation import start_attitude
from tethered_ukf.replay import replay
from tethered_ukf.report import score
from tethered_ukf.samples import MagnetometerSample

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / 'bags' / 'experiment1_seed1'


def _copy_without(source: Path, out: Path, dropped: str) -> Path:
    """Copy a bag, truth included, without one topic."""
    with bag.BagReader(source) as reader:
        kept = {t: m for t, m in reader.topics.items() if t != dropped}
        with bag.BagWriter(out, list(kept.items())) as writer:
            for topic, log_ns, _, raw in reader.raw_messages(kept):
                writer.write(topic, log_ns, raw)
    return out


@pytest.fixture(scope='module')
def no_altimeter(tmp_path_factory):
    return _copy_without(SHIPPED, tmp_path_factory.mktemp('switch') / 'no_alt', '/altimeter')


def test_the_switches_are_parameters_of_the_shipped_file():
    assert EstimatorSettings.load(ROOT / 'config' / 'estimator.yaml').switched_off == set()
    off = EstimatorSettings.load(ROOT / 'config' / 'estimator_no_mag.yaml')
    assert off.switched_off == {'magnetometer'} and off.initial_yaw_rad == 0.0
    off = EstimatorSettings.load(ROOT / 'config' / 'estimator_no_altimeter.yaml')
    assert off.switched_off == {'altimeter'} and off.initial_tether_length_m == 10.0


def test_a_bag_without_the_altimeter_replays_when_it_is_switched_off(no_altimeter, capsys):
    assert cli_main(['replay', str(no_altimeter), '--no-out']) == 2
    assert "no topic '/altimeter'" in capsys.readouterr().err
    settings = EstimatorSettings.load(ROOT / 'config' / 'estimator_no_altimeter.yaml',
                                      {'platform_motion': 'known'})
    result = replay(no_altimeter, settings)
    summary = score(result)
    assert set(summary['nis']) == {'encoders', 'magnetometer'}
    # nothing complains of the missing sensor: WARN only while initialising (3 s of 50)
    assert summary['health']['reasons'] == {'initialising': 295}
    assert summary['rejected'] == {} and summary['resets'] == 0
    rms = summary['rms']
    # q3 now rests on the dynamics alone: 0.87 m RMS instead of 0.014 m; the rest barely moves
    assert 0.3 < rms['q3_m'] < 1.5
    assert rms['q1_deg'] < 0.05 and rms['yaw_deg'] < 0.4


def test_a_switched_off_magnetometer_is_ignored_uncounted():
    est = Estimator(EstimatorSettings.load(overrides={'use_mag': False}))
    sample = MagnetometerSample(1.0, np.array([2e-5, 0.0, -4e-5]))
    assert est.add(sample) is False
    assert est.counts['magnetometer_switched_off'] == 1
    assert not est.rejected and est.latest_stamp('magnetometer') is None
    assert 'magnetometer' not in est.integrity.stale_s


def test_without_a_field_the_start_keeps_the_tilt_and_takes_the_yaw():
    truth = quat.quaternion_from_euler(0.05, -0.03, 0.4)
    specific_force = quat.rotate(quat.conjugate(truth), np.array([0.0, 0.0, 9.81]))
    q = start_attitude(specific_force, None, None, math.radians(-30.0))
    # gravity is explained exactly, and the yaw of eq. 56 is the one given
    np.testing.assert_allclose(quat.rotate(quat.conjugate(q), np.array([0.0, 0.0, 9.81])),
                               specific_force, atol=1e-12)
    assert math.degrees(quat.euler_from_quaternion(q)[2]) == pytest.approx(-30.0, abs=1e-9)
