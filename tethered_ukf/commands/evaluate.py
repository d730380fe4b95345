"""
``tethered-ukf evaluate``: Monte Carlo over seeds against the paper's Table II.

For each seed it simulates the scenario into a temporary bag (the same
``tethered-ukf simulate`` command users run), replays that bag with the platform motion
known and unknown, and scores both. Seeds run in parallel processes (one BLAS thread
each). It prints the mean and standard deviation over seeds of every RMS cell beside the
paper's row, and the consistency: the NEES averaged over runs and time, with the 95 %
band of a run-average over that many runs (:func:`tethered_ukf.evaluation.nees_band`),
and the per-sensor NIS. ``--json`` prints the same as one JSON object, with each seed's
RMS errors beside the means. The progress bar goes to stderr, with ``--json`` too.

``--bound`` also computes, from each seed's bag, the posterior Cramér-Rao bound of the
platform-known problem (:mod:`tethered_ukf.bound`: filtering and RTS smoothing) and prints
it with the efficiency, our RMS over the bound, per cell. Both are roots of mean squares
over the run and the seeds: the bound ``sqrt(mean over seeds and steps of its
variance)``, and for the efficiency our RMS as ``sqrt(mean over seeds of RMS²)`` (not the
mean of the RMS the table shows). The JSON puts ``bound`` (``filtering``, ``smoothing``,
and ``lagged``: the bound of an estimate published ``timing.fusion_lag_s`` after its last
measurement, as ours is) and ``efficiency`` beside each mode's ``rms``; the unknown mode
gets the same bound, that of knowing the platform motion: a lower bound for it too, not a
tight one. The known mode also gets ``linearised_filter_rms``: not a bound, but the RMS
error that a linearised Kalman filter with the estimator's noise settings would have
(:func:`tethered_ukf.bound.tuned_filter`), which separates what the tuning costs (it
assumes sigma, the seed drew up to sigma) from what the SR-UKF itself costs.

``--faults`` runs the fault-injection suite instead (:mod:`tethered_ukf.commands.faults`).
"""

from __future__ import annotations

import argparse
from concurrent.futures import as_completed, ProcessPoolExecutor
import json
import os
from pathlib import Path
import sys
import tempfile
from typing import Any

import numpy as np

from ..cli import CommandError

MODES = ('known', 'unknown')


