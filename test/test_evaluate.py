"""``tethered-ukf evaluate``: seed parsing, and a short real Monte Carlo through the CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
from tethered_ukf.cli import main
from tethered_ukf.commands.evaluate import parse_seeds
from tethered_ukf.evaluation import nees_band, PAPER_TABLE_II, PAPER_TABLE_III, RMS_KEYS
from tethered_ukf.report import NEES_LEGEND, TABLE_LEGEND


@pytest.mark.parametrize('text, seeds', [
    (['5'], [1, 2, 3, 4, 5]),
    (['101', '102', '103'], [101, 102, 103]),
    (['1-4'], [1, 2, 3, 4]),
    (['7', '1-3', '3'], [1, 2, 3, 7]),
    (['2,4-5'], [2, 4, 5]),
])
def test_seed_lists_ranges_and_counts(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize('text', [['0'], ['a'], ['5-3'], ['1-'], [',']])
def test_bad_seeds_are_refused(text):
    with pytest.raises(ValueError):
        parse_seeds(text)


@pytest.mark.slow
def test_two_seed_monte_carlo_json(tmp_path):
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'evaluate', '--scenario',
                           'experiment1', '--duration', '12', '--seeds', '11', '12', '--jobs',
                           '2', '--json', '--plots', str(tmp_path / 'figs')],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    # The progress bar went to stderr even with --json, and stdout is the JSON alone.
    assert 'evaluate:' in done.stderr and '2/2' in done.stderr
    assert summary['seeds'] == [11, 12] and summary['duration_s'] == 12.0
    assert summary['paper'] == PAPER_TABLE_II
    for mode in ('known', 'unknown'):
        m = summary['modes'][mode]
        assert set(m['rms']) == set(RMS_KEYS)
        for cell in m['rms'].values():
            assert cell['mean'] > 0.0 and cell['std'] >= 0.0
            # Each seed's RMS, in seed order, beside the mean and spread made from them.
            assert len(cell['per_seed']) == 2 and min(cell['per_seed']) > 0.0
            assert cell['mean'] == pytest.approx(np.mean(cell['per_seed']), rel=1e-12)
            assert cell['std'] == pytest.approx(np.std(cell['per_seed']), rel=1e-9)
        assert len(m['nees']['per_seed_mean']) == 2
        assert m['nees']['mean'] == pytest.approx(np.mean(m['nees']['per_seed_mean']),
                                                  rel=1e-9)
        assert m['nees']['band95'] == pytest.approx(list(nees_band(2)))
        assert m['resets'] == 0
    # 12 s of experiment 1 (one platform step): the tether angles within a tenth of a degree.
    assert summary['modes']['known']['rms']['q1_deg']['mean'] < 0.1
    names = sorted(p.name for p in (tmp_path / 'figs').iterdir())
    assert names == ['fig3_tether.png', 'fig4_attitude.png', 'fig7_tet.png']


def test_one_seed_table_speaks_of_one_seed_and_explains_its_marks(capsys):
    assert main(['evaluate', '--seeds', '1', '--jobs', '1', '--duration', '3']) == 0
    printed = capsys.readouterr().out
    lines = printed.splitlines()
    assert lines[0] == 'experiment1: 1 seed (seed 1); the RMS errors'
    assert '±' not in printed and '1 seeds' not in printed
    assert TABLE_LEGEND in lines and lines[-1] == NEES_LEGEND
    assert 'averaged over 1 run)' in printed


@pytest.mark.parametrize('args, message', [
    (['--feedback', 'truth'], "scenario 'experiment1' has reference 'hold_position' (use "
                              'experiment2'),
    (['--scenario', 'experiment2', '--faults'], '--faults runs the open-loop fault suite'),
    (['--sim-set', 'duration_s=3'], 'duration_s is a scenario parameter; use --duration or'),
    (['--sim-set', 'feedback=truth'], 'feedback is a scenario parameter; use --feedback or a '
                                      'scenario file'),
    (['--sim-set', 'tether.tension=3'], "--sim-set: unknown parameter 'tether.tension'"),
    (['--scenario', 'nope'], "no scenario 'nope'"),
    (['--sim-config', '/no/such/sim.yaml'], 'cannot read parameter file /no/such/sim.yaml'),
    (['--set', 'timing.fusion_lag_s=0'], "--set: parameter 'timing.fusion_lag_s' = 0 is out"),
    (['--set', 'noise.encoders_rms=1'], "--set: unknown parameter 'noise.encoders_rms'"),
    (['--set', 'timing.fusion_lag_s'], '--set expects NAME=VALUE'),
])
def test_bad_inputs_are_refused_before_any_seed_runs(capsys, args, message):
    assert main(['evaluate', '--seeds', '3', '--jobs', '1', *args]) == 2
    err = capsys.readouterr().err
    # No progress bar (0/3 seeds) was drawn: nothing ran.
    assert message in err and 'a seed failed' not in err and '0/3' not in err


def test_sim_config_reaches_every_seeds_simulation(tmp_path):
    """``--sim-config`` is the simulator's file: the shipped realistic timing is simulated."""
    from pathlib import Path

    from tethered_ukf.bag import BagReader
    from tethered_ukf.commands.evaluate import simulate_seed

    config = Path(__file__).resolve().parents[1] / 'config' / 'sim_realistic_timing.yaml'
    bag = simulate_seed('experiment1', 3, True, [], 1.0, str(tmp_path / 'bag'), str(config))
    with BagReader(bag) as reader:
        imu = np.array([r.stamp_s for r in reader.read('/imu/data')])
        enc = np.array([r.stamp_s for r in reader.read('/tether/joint_states')])
    # Encoders 2 ms after the IMU grid, +-0.5 ms jitter (config/sim_realistic_timing.yaml).
    phase = (enc - imu[0]) % 0.01
    assert 0.0015 - 1e-9 <= phase.min() and phase.max() <= 0.0025 + 1e-9
    assert abs(phase.mean() - 0.002) < 2e-4


