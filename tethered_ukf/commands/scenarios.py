"""
The harder-scenario table of the README (issue 13), made by one command.

``tethered-ukf scenarios --seeds 5 --jobs 2`` runs ``tethered-ukf evaluate
--json --bound`` once per scenario of :data:`SCENARIOS` (each a shipped file of
``config/``: a scenario, a simulator overlay or an estimator overlay), one after the other,
and prints one markdown table: per scenario and platform mode, each cell as ``RMS / bound
(efficiency)``, the NEES mean against its 95 % band, and the run's wall time. The RMS is the
root mean square over the seeds of each seed's RMS, the bound the filtering PCRB
(:mod:`tethered_ukf.bound`), both as ``tethered-ukf evaluate --bound`` reports them.
``--out DIR`` also keeps each scenario's JSON.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
import json
import math
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Any

from ..config import default_config_path

__all__ = ['SCENARIOS', 'Scenario', 'add_arguments', 'format_table', 'run',
           'scenario_arguments']


class Scenario:
    """
    One row group of the table: a name, the ``evaluate`` options, the modes to show.

    Parameters
    ----------
    name
        Label of the row.
    options
        ``tethered-ukf evaluate`` options (shipped files named by their ``config/`` name).
    modes
        Platform modes to show (``known``, ``unknown``).

    """

    def __init__(self, name: str, options: Sequence[str],
                 modes: Sequence[str] = ('known',)) -> None:
        self.name = name
        self.options = tuple(options)
        self.modes = tuple(modes)


def _config(name: str) -> str:
    return str(default_config_path(name))


#: The rows: experiment 1 as the reference, then one harder scenario each.
SCENARIOS: tuple[Scenario, ...] = (
    Scenario('experiment 1 (reference)', (), ('known', 'unknown')),
    Scenario('wind and gusts (hard_gusts)', ('--scenario', 'hard_gusts')),
    Scenario('fast moves (hard_fast_moves)', ('--scenario', 'hard_fast_moves'),
             ('known', 'unknown')),
    Scenario('rotor vibration (hard_vibration)',
             ('--sim-config', 'hard_vibration.yaml')),
    Scenario('lever arms 1-2 cm off (hard_miscalibration)',
             ('--config', 'hard_miscalibration.yaml')),
    Scenario('noisy platform odometry (hard_platform_odometry_noise)',
             ('--sim-config', 'hard_platform_odometry_noise.yaml')),
    Scenario('realistic timing (sim_realistic_timing)',
             ('--sim-config', 'sim_realistic_timing.yaml')),
)


def scenario_arguments(scenario: Scenario, seeds: int, jobs: int,
                       sets: Sequence[str] = ()) -> list[str]:
    """
    Return the ``tethered-ukf evaluate`` arguments of one scenario (files resolved).

    ``sets``: estimator overrides (``NAME=VALUE``) for every row, after the row's own
    ``--config``.
    """
    options = list(scenario.options)
    for i, option in enumerate(options[:-1]):
        if option in ('--sim-config', '--config'):
            options[i + 1] = _config(options[i + 1])
    return ['evaluate', '--seeds', str(seeds), '--jobs', str(jobs), '--bound', '--json',
            *options, *(x for item in sets for x in ('--set', item))]


def _root_mean_square(values: Sequence[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values))


def format_table(results: Sequence[tuple[Scenario, Mapping[str, Any], float]]) -> str:
    """
    Format the evaluations as one markdown table.

    Parameters
    ----------
    results
        ``(scenario, evaluate JSON, wall time s)`` per scenario.

    Returns
    -------
    str
        The table: one row per scenario and mode.

    """
    from ..bound import BOUND_KEYS
    from ..report import COLUMN_LABELS

    head = ['scenario', 'mode'] + [COLUMN_LABELS[k].replace('deg', '°') for k in BOUND_KEYS]
    lines = ['| ' + ' | '.join(head + ['NEES [95 % band]', 'wall time']) + ' |',
             '|' + '---|' * (len(head) + 2)]
    for scenario, summary, wall_s in results:
        for mode in scenario.modes:
            s = summary['modes'][mode]
            cells = []
            for k in BOUND_KEYS:
                rms = _root_mean_square(s['rms'][k]['per_seed'])
                bound = s['bound']['filtering'][k]
                cells.append(f'{rms:.3f} / {bound:.3f} ({s["efficiency"][k]:.2f})')
            lo, hi = s['nees']['band95']
            nees = f'{s["nees"]["mean"]:.1f} [{lo:.1f}, {hi:.1f}]'
            wall = f'{wall_s / 60:.1f} min' if mode == scenario.modes[0] else ''
            lines.append('| ' + ' | '.join([scenario.name, mode] + cells + [nees, wall]) + ' |')
    return '\n'.join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``tethered-ukf scenarios``."""
    parser.add_argument('--seeds', type=int, default=5, help='seeds 1..N (default 5)')
    parser.add_argument('--jobs', type=int, default=2, help='parallel seeds (default 2)')
    parser.add_argument('--only', action='append', default=[], metavar='TEXT',
                        help='only the scenarios whose label contains TEXT (repeatable)')
    parser.add_argument('--out', type=Path, help='also write each JSON into this directory')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='estimator parameter override for every row, after its own '
                             'configuration (repeatable)')


def run(args: argparse.Namespace) -> int:
    """Run every scenario's evaluation and print the table (see the module notes)."""
    from ..cli import CommandError

    chosen = [s for s in SCENARIOS if not args.only or any(t in s.name for t in args.only)]
    if not chosen:
        raise CommandError(f'no scenario matches {args.only}')
    if args.seeds < 1 or args.jobs < 1:
        raise CommandError('--seeds and --jobs must be at least 1')
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for i, scenario in enumerate(chosen):
        start = time.monotonic()
        command = [sys.executable, '-m', 'tethered_ukf',
                   *scenario_arguments(scenario, args.seeds, args.jobs, args.set)]
        print(f'[{i + 1}/{len(chosen)}] {scenario.name}: tethered-ukf ' + ' '.join(command[3:]),
              file=sys.stderr, flush=True)
        done = subprocess.run(command, stdout=subprocess.PIPE, check=False,
                              env={**os.environ, 'OMP_NUM_THREADS': '1'})
        if done.returncode != 0:
            print(f'{scenario.name}: evaluate failed ({done.returncode})', file=sys.stderr)
            return 1
        summary = json.loads(done.stdout)
        wall = time.monotonic() - start
        if args.out:
            slug = scenario.name.split('(')[-1].rstrip(')').replace(' ', '_')
            (args.out / f'{slug}.json').write_text(json.dumps({**summary, 'wall_s': wall},
                                                              indent=2))
        results.append((scenario, summary, wall))
    print(format_table(results))
    return 0