def parse_seeds(text: list[str]) -> list[int]:
    """
    Parse ``--seeds``: a list (``101 102``), ranges (``1-20``), or one N meaning 1..N.

    Raises ``ValueError`` on anything else.
    """
    if len(text) == 1 and text[0].isdigit():
        n = int(text[0])
        if n < 1:
            raise ValueError('a seed count must be at least 1')
        return list(range(1, n + 1))
    seeds: list[int] = []
    for item in text:
        for part in item.split(','):
            if not part:
                continue
            lo, sep, hi = part.partition('-')
            if not lo.isdigit() or (sep and not hi.isdigit()):
                raise ValueError(f'bad seed {part!r}: use integers, ranges like 1-20, or a '
                                 'count N')
            first, last = int(lo), int(hi) if sep else int(lo)
            if last < first:
                raise ValueError(f'bad seed range {part!r}')
            seeds.extend(range(first, last + 1))
    if not seeds:
        raise ValueError('no seeds given')
    return sorted(set(seeds))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``evaluate`` options."""
    parser.add_argument('--scenario', default='experiment1',
                        help='scenario name or file (default experiment1)')
    parser.add_argument('--seeds', nargs='+', default=None,
                        help='seeds: a list (101 102 103), a range (1-20) or a count N '
                             '(seeds 1..N); default 20, with --faults 1')
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1,
                        help='parallel processes (default: the number of cores)')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help="simulated time per seed, s (default: the scenario's)")
    parser.add_argument('--config', type=Path, help='estimator parameter file')
    parser.add_argument('--ideal-sensors', action='store_true',
                        help='simulate noise-free, bias-free sensors')
    parser.add_argument('--sim-set', action='append', default=[], metavar='NAME=VALUE',
                        help='simulator parameter override, passed to simulate --set')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--plots', type=Path,
                        help='write Figs. 3, 4, 7 of the first seed to this directory')
    parser.add_argument('--bound', action='store_true',
                        help='also compute the posterior Cramer-Rao bound (platform motion '
                             'known) and the efficiency, RMS / bound, per cell')
    parser.add_argument('--faults', action='store_true',
                        help='run the fault-injection suite: one clean run and one run per '
                             'fault of tethered_ukf/sim/faults.py per seed')
    parser.add_argument('--fault', action='append', default=[], metavar='NAME',
                        help='with --faults: only this fault (repeatable; default all)')
    parser.add_argument('--fault-start', type=float, default=None, metavar='S',
                        help='with --faults: start every fault at S s (default: 32 s, the '
                             'stuck encoder 24.5 s, during a platform move)')


def simulate_seed(scenario: str, seed: int, ideal: bool, sim_set: list[str],
                  duration_s: float | None, out: str) -> str:
    """Simulate one seed into the bag directory ``out`` (``tethered-ukf simulate``)."""
    from ..cli import main as cli_main

    args = ['simulate', '--scenario', scenario, '--seed', str(seed), '--out', out, '--quiet']
    args += ['--ideal-sensors'] if ideal else []
    for item in sim_set:
        args += ['--set', item]
    if duration_s is not None:
        args += ['--duration', repr(duration_s)]
    if cli_main(args) != 0:
        raise RuntimeError(f'simulate failed for seed {seed}')
    return out


def evaluate_seed(scenario: str, seed: int, config: str | None, ideal: bool,
                  sim_set: list[str], plots: str | None,
                  duration_s: float | None = None, bound: bool = False) -> dict[str, Any]:
    """
    Simulate one seed and replay it in both platform modes; return the scores.

    With ``bound``, ``out['bound']`` holds the mean over the run of the bound's variances
    (:meth:`tethered_ukf.bound.Bound.mean_square`).
    """
    from threadpoolctl import threadpool_limits

    from ..estimator import EstimatorSettings
    from ..evaluation import nees, rms_errors, SENSORS
    from ..replay import replay

    with tempfile.TemporaryDirectory(prefix='tethered_ukf_eval_') as tmp, \
            threadpool_limits(limits=1):
        bag_dir = Path(simulate_seed(scenario, seed, ideal, sim_set, duration_s,
                                     str(Path(tmp) / f'seed{seed}')))
        out: dict[str, Any] = {'seed': seed}
        if bound:
            from ..bound import FilterTuning, pcrb, trajectory_from_bag
            from ..replay import input_topics

            settings = EstimatorSettings.load(config)
            lag_steps = round(settings.fusion_lag_s * settings.rate_hz)
            out['bound'] = pcrb(trajectory_from_bag(bag_dir, input_topics(settings)),
                                lag_steps, FilterTuning.from_settings(settings)).mean_square()
        results = {}
        for mode in MODES:
            settings = EstimatorSettings.load(config, {'platform_motion': mode})
            result = replay(bag_dir, settings)
            if result.truth is None or result.series is None:
                raise RuntimeError(f'seed {seed}: the replay produced no scored estimates')
            _, values = nees(result.series, result.truth)
            out[mode] = {'rms': rms_errors(result.series, result.truth), 'nees': values,
                         'nis': {s: result.series.nis[result.series.fused_rows(s), k]
                                 for k, s in enumerate(SENSORS)},
                         'speed': result.speed, 'resets': result.counts.get('resets', 0),
                         'step_ms': float(result.series.step_time_s.mean() * 1e3)}
            results[mode] = result
        if plots:
            from ..plots import experiment_figures
            out['plots'] = [str(p) for p in experiment_figures(results, plots)]
    return out


def _check_inputs(args: argparse.Namespace) -> dict[str, Any]:
    """Refuse, before any seed runs, what every seed's simulation would refuse."""
    from ..config import ConfigError
    from ..sim.command import parse_overrides
    from ..sim.parameters import load_scenario_parameters, load_sim_parameters

    overrides = parse_overrides(args.sim_set, '--sim-set', {'duration_s': '--duration'})
    duration = {} if args.duration is None else {'duration_s': args.duration}
    try:
        load_sim_parameters(None, overrides, '--sim-set')
        scenario = load_scenario_parameters(args.scenario, duration, '--duration')
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    if scenario['feedback'] == 'estimate':
        raise CommandError(f'scenario {scenario["name"]!r} closes the loop on the estimate '
                           '(feedback: estimate), which needs the estimator in the loop; '
                           'evaluate simulates on truth feedback: pass --scenario FILE, a copy '
                           f'of {scenario["path"]} with feedback: truth')
    return scenario


