"""
What a replay keeps per second of flight, from the traced peaks of two replays.

The tracemalloc peak of ``tethered-ukf replay BAG --no-out --json`` on a 30 s hover is
compared with that on a 10 s one. Every array a replay holds is numpy's, and tracemalloc
counts numpy's buffers, so the difference of the two peaks is what 20 s of flight (2000
estimates and truth samples) adds, whatever the fixed cost of the process (imports, the
compiled step). Measured: 33.6 kB per second of flight (the recorder's 228-byte rows, the
truth's 88 bytes a sample, the scoring's pairs and errors); 53.4 kB before the command
dropped the sigmas that only the figures read, and paired and scored a block at a time.
"""

import json
import tracemalloc

import pytest
from tethered_ukf.cli import main as cli_main

SHORT_S, LONG_S = 10.0, 30.0
#: Allowed traced growth per second of flight: the measured 33.6 kB with a margin, below
#: the 53.4 kB of the replay that kept everything (an hour: 121 MB against 192 MB).
BYTES_PER_S = 45_000


def traced_peak(bag_dir, capsys):
    """Return the tracemalloc peak (bytes) of one replay command, and its JSON summary."""
    tracemalloc.start()
    try:
        assert cli_main(['replay', str(bag_dir), '--no-out', '--json']) == 0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return peak, json.loads(capsys.readouterr().out)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('growth')
    made = {}
    for duration in (SHORT_S, LONG_S):
        made[duration] = root / f'hover_{duration:g}s'
        assert cli_main(['simulate', '--scenario', 'hover', '--duration', repr(duration),
                         '--seed', '3', '--out', str(made[duration]), '--quiet']) == 0
    return made


@pytest.mark.slow
def test_replay_keeps_a_bounded_amount_per_second_of_flight(bags, capsys):
    # A first replay loads what every one needs once (modules, the compiled step).
    traced_peak(bags[SHORT_S], capsys)
    peaks, summaries = {}, {}
    for duration, bag_dir in bags.items():
        peaks[duration], summaries[duration] = traced_peak(bag_dir, capsys)
    for duration, summary in summaries.items():
        # the whole flight replayed and scored against its truth
        assert summary['estimates'] > 100 * (duration - 1.0), summary
        assert summary['rms']['q3_m'] < 0.05 and 1.0 < summary['nees']['mean'] < 40.0
    per_s = (peaks[LONG_S] - peaks[SHORT_S]) / (LONG_S - SHORT_S)
    print(f'traced peak {peaks[SHORT_S] / 1e6:.1f} MB for {SHORT_S:g} s, '
          f'{peaks[LONG_S] / 1e6:.1f} MB for {LONG_S:g} s: {per_s / 1e3:.1f} kB a second')
    assert 0 < per_s < BYTES_PER_S, peaks
