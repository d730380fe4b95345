"""``tethered-ukf evaluate``: seed parsing, and a short real Monte Carlo through the CLI."""

import json
import subprocess
import sys

import pytest
from tethered_ukf.commands.evaluate import parse_seeds
from tethered_ukf.evaluation import nees_band, PAPER_TABLE_II, RMS_KEYS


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


def test_two_seed_monte_carlo_json(short_scenario, tmp_path):
    path = short_scenario('experiment1', 12.0)
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'evaluate', '--scenario',
                           str(path), '--seeds', '11', '12', '--jobs', '2', '--json',
                           '--plots', str(tmp_path / 'figs')],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary['seeds'] == [11, 12]
    assert summary['paper'] == PAPER_TABLE_II
    for mode in ('known', 'unknown'):
        m = summary['modes'][mode]
        assert set(m['rms']) == set(RMS_KEYS)
        for cell in m['rms'].values():
            assert cell['mean'] > 0.0 and cell['std'] >= 0.0
        assert m['nees']['band95'] == pytest.approx(list(nees_band(2)))
        assert m['resets'] == 0
    # 12 s of experiment 1 (one platform step): the tether angles within a tenth of a degree.
    assert summary['modes']['known']['rms']['q1_deg']['mean'] < 0.1
    names = sorted(p.name for p in (tmp_path / 'figs').iterdir())
    assert names == ['fig3_tether.png', 'fig4_attitude.png', 'fig7_tet.png']
