"""Command-line friction: node --help, sub-command usage, simulate --duration, legends."""

from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from tethered_ukf.bag import BagReader
from tethered_ukf.cli import main
from tethered_ukf.report import format_table, NEES_LEGEND, plural, TABLE_LEGEND

NODES = {
    'estimator_node': ['--ros-args -p NAME:=VALUE', 'estimator.yaml', 'platform_motion',
                       'noise.*', 'tethered_ukf/config.py'],
    'sim_node': ['--ros-args -p NAME:=VALUE', 'sim.yaml', 'real_time_factor', 'scenario',
                 'controller.*', 'tethered_ukf/sim/parameters.py'],
    'bag_player': ['--ros-args', '--rate', '--clock'],
    'controller_node': ['--ros-args', 'tethered_ukf/odom', 'tether_controller/command'],
    'recorder': ['--ros-args', '--out', '--topics'],
}


def node_command(name):
    """Return the installed executable beside this Python, else the module it runs."""
    script = Path(sys.executable).parent / name
    if script.is_file():
        return [str(script)]
    return [sys.executable, '-m', f'tethered_ukf.nodes.{name}']


@pytest.mark.parametrize('name', sorted(NODES))
def test_node_help_prints_the_usage_and_starts_nothing(name):
    start = time.monotonic()
    # Before the fix estimator_node and sim_node ran until killed: the timeout catches it.
    done = subprocess.run(node_command(name) + ['--help'], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f'usage: {name} ')
    for text in NODES[name]:
        assert text in done.stdout, text
    # No node came up: rclpy logs nothing, and it returned well before any timeout.
    assert '[INFO]' not in done.stderr and '[ERROR]' not in done.stderr
    assert time.monotonic() - start < 60.0


def test_node_help_in_process_never_initialises_rclpy(capsys):
    import rclpy
    from tethered_ukf.nodes import estimator_node, sim_node

    for module, name in ((estimator_node, 'estimator_node'), (sim_node, 'sim_node')):
        with pytest.raises(SystemExit) as stopped:
            module.main([name, '--help'])
        assert stopped.value.code == 0
        assert not rclpy.ok()
        assert capsys.readouterr().out.startswith(f'usage: {name}')