def run(args: argparse.Namespace) -> int:
    """Run the Monte Carlo and print the table."""
    from tqdm import tqdm

    from ..evaluation import nees_band, PAPER_TABLE_II, RMS_KEYS
    from ..report import format_table, NEES_LEGEND, plural

    try:
        seeds = parse_seeds(args.seeds or (['1'] if args.faults else ['20']))
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.jobs < 1:
        raise CommandError('--jobs must be at least 1')
    if not args.faults and (args.fault or args.fault_start is not None):
        raise CommandError('--fault and --fault-start need --faults')
    if args.bound and (args.faults or args.ideal_sensors):
        raise CommandError('--bound is not available with --faults or --ideal-sensors '
                           '(noise-free sensors have no bound)')
    scenario = _check_inputs(args)
    if args.faults:
        if args.plots:
            raise CommandError('--plots is not available with --faults')
        from .faults import run_faults
        return run_faults(args, seeds, float(scenario['duration_s']))
    config = str(args.config) if args.config else None
    runs: list[dict[str, Any]] = []
    # The bar goes to stderr even with --json (stdout holds only the JSON): a run takes
    # minutes and must not look hung.
    with ProcessPoolExecutor(max_workers=min(args.jobs, len(seeds))) as pool, \
            tqdm(total=len(seeds), unit='seed', desc='evaluate', file=sys.stderr,
                 disable=False, leave=False) as bar:
        futures = [pool.submit(evaluate_seed, args.scenario, seed, config, args.ideal_sensors,
                               args.sim_set,
                               str(args.plots) if args.plots and i == 0 else None,
                               args.duration, args.bound)
                   for i, seed in enumerate(seeds)]
        for future in as_completed(futures):
            try:
                runs.append(future.result())
            except Exception as exc:  # noqa: B902  report any worker failure, by seed
                raise CommandError(f'a seed failed: {exc}') from exc
            bar.update(1)
    runs.sort(key=lambda r: r['seed'])
    summary: dict[str, Any] = {'scenario': args.scenario, 'seeds': seeds,
                               'duration_s': args.duration,
                               'ideal_sensors': args.ideal_sensors, 'modes': {}}
    for mode in MODES:
        table = np.array([[r[mode]['rms'][k] for k in RMS_KEYS] for r in runs])
        n = min(len(r[mode]['nees']) for r in runs)
        nees_avg = np.mean([r[mode]['nees'][:n] for r in runs], axis=0)
        lo, hi = nees_band(len(runs))
        # Every fused step's NIS, seed after seed, per sensor (the sensors that were fused).
        nis = {s: np.concatenate([r[mode]['nis'][s] for r in runs])
               for s in runs[0][mode]['nis']}
        nis = {s: v for s, v in nis.items() if len(v)}
        summary['modes'][mode] = {
            # per_seed: each seed's RMS, in the order of summary['seeds'].
            'rms': {k: {'mean': float(table[:, i].mean()), 'std': float(table[:, i].std()),
                        'per_seed': [float(v) for v in table[:, i]]}
                    for i, k in enumerate(RMS_KEYS)},
            'nees': {'mean': float(nees_avg.mean()), 'band95': [lo, hi],
                     'fraction_in_band': float(np.mean((nees_avg >= lo) & (nees_avg <= hi))),
                     'per_seed_mean': [float(np.mean(r[mode]['nees'])) for r in runs]},
            'nis': {s: float(np.mean(v)) for s, v in nis.items()},
            'resets': int(sum(r[mode]['resets'] for r in runs)),
            'replay_speed': float(np.mean([r[mode]['speed'] for r in runs])),
            'step_ms': float(np.mean([r[mode]['step_ms'] for r in runs])),
            # where the paper's one run falls among our seeds: the percent of our seeds
            # with a smaller RMS (100: it is above every one)
            'paper_percentile': {k: float(100.0 * np.mean(table[:, i] < PAPER_TABLE_II[mode][k]))
                                 for i, k in enumerate(RMS_KEYS)},
        }
    if args.bound:
        _add_bound(summary, runs)
    summary['paper'] = PAPER_TABLE_II
    if args.plots:
        summary['plots'] = runs[0].get('plots', [])
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    span = f'seed {seeds[0]}' if len(seeds) == 1 else f'seeds {seeds[0]}..{seeds[-1]}'
    what = ('the RMS errors' if len(seeds) == 1
            else 'mean ± standard deviation over the seeds of the RMS errors')
    print(f'{args.scenario}: {plural(len(seeds), "seed")} ({span})'
          f'{", ideal sensors" if args.ideal_sensors else ""}; {what}')
    print(format_table([(f'platform motion {m}', m, summary['modes'][m]['rms'])
                        for m in MODES]))
    for mode in MODES:
        s = summary['modes'][mode]
        n = s['nees']
        print(f'{mode:8} NEES (18 dof, averaged over {plural(len(seeds), "run")}): '
              f'mean {n["mean"]:.2f}, '
              f'95 % band [{n["band95"][0]:.2f}, {n["band95"][1]:.2f}], '
              f'{100 * n["fraction_in_band"]:.0f} % of instants in band; NIS '
              + ', '.join(f'{k} {v:.2f}' for k, v in s['nis'].items())
              + f'; resets {s["resets"]}; replay {s["replay_speed"]:.1f}x real time')
    print(NEES_LEGEND)
    for mode in MODES:
        pct = summary['modes'][mode]['paper_percentile']
        print(f"{mode:8} the paper's value is above this percent of our seeds: "
              + ', '.join(f'{k} {v:.0f} %' for k, v in pct.items()))
    if args.bound:
        print(_format_bound(summary))
    for p in summary.get('plots', []):
        print(f'figure: {p}')
    return 0


