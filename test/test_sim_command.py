"""``tethered-ukf simulate``: the bag it writes, overwrite protection, errors."""

import pytest

from tethered_ukf.bag import BagReader, JOINT_STATE
from tethered_ukf.cli import main
from tethered_ukf.config import default_config_path

SHORT = """scenario:
  ros__parameters:
    description: short test flight
    duration_s: 2.0
    platform:
      step_times_s: [0.5]
      step_offsets_m: [1.0, 0.0, 0.0]
      step_duration_s: 1.0
"""


@pytest.fixture
def scenario(tmp_path):
    path = tmp_path / 'short.yaml'
    path.write_text(SHORT)
    return path


def simulate(*args):
    return main(['simulate', '--quiet', *map(str, args)])


def test_simulate_writes_a_bag_that_says_how_it_was_made(tmp_path, scenario, capsys):
    out = tmp_path / 'bag'
    assert main(['simulate', '--scenario', str(scenario), '--seed', '3', '--out', str(out),
                 '--set', 'tether.tension_n=55']) == 0
    printed = capsys.readouterr().out
    assert f'wrote {out}' in printed and '/imu/data' in printed and '200 messages' in printed
    assert (out / 'metadata.yaml').is_file() and (out / 'bag.mcap').is_file()
    with BagReader(out) as bag:
        assert bag.message_count('imu/data') == 200
        assert bag.message_count('magnetic_field') == 20
        meta = bag.custom_data
        biases = bag.read('sim/truth/biases', JOINT_STATE)[0].as_dict()
    import yaml
    assert meta['tethered_ukf.sim.seed'] == '3'
    assert meta['tethered_ukf.sim.ideal_sensors'] == 'false'
    assert meta['tethered_ukf.sim.scenario'] == 'short'
    assert '--set tether.tension_n=55' in meta['tethered_ukf.sim.command']
    params = yaml.safe_load(meta['tethered_ukf.sim.parameters'])
    assert params['tether.tension_n'] == 55.0 and params['seed'] == 1
    errors = yaml.safe_load(meta['tethered_ukf.sim.sensor_errors'])
    assert errors == pytest.approx(biases)
    assert abs(biases['gyro_bias_x']) > 0.0


def test_ideal_sensors_record_zero_errors(tmp_path, scenario):
    out = tmp_path / 'ideal'
    assert simulate('--scenario', scenario, '--out', out, '--ideal-sensors') == 0
    with BagReader(out) as bag:
        biases = bag.read('sim/truth/biases')[0].as_dict()
        assert bag.custom_data['tethered_ukf.sim.ideal_sensors'] == 'true'
    assert set(biases.values()) == {0.0}


def test_simulate_refuses_to_overwrite_without_force(tmp_path, scenario, capsys):
    out = tmp_path / 'bag'
    assert simulate('--scenario', scenario, '--out', out) == 0
    before = (out / 'metadata.yaml').stat().st_mtime_ns
    assert simulate('--scenario', scenario, '--out', out) == 2
    assert 'exists; use --force' in capsys.readouterr().err
    assert (out / 'metadata.yaml').stat().st_mtime_ns == before
    assert simulate('--scenario', scenario, '--out', out, '--force', '--seed', '9') == 0
    with BagReader(out) as bag:
        assert bag.custom_data['tethered_ukf.sim.seed'] == '9'


def test_force_never_deletes_a_directory_that_is_not_a_bag(tmp_path, scenario, capsys):
    precious = tmp_path / 'data'
    precious.mkdir()
    (precious / 'notes.txt').write_text('keep me')
    assert simulate('--scenario', scenario, '--out', precious, '--force') == 2
    assert 'not a rosbag2 bag' in capsys.readouterr().err
    assert (precious / 'notes.txt').read_text() == 'keep me'


@pytest.mark.parametrize('args, message', [
    (['--scenario', 'nope'], "no scenario 'nope'"),
    (['--scenario', 'experiment2'], 'add --feedback truth'),
    (['--set', 'tether.tension=3'], "--set: unknown parameter 'tether.tension'"),
    (['--set', 'rates.imu_hz=300'], 'must divide physics_rate_hz'),
    (['--set', 'novalue'], 'NAME=VALUE'),
])
def test_user_errors_are_one_line_with_status_2(tmp_path, capsys, args, message):
    out = tmp_path / 'bag'
    assert simulate(*args, '--out', out) == 2
    err = capsys.readouterr().err
    assert message in err and 'Traceback' not in err
    assert not out.exists()


def test_experiment2_runs_on_truth_feedback_when_asked(tmp_path):
    out = tmp_path / 'e2'
    sqlite = tmp_path / 'e2sql'
    short = tmp_path / 'e2.yaml'
    text = default_config_path('experiment2.yaml').read_text().replace(
        'duration_s: 70.0', 'duration_s: 1.0')
    short.write_text(text)
    assert simulate('--scenario', short, '--feedback', 'truth', '--out', out) == 0
    assert simulate('--scenario', short, '--feedback', 'truth', '--storage', 'sqlite3',
                    '--out', sqlite) == 0
    with BagReader(out) as a, BagReader(sqlite) as b:
        assert a.message_count('altimeter') == b.message_count('altimeter') == 10
        assert (a.arrays('imu/data')['linear_acceleration_m_s2']
                == b.arrays('imu/data')['linear_acceleration_m_s2']).all()
