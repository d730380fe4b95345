"""
A replay's memory does not follow the bag's length.

Two simulated hovers, 20 s and 200 s, each replayed in a fresh process with its output bag
and its truth scores, as ``tethered-ukf replay`` does; the peak resident memory of the
process (``VmHWM``) is compared. Keeping every estimate (about 6 kB each, plus the
whole-run NEES intermediates) cost about 140 MB per minute of flight; the streamed replay
keeps about 400 bytes per estimate and as much of truth, some 3 MB per minute. No
wall-clock figure is asserted.
"""

import json
import subprocess
import sys

import pytest
from tethered_ukf.cli import main as cli_main
from tethered_ukf.estimator import EstimatorSettings

pytestmark = pytest.mark.slow

SHORT_S, LONG_S = 20.0, 200.0
#: Allowed growth of the peak from the short to the long bag: 3 min of flight, of which
#: the kept arrays take about 10 MB; the old replay grew by some 400 MB.
GROWTH_LIMIT_MB = 40.0
#: Estimates missing at the start: the horizon runs the default fusion lag behind the IMU.
#: IMU samples without an estimate at the start: the filter starts at the last sample of
#: its start window, and the horizon runs the fusion lag behind the IMU.
MISSING = round(EstimatorSettings.load().fusion_lag_s * 100) \
    + EstimatorSettings.load().start_window_samples - 1

CHILD = r"""
import json, re, sys
from tethered_ukf.estimator import EstimatorSettings
from tethered_ukf.replay import replay
from tethered_ukf.report import score

result = replay(sys.argv[1], EstimatorSettings.load(), out=sys.argv[2])
summary = score(result)
status = open('/proc/self/status').read()
print(json.dumps({'peak_kb': int(re.search(r'VmHWM:\s+(\d+) kB', status).group(1)),
                  'estimates': summary['estimates'], 'nees': summary['nees']['mean'],
                  'q3_m': summary['rms']['q3_m'],
                  'kept_estimates': result.estimates is not None}))
"""


def replay_peak(bag_dir, out):
    done = subprocess.run([sys.executable, '-c', CHILD, str(bag_dir), str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_peak_memory_is_flat_in_the_bag_length(tmp_path):
    runs = {}
    for duration in (SHORT_S, LONG_S):
        bag_dir = tmp_path / f'hover_{duration:g}s'
        assert cli_main(['simulate', '--scenario', 'hover', '--duration', repr(duration),
                         '--seed', '5', '--out', str(bag_dir), '--quiet']) == 0
        runs[duration] = replay_peak(bag_dir, tmp_path / f'estimates_{duration:g}s')
    short, long = runs[SHORT_S], runs[LONG_S]
    for duration, run in runs.items():
        # The whole flight was replayed and scored against its truth.
        assert run['estimates'] == round(duration * 100) - MISSING, run
        assert not run['kept_estimates']
        assert 1.0 < run['nees'] < 40.0 and run['q3_m'] < 0.05, run
    growth_mb = (long['peak_kb'] - short['peak_kb']) / 1024
    print(f'peak {short["peak_kb"] / 1024:.0f} MB for {SHORT_S:g} s, '
          f'{long["peak_kb"] / 1024:.0f} MB for {LONG_S:g} s: {growth_mb:.1f} MB more')
    assert growth_mb < GROWTH_LIMIT_MB, (short, long)
    # Python, numpy, scipy and rosbags alone take about 110 MB here.
    assert long['peak_kb'] / 1024 < 400.0, long