def _add_bound(summary: dict[str, Any], runs: list[dict[str, Any]]) -> None:
    """Put the bound over the seeds and each mode's efficiency beside its ``rms``."""
    from ..bound import BOUND_KEYS

    root = {kind: {k: float(np.sqrt(np.mean([r['bound'][kind][k] for r in runs])))
                   for k in BOUND_KEYS}
            for kind in runs[0]['bound']}
    # not a bound: what the linearised filter of our tuning would achieve (known mode)
    tuned = root.pop('tuned', None)
    bound = root
    if tuned is not None:
        summary['modes']['known']['linearised_filter_rms'] = tuned
    for mode in MODES:
        s = summary['modes'][mode]
        s['bound'] = bound
        # our RMS as the root of the mean square over the seeds, like the bound
        s['efficiency'] = {k: float(np.sqrt(np.mean(np.square(s['rms'][k]['per_seed'])))
                                    / bound['filtering'][k]) for k in BOUND_KEYS}


def _format_bound(summary: dict[str, Any]) -> str:
    """Format the bound and the efficiencies as a table."""
    from ..bound import BOUND_KEYS
    from ..report import COLUMN_LABELS

    known = summary['modes']['known']
    rows = [('filtering bound', known['bound']['filtering']),
            ('smoothing bound (RTS)', known['bound']['smoothing'])]
    if 'lagged' in known['bound']:
        rows.append(('bound over the fusion lag', known['bound']['lagged']))
    rows += [(f'{mode}: RMS / filtering bound', summary['modes'][mode]['efficiency'])
             for mode in MODES]
    if 'linearised_filter_rms' in known:
        rows.append(('linearised filter / bound', {
            k: known['linearised_filter_rms'][k] / known['bound']['filtering'][k]
            for k in BOUND_KEYS}))
    lines = ['posterior Cramer-Rao bound, platform motion known (root mean square over the '
             'run and the seeds; RMS as the root mean square over the seeds):',
             f'{"":30}' + ''.join(f'{COLUMN_LABELS[k]:>12}' for k in BOUND_KEYS)]
    lines += [f'{label:30}' + ''.join(f'{values[k]:>12.4f}' for k in BOUND_KEYS)
              for label, values in rows]
    return '\n'.join(lines)