def test_experiment2_closed_loop_json_and_figures(capsys, tmp_path):
    # Both feedbacks, two seeds, 2 s (no platform move yet): the layout of experiment 1's
    # JSON, mode unknown, with the tether's verticality beside it.
    assert main(['evaluate', '--scenario', 'experiment2', '--seeds', '2', '--jobs', '1',
                 '--duration', '2', '--json', '--plots', str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['paper'] == PAPER_TABLE_III and summary['feedback'] == 'estimate'
    assert summary['seeds'] == [1, 2] and summary['duration_s'] == 2.0
    for block in (summary['modes']['unknown'], summary['truth_feedback']['modes']['unknown']):
        assert set(block['rms']) == set(RMS_KEYS)
        assert len(block['rms']['q1_deg']['per_seed']) == 2
        assert block['nees']['band95'] == pytest.approx(list(nees_band(2)))
        v = block['verticality']
        assert v['stable_seeds'] == 2 and v['move_times_s'] == [] and v['threshold_deg'] == 1.0
        assert len(v['rms_inclination_deg']['per_seed']) == 2
        assert 0.0 <= v['max_inclination_deg']['max'] < 3.0
    estimate = summary['modes']['unknown']['verticality']
    truth = summary['truth_feedback']['modes']['unknown']['verticality']
    # The truth hovers with the tether exactly vertical; the estimate's attitude error is
    # flown as an inclination (tenths of a degree to about 2 deg in the first seconds).
    assert truth['max_inclination_deg']['max'] < 0.05 < estimate['max_inclination_deg']['max']
    assert estimate['max_feedback_age_s'] == pytest.approx(0.01)
    assert truth['max_feedback_age_s'] is None
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ['fig5_tether.png', 'fig6_attitude.png', 'fig_tether_inclination.png']
    assert summary['plots'] == [str(tmp_path / n) for n in names[:2]] + [
        str(tmp_path / names[2])]


def test_experiment2_figures_mark_the_platform_move(capsys, tmp_path):
    # 5.5 s: the first move (5 s) and the yaw step with it are in the run, as markers
    assert main(['evaluate', '--scenario', 'experiment2', '--seeds', '1', '--jobs', '1',
                 '--duration', '5.5', '--feedback', 'estimate', '--json', '--plots',
                 str(tmp_path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary['modes']['unknown']['verticality']['move_times_s'] == [5.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        'fig5_tether.png', 'fig6_attitude.png', 'fig_tether_inclination.png']
    figures = ('fig5_tether.png', 'fig6_attitude.png')
    assert all((tmp_path / n).stat().st_size > 10_000 for n in figures)
