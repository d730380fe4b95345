"""``tethered-ukf bench`` runs and reports every figure (speed is judged there, not here)."""

import json
import subprocess
import sys


def test_bench_reports_every_figure():
    done = subprocess.run([sys.executable, '-m', 'tethered_ukf', 'bench', '--repeats', '30',
                           '--json'], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert report['paper_ms'] == {'step_100hz': 3.5, 'step_10hz': 4.2}
    assert set(report['results']) == {'step_100hz', 'step_10hz', 'estimator_tick'}
    for figures in report['results'].values():
        assert 0.0 < figures['median_ms'] <= figures['p99_ms'] <= figures['max_ms']