@pytest.mark.parametrize('name', ['estimator_node', 'sim_node'])
def test_node_refuses_an_unknown_argument_before_starting(name):
    done = subprocess.run(node_command(name) + ['--params-file', 'x.yaml'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert f'{name}: error: unrecognized arguments: --params-file x.yaml' in done.stderr
    assert f'usage: {name}' in done.stderr and '[INFO]' not in done.stderr


def test_a_subcommand_typo_prints_that_subcommand_usage(tmp_path, capsys):
    with pytest.raises(SystemExit) as stopped:
        main(['replay', str(tmp_path / 'bag'), '--plot', str(tmp_path / 'x')])
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith('usage: tethered-ukf replay ')
    assert f'tethered-ukf replay: error: unrecognized arguments: --plot {tmp_path / "x"}' in err
    assert not (tmp_path / 'x').exists()


def test_abbreviated_options_are_refused(capsys):
    # --seed is not --seeds: an abbreviation would silently run 3 seeds.
    with pytest.raises(SystemExit) as stopped:
        main(['evaluate', '--seed', '3'])
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert 'usage: tethered-ukf evaluate' in err and 'unrecognized arguments: --seed 3' in err


def test_an_unknown_word_before_the_command_gets_the_top_level_usage(capsys):
    with pytest.raises(SystemExit) as stopped:
        main(['--verbose', 'bench'])
    assert stopped.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith('usage: tethered-ukf [-h] COMMAND')
    assert 'tethered-ukf: error: unrecognized arguments: --verbose' in err


def test_simulate_duration_shortens_the_scenario(tmp_path):
    out = tmp_path / 'hover'
    assert main(['simulate', '--quiet', '--scenario', 'hover', '--duration', '0.5',
                 '--out', str(out)]) == 0
    import yaml
    with BagReader(out) as bag:
        assert bag.message_count('imu/data') == 50          # 0.5 s at 100 Hz
        assert bag.message_count('magnetic_field') == 5
        meta = bag.custom_data
    assert '--duration 0.5' in meta['tethered_ukf.sim.command']
    assert yaml.safe_load(meta['tethered_ukf.sim.scenario_parameters'])['duration_s'] == 0.5


@pytest.mark.parametrize('args, message', [
    (['--set', 'duration_s=5'],
     'error: duration_s is a scenario parameter; use --duration or a scenario file'),
    (['--set', 'feedback=truth'], 'feedback is a scenario parameter; use --feedback or'),
    (['--set', 'wind.mean_m_s=[1, 0, 0]'], 'wind.mean_m_s is a scenario parameter; use a '
                                           'scenario file'),
    (['--set', 'tether.tension=3'], "error: --set: unknown parameter 'tether.tension'"),
    (['--set', 'tether.tension_n=-3'], "error: --set: parameter 'tether.tension_n' = -3 is "
                                       'out of range'),
    (['--duration', '0'], "error: --duration: parameter 'duration_s' = 0.0 is out of range"),
    (['--scenario', 'experiment2'], 'run it on truth feedback: add --feedback truth'),
])
def test_simulate_errors_name_the_real_source(tmp_path, capsys, args, message):
    out = tmp_path / 'bag'
    assert main(['simulate', '--quiet', *args, '--out', str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and 'Traceback' not in err
    # The user passed no file: no message may blame the shipped config/sim.yaml.
    assert 'sim.yaml' not in err
    assert not out.exists()


def test_experiment2_hint_is_a_command_that_runs(tmp_path, capsys):
    out = tmp_path / 'e2'
    assert main(['simulate', '--quiet', '--scenario', 'experiment2', '--out', str(out)]) == 2
    assert 'add --feedback truth' in capsys.readouterr().err
    assert main(['simulate', '--quiet', '--scenario', 'experiment2', '--feedback', 'truth',
                 '--duration', '0.3', '--out', str(out)]) == 0
    with BagReader(out) as bag:
        assert bag.message_count('imu/data') == 30


def rms(value, seeds=1):
    cell = {'mean': value, 'std': 0.01 * (seeds > 1), 'per_seed': [value] * seeds}
    return {k: cell for k in ('q1_deg', 'q2_deg', 'q3_m', 'roll_deg', 'pitch_deg', 'yaw_deg')}


def test_table_shows_no_spread_for_one_seed_and_explains_the_mark():
    one = format_table([('one seed', 'known', rms(0.1))])
    lines = one.splitlines()
    assert '±' not in one
    assert lines[-1] == TABLE_LEGEND == "* above the paper's value (Table II, same platform mode)"
    # 0.1 deg is above the paper's known q1 (0.0657) and below its yaw (0.7654).
    cells = lines[1].split()
    assert cells[3] == '0.1000*' and cells[-1] == '0.1000'
    two = format_table([('two seeds', 'unknown', rms(0.1, 2))])
    assert '0.1000 ± 0.0100' in two and '*' not in two.splitlines()[1]


def test_plural():
    assert [plural(n, 'seed') for n in (1, 2, 20)] == ['1 seed', '2 seeds', '20 seeds']


def test_replay_text_explains_the_table_and_the_nees(tmp_path, capsys):
    flight = tmp_path / 'hover'
    assert main(['simulate', '--quiet', '--scenario', 'hover', '--duration', '3',
                 '--out', str(flight)]) == 0
    assert main(['replay', str(flight), '--no-out', '--platform', 'known']) == 0
    printed = capsys.readouterr().out
    lines = printed.splitlines()
    nees = next(i for i, line in enumerate(lines) if line.startswith('NEES (18 dof)'))
    assert lines[nees + 1] == NEES_LEGEND
    assert NEES_LEGEND.startswith('NEES below the band: conservative (covariance larger than '
                                  'the error); above: overconfident')
    assert TABLE_LEGEND in lines
    assert np.isfinite(float(lines[nees].split('mean ')[1].split(',')[0]))


@pytest.mark.parametrize('module', ['tethered_ukf', 'tethered_ukf.cli'])
def test_both_module_entry_points_run_the_command_line(module):
    done = subprocess.run([sys.executable, '-m', module, 'parameters', '--help'],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.startswith('usage: tethered-ukf parameters')
