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
assumes sigma, the seed drew up to sigma) from what the SR-UKF itself costs. With
``--tuning-costs`` it also gets ``linearised_matched_rms``: the same filter with one of its
assumptions at a time as the seed drew it (``process_noise``, ``measurement_noise``,
``start_velocity``, ``start_acceleration``, ``bias_prior``, ``bias_walk``:
:func:`tethered_ukf.bound.matched_tuning`) and with ``all`` of them, which is the bound:
what each assumption costs, cell by cell.

``--faults`` runs the fault-injection suite instead (:mod:`tethered_ukf.commands.faults`).

A scenario that closes the loop on the estimate (experiment 2, ``feedback: estimate``),
or any ``--feedback``, runs the closed loop instead (:mod:`tethered_ukf.closed_loop`):
simulator, estimator (platform motion unknown) and tether controller in one process, no
bag, once flying on the estimate and once on the truth (``--feedback both``, the default),
scored against the paper's Table III in the same layout, plus the tether's verticality.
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

from .processes import worker_context
from ..cli import CommandError

MODES = ('known', 'unknown')
#: ``--feedback`` choices of the closed loop, and the runs each makes.
FEEDBACK_RUNS = {'estimate': ('estimate',), 'truth': ('truth',), 'both': ('estimate', 'truth')}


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
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='estimator parameter override, after --config (repeatable)')
    parser.add_argument('--ideal-sensors', action='store_true',
                        help='simulate noise-free, bias-free sensors')
    parser.add_argument('--sim-config', type=Path, metavar='FILE',
                        help='simulator parameter file, passed to simulate --config (for '
                             'example config/sim_realistic_timing.yaml)')
    parser.add_argument('--sim-set', action='append', default=[], metavar='NAME=VALUE',
                        help='simulator parameter override, passed to simulate --set')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--plots', type=Path,
                        help='write Figs. 3, 4, 7 (experiment 2: Figs. 5, 6 and the tether '
                             'inclination) of the first seed to this directory')
    parser.add_argument('--feedback', choices=tuple(FEEDBACK_RUNS), default=None,
                        help='close the loop (a tether_vertical scenario, experiment 2): '
                             'the controller flies on the estimate, the truth, or both, '
                             'one run each (default for experiment2: both)')
    parser.add_argument('--bound', action='store_true',
                        help='also compute the posterior Cramer-Rao bound (platform motion '
                             'known) and the efficiency, RMS / bound, per cell; with --faults, '
                             "the bound's own recovery after a restart for the faults that "
                             'reset the filter (an IMU outage)')
    parser.add_argument('--tuning-costs', action='store_true',
                        help='with --bound: also the linearised filter with each of its '
                             'assumptions (noise, start, biases) set alone to what the '
                             'seed drew, and with all of them (the bound itself)')
    parser.add_argument('--faults', action='store_true',
                        help='run the fault-injection suite: one clean run and one run per '
                             'fault of tethered_ukf/sim/faults.py per seed')
    parser.add_argument('--fault', action='append', default=[], metavar='NAME',
                        help='with --faults: only this fault (repeatable; default all)')
    parser.add_argument('--fault-start', type=float, default=None, metavar='S',
                        help='with --faults: start every fault at S s (default: 32 s, the '
                             'stuck encoder 24.5 s, during a platform move)')


def simulate_seed(scenario: str, seed: int, ideal: bool, sim_set: list[str],
                  duration_s: float | None, out: str, sim_config: str | None = None) -> str:
    """Simulate one seed into the bag directory ``out`` (``tethered-ukf simulate``)."""
    from ..cli import main as cli_main

    args = ['simulate', '--scenario', scenario, '--seed', str(seed), '--out', out, '--quiet']
    args += ['--config', sim_config] if sim_config else []
    args += ['--ideal-sensors'] if ideal else []
    for item in sim_set:
        args += ['--set', item]
    if duration_s is not None:
        args += ['--duration', repr(duration_s)]
    if cli_main(args) != 0:
        raise RuntimeError(f'simulate failed for seed {seed}')
    return out


def seed_scores(result: Any) -> dict[str, Any]:
    """
    Score one seed's estimates against its truth: what :func:`run` averages over seeds.

    Parameters
    ----------
    result
        A :class:`~tethered_ukf.replay.ReplayResult` with truth and estimates.

    Returns
    -------
    dict
        ``rms`` (Table II keys), ``nees`` (per paired estimate), ``nis`` (per sensor, every
        fused step), ``speed``, ``resets`` and ``step_ms`` (mean tick time).

    """
    from ..evaluation import nees, rms_errors, SENSORS

    series, truth = result.series, result.truth
    _, values = nees(series, truth)
    return {'rms': rms_errors(series, truth), 'nees': values,
            'nis': {s: series.nis[series.fused_rows(s), k] for k, s in enumerate(SENSORS)},
            'speed': result.speed, 'resets': result.counts.get('resets', 0),
            'step_ms': float(series.step_time_s.mean() * 1e3)}


def closed_loop_seed(scenario: str, seed: int, config: str | None, ideal: bool,
                     sim_set: list[str], duration_s: float | None,
                     feedbacks: tuple[str, ...], plots: str | None = None,
                     sim_config: str | None = None,
                     overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    Fly one seed closed loop on each feedback; return the scores (platform motion unknown).

    Returns
    -------
    dict
        ``seed`` and, per feedback, ``{'unknown': seed_scores(...) plus 'verticality',
        'held_steps' and 'feedback_age_s' (the largest)}``; ``plots``, the figures of
        :func:`tethered_ukf.closed_loop_plots.closed_loop_figures` written to ``plots``.

    """
    from threadpoolctl import threadpool_limits

    from ..closed_loop import run_closed_loop
    from ..estimator import EstimatorSettings
    from ..sim.command import parse_overrides
    from ..sim.parameters import load_scenario_parameters, load_sim_parameters
    from ..sim.scenario import Scenario

    params = load_sim_parameters(sim_config, parse_overrides(sim_set, '--sim-set'), '--sim-set')
    length = {} if duration_s is None else {'duration_s': duration_s}
    scenario_obj = Scenario.from_parameters(load_scenario_parameters(scenario, length))
    settings = EstimatorSettings.load(config, {**(overrides or {}), 'platform_motion': 'unknown'})
    out: dict[str, Any] = {'seed': seed}
    results = {}
    with threadpool_limits(limits=1):
        for feedback in feedbacks:
            r = run_closed_loop(params, scenario_obj, settings, seed=seed, feedback=feedback,
                                ideal_sensors=True if ideal else None)
            scores = seed_scores(r.as_replay_result())
            scores['verticality'] = r.verticality
            scores['held_steps'] = int(r.counts.get('held_steps', 0))
            ages = r.feedback_age_s
            scores['feedback_age_s'] = float(ages.max()) if len(ages) else None
            out[feedback] = {'unknown': scores}
            results[feedback] = r
    if plots:
        from ..closed_loop_plots import closed_loop_figures
        from ..plots import scenario_markers
        markers = scenario_markers(load_scenario_parameters(scenario, length))
        out['plots'] = [str(p) for p in closed_loop_figures(results, plots, markers=markers)]
    return out


def evaluate_seed(scenario: str, seed: int, config: str | None, ideal: bool,
                  sim_set: list[str], plots: str | None,
                  duration_s: float | None = None,
                  sim_config: str | None = None,
                  overrides: dict[str, Any] | None = None,
                  bound: bool = False, tuning_costs: bool = False) -> dict[str, Any]:
    """
    Simulate one seed and replay it in both platform modes; return the scores.

    With ``bound``, ``out['bound']`` holds the mean over the run of the bound's variances
    (:meth:`tethered_ukf.bound.Bound.mean_square`); with ``tuning_costs`` too, those of
    the linearised filter with each assumption matched (``tuned:<assumption>``).
    """
    from threadpoolctl import threadpool_limits

    from ..estimator import EstimatorSettings
    from ..replay import replay

    with tempfile.TemporaryDirectory(prefix='tethered_ukf_eval_') as tmp, \
            threadpool_limits(limits=1):
        bag_dir = Path(simulate_seed(scenario, seed, ideal, sim_set, duration_s,
                                     str(Path(tmp) / f'seed{seed}'), sim_config))
        out: dict[str, Any] = {'seed': seed}
        results = {}
        for mode in MODES:
            settings = EstimatorSettings.load(config, {**(overrides or {}),
                                                       'platform_motion': mode})
            result = replay(bag_dir, settings)
            if result.truth is None or result.series is None:
                raise RuntimeError(f'seed {seed}: the replay produced no scored estimates')
            out[mode] = seed_scores(result)
            results[mode] = result
        if bound:
            from ..bound import FilterTuning, pcrb, trajectory_from_bag, TUNING_ASSUMPTIONS
            from ..replay import input_topics

            # the linearised filter of the settings the known mode ran, started as it was
            settings = EstimatorSettings.load(config, {**(overrides or {}),
                                                       'platform_motion': 'known'})
            # the bound's tuned filter starts once: as the run's first start did
            first = next((e.message for e in results['known'].events
                          if e.message.startswith('initialised')), '')
            at_rest = '; at rest: ' in first
            lag_steps = round(settings.fusion_lag_s * settings.rate_hz)
            out['bound'] = pcrb(trajectory_from_bag(bag_dir, input_topics(settings)),
                                lag_steps, FilterTuning.from_settings(settings, at_rest),
                                TUNING_ASSUMPTIONS + ('all',) if tuning_costs else ()
                                ).mean_square()
        if plots:
            from ..plots import experiment_figures, scenario_markers
            from ..sim.parameters import load_scenario_parameters
            markers = scenario_markers(load_scenario_parameters(scenario))
            out['plots'] = [str(p) for p in experiment_figures(results, plots, markers)]
    return out


def _check_inputs(args: argparse.Namespace) -> dict[str, Any]:
    """Refuse, before any seed runs, what every seed's simulation would refuse."""
    from ..config import ConfigError, ESTIMATOR_PARAMS, load_parameters, parse_assignments
    from ..settings import EstimatorSettings
    from ..sim.command import parse_overrides
    from ..sim.parameters import load_scenario_parameters, load_sim_parameters

    overrides = parse_overrides(args.sim_set, '--sim-set', {'duration_s': '--duration',
                                                            'feedback': '--feedback'})
    duration = {} if args.duration is None else {'duration_s': args.duration}
    try:
        args.estimator_overrides = parse_assignments(args.set)
        # the conversion too (the magnetic model refuses a date outside its lifespan)
        EstimatorSettings.from_parameters(load_parameters(
            ESTIMATOR_PARAMS, args.config, 'estimator_node', args.estimator_overrides, '--set'))
        load_sim_parameters(args.sim_config, overrides, '--sim-set')
        scenario = load_scenario_parameters(args.scenario, duration, '--duration')
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    closed = scenario['feedback'] == 'estimate' or args.feedback is not None
    if closed and scenario['reference'] != 'tether_vertical':
        raise CommandError(f'--feedback closes the loop with the tether controller, which '
                           f'keeps the tether vertical; scenario {scenario["name"]!r} has '
                           f'reference {scenario["reference"]!r} (use experiment2, or a '
                           'scenario with reference: tether_vertical)')
    if closed and args.faults:
        raise CommandError('--faults runs the open-loop fault suite; it does not take '
                           '--feedback or a closed-loop scenario (feedback: estimate)')
    return scenario


def _mode_summary(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Average one mode's seed scores (:func:`seed_scores`): RMS, NEES, NIS, resets, speed."""
    from ..evaluation import nees_band, RMS_KEYS

    table = np.array([[r['rms'][k] for k in RMS_KEYS] for r in per_seed])
    n = min(len(r['nees']) for r in per_seed)
    nees_avg = np.mean([r['nees'][:n] for r in per_seed], axis=0)
    lo, hi = nees_band(len(per_seed))
    # Every fused step's NIS, seed after seed, per sensor (the sensors that were fused).
    nis = {s: np.concatenate([r['nis'][s] for r in per_seed]) for s in per_seed[0]['nis']}
    nis = {s: v for s, v in nis.items() if len(v)}
    return {
        # per_seed: each seed's RMS, in the order of summary['seeds'].
        'rms': {k: {'mean': float(table[:, i].mean()), 'std': float(table[:, i].std()),
                    'per_seed': [float(v) for v in table[:, i]]}
                for i, k in enumerate(RMS_KEYS)},
        'nees': {'mean': float(nees_avg.mean()), 'band95': [lo, hi],
                 'fraction_in_band': float(np.mean((nees_avg >= lo) & (nees_avg <= hi))),
                 'per_seed_mean': [float(np.mean(r['nees'])) for r in per_seed]},
        'nis': {s: float(np.mean(v)) for s, v in nis.items()},
        'resets': int(sum(r['resets'] for r in per_seed)),
        'replay_speed': float(np.mean([r['speed'] for r in per_seed])),
        'step_ms': float(np.mean([r['step_ms'] for r in per_seed])),
    }


def _verticality_summary(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Gather the seeds' tether verticality (:func:`tethered_ukf.closed_loop.verticality`)."""
    v = [r['verticality'] for r in per_seed]
    rms = np.array([x['rms_inclination_deg'] for x in v])
    worst = np.array([x['max_inclination_deg'] for x in v])
    moves = v[0]['move_times_s']
    settle = [[x['settle_s'][k] for x in v] for k in range(len(moves))]
    return {
        'threshold_deg': v[0]['threshold_deg'],
        'rms_inclination_deg': {'mean': float(rms.mean()), 'std': float(rms.std()),
                                'per_seed': rms.tolist()},
        'max_inclination_deg': {'max': float(worst.max()), 'mean': float(worst.mean()),
                                'per_seed': worst.tolist()},
        'move_times_s': moves,
        # Per move: the slowest seed (None when a seed never got back under the threshold).
        'settle_s': {'worst': [None if None in k else max(k) for k in settle],
                     'mean': [None if None in k else float(np.mean(k)) for k in settle],
                     'per_seed': settle},
        'rms_length_error_m': float(np.mean([x['rms_length_error_m'] for x in v])),
        'max_length_error_m': float(max(x['max_length_error_m'] for x in v)),
        'stable_seeds': int(sum(bool(x['stable']) for x in v)),
        'held_steps': int(sum(r['held_steps'] for r in per_seed)),
        'max_feedback_age_s': max((r['feedback_age_s'] for r in per_seed
                                   if r['feedback_age_s'] is not None), default=None),
    }


def _monte_carlo(args: argparse.Namespace, seeds: list[int], worker: Any,
                 extra: tuple[Any, ...], **keywords: Any) -> list[dict[str, Any]]:
    """Run ``worker(scenario, seed, *extra, plots=..., **keywords)`` per seed, in processes."""
    from tqdm import tqdm

    runs: list[dict[str, Any]] = []
    # The bar goes to stderr even with --json (stdout holds only the JSON): a run takes
    # minutes and must not look hung.
    with ProcessPoolExecutor(max_workers=min(args.jobs, len(seeds)),
                             mp_context=worker_context()) as pool, \
            tqdm(total=len(seeds), unit='seed', desc='evaluate', file=sys.stderr,
                 disable=False, leave=False) as bar:
        futures = [pool.submit(worker, args.scenario, seed, *extra,
                               plots=str(args.plots) if args.plots and i == 0 else None,
                               **keywords)
                   for i, seed in enumerate(seeds)]
        for future in as_completed(futures):
            try:
                runs.append(future.result())
            except Exception as exc:  # noqa: B902  report any worker failure, by seed
                raise CommandError(f'a seed failed: {exc}') from exc
            bar.update(1)
    runs.sort(key=lambda r: r['seed'])
    return runs


def _heading(args: argparse.Namespace, seeds: list[int], run: str = '') -> str:
    """Return the table's first line: scenario, seeds, what was run, what the cells are."""
    from ..report import plural

    span = f'seed {seeds[0]}' if len(seeds) == 1 else f'seeds {seeds[0]}..{seeds[-1]}'
    what = ('the RMS errors' if len(seeds) == 1
            else 'mean ± standard deviation over the seeds of the RMS errors')
    return (f'{args.scenario}: {plural(len(seeds), "seed")} ({span}){run}'
            f'{", ideal sensors" if args.ideal_sensors else ""}; {what}')


def _nees_line(label: str, s: dict[str, Any], seeds: int, what: str) -> str:
    from ..report import plural

    n = s['nees']
    return (f'{label:8} NEES (18 dof, averaged over {plural(seeds, "run")}): '
            f'mean {n["mean"]:.2f}, '
            f'95 % band [{n["band95"][0]:.2f}, {n["band95"][1]:.2f}], '
            f'{100 * n["fraction_in_band"]:.0f} % of instants in band; NIS '
            + ', '.join(f'{k} {v:.2f}' for k, v in s['nis'].items())
            + f'; resets {s["resets"]}; {what} {s["replay_speed"]:.1f}x real time')


def run(args: argparse.Namespace) -> int:
    """Run the Monte Carlo and print the table."""
    try:
        seeds = parse_seeds(args.seeds or (['1'] if args.faults else ['20']))
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.jobs < 1:
        raise CommandError('--jobs must be at least 1')
    if not args.faults and (args.fault or args.fault_start is not None):
        raise CommandError('--fault and --fault-start need --faults')
    if args.tuning_costs and not args.bound:
        raise CommandError('--tuning-costs needs --bound')
    if args.bound and args.ideal_sensors:
        raise CommandError('--bound is not available with --ideal-sensors '
                           '(noise-free sensors have no bound)')
    if args.tuning_costs and args.faults:
        raise CommandError('--tuning-costs is not available with --faults')
    scenario = _check_inputs(args)
    if args.faults:
        if args.plots:
            raise CommandError('--plots is not available with --faults')
        from .faults import run_faults
        return run_faults(args, seeds, float(scenario['duration_s']))
    if scenario['feedback'] == 'estimate' or args.feedback is not None:
        if args.bound:
            raise CommandError('--bound is not available for the closed loop (experiment 2): '
                               'the bound is that of experiment 1, platform motion known')
        return _run_closed_loop(args, seeds)
    from ..evaluation import PAPER_TABLE_II, RMS_KEYS
    from ..report import format_table, NEES_LEGEND

    config = str(args.config) if args.config else None
    sim_config = str(args.sim_config) if args.sim_config else None
    runs = _monte_carlo(args, seeds, evaluate_seed, (config, args.ideal_sensors, args.sim_set),
                        duration_s=args.duration, sim_config=sim_config,
                        overrides=args.estimator_overrides, bound=args.bound,
                        tuning_costs=args.tuning_costs)
    summary: dict[str, Any] = {'scenario': args.scenario, 'seeds': seeds,
                               'duration_s': args.duration, 'sim_config': sim_config,
                               'estimator_overrides': args.estimator_overrides,
                               'ideal_sensors': args.ideal_sensors, 'modes': {}}
    for mode in MODES:
        summary['modes'][mode] = _mode_summary([r[mode] for r in runs])
        table = np.array([[r[mode]['rms'][k] for k in RMS_KEYS] for r in runs])
        # where the paper's one run falls among our seeds: the percent of our seeds with a
        # smaller RMS (100: it is above every one)
        summary['modes'][mode]['paper_percentile'] = {
            k: float(100.0 * np.mean(table[:, i] < PAPER_TABLE_II[mode][k]))
            for i, k in enumerate(RMS_KEYS)}
    if args.bound:
        _add_bound(summary, runs)
    summary['paper'] = PAPER_TABLE_II
    if args.plots:
        summary['plots'] = runs[0].get('plots', [])
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(_heading(args, seeds))
    print(format_table([(f'platform motion {m}', m, summary['modes'][m]['rms'])
                        for m in MODES]))
    for mode in MODES:
        print(_nees_line(mode, summary['modes'][mode], len(seeds), 'replay'))
    for mode in MODES if len(seeds) > 1 else ():
        pct = summary['modes'][mode]['paper_percentile']
        print(f"{mode:8} the paper's value is above this percent of our seeds: "
              + ', '.join(f'{k} {v:.0f} %' for k, v in pct.items()))
    print(NEES_LEGEND)
    if args.bound:
        print(_format_bound(summary))
    for p in summary.get('plots', []):
        print(f'figure: {p}')
    return 0


def _run_closed_loop(args: argparse.Namespace, seeds: list[int]) -> int:
    """Experiment 2: the closed loop per seed and feedback, against Table III."""
    from ..evaluation import PAPER_TABLE_III
    from ..report import format_table, NEES_LEGEND

    feedbacks = FEEDBACK_RUNS[args.feedback or 'both']
    config = str(args.config) if args.config else None
    runs = _monte_carlo(args, seeds, closed_loop_seed,
                        (config, args.ideal_sensors, args.sim_set, args.duration, feedbacks),
                        sim_config=str(args.sim_config) if args.sim_config else None,
                        overrides=args.estimator_overrides)
    blocks = {}
    for feedback in feedbacks:
        per_seed = [r[feedback]['unknown'] for r in runs]
        block = _mode_summary(per_seed)
        block['verticality'] = _verticality_summary(per_seed)
        blocks[feedback] = block
    # The layout of experiment 1, mode unknown: the first feedback's run (the estimate's
    # unless only truth was asked for); the truth feedback's beside it.
    summary: dict[str, Any] = {'scenario': args.scenario, 'seeds': seeds,
                               'duration_s': args.duration,
                               'ideal_sensors': args.ideal_sensors, 'feedback': feedbacks[0],
                               'modes': {'unknown': blocks[feedbacks[0]]}}
    if len(feedbacks) > 1:
        summary['truth_feedback'] = {'modes': {'unknown': blocks['truth']}}
    summary['paper'] = PAPER_TABLE_III
    if args.plots:
        summary['plots'] = runs[0].get('plots', [])
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(_heading(args, seeds, ', closed loop, platform motion unknown'))
    print(format_table([(f'{f} feedback', 'unknown', blocks[f]['rms']) for f in feedbacks],
                       PAPER_TABLE_III, 'Table III'))
    for f in feedbacks:
        print(_nees_line(f, blocks[f], len(seeds), 'closed loop'))
    print(NEES_LEGEND)
    for f in feedbacks:
        v = blocks[f]['verticality']
        settle = ', '.join(
            f'{t:g} s: ' + ('not back' if w is None else f'{w:.2f} s')
            for t, w in zip(v['move_times_s'], v['settle_s']['worst']))
        print(f'{f:8} tether inclination from the vertical: RMS '
              f'{v["rms_inclination_deg"]["mean"]:.3f} deg (mean over seeds), worst '
              f'{v["max_inclination_deg"]["max"]:.2f} deg; back under '
              f'{v["threshold_deg"]:g} deg after the move at (slowest seed) {settle}; '
              f'length error RMS {v["rms_length_error_m"]:.3f} m, worst '
              f'{v["max_length_error_m"]:.3f} m; stable in {v["stable_seeds"]}/{len(seeds)} '
              'seeds')
    for p in summary.get('plots', []):
        print(f'figure: {p}')
    return 0


def _add_bound(summary: dict[str, Any], runs: list[dict[str, Any]]) -> None:
    """Put the bound over the seeds and each mode's efficiency beside its ``rms``."""
    from ..bound import BOUND_KEYS

    root = {kind: {k: float(np.sqrt(np.mean([r['bound'][kind][k] for r in runs])))
                   for k in BOUND_KEYS}
            for kind in runs[0]['bound']}
    # not a bound: what the linearised filter of our tuning would achieve (known mode),
    # and with one assumption of it at a time as the seeds drew (--tuning-costs)
    tuned = root.pop('tuned', None)
    matched = {kind.split(':', 1)[1]: root.pop(kind) for kind in list(root)
               if kind.startswith('tuned:')}
    bound = root
    if tuned is not None:
        summary['modes']['known']['linearised_filter_rms'] = tuned
    if matched:
        summary['modes']['known']['linearised_matched_rms'] = matched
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
    for name, rms in known.get('linearised_matched_rms', {}).items():
        rows.append((f'  {name.replace("_", " ")} as drawn', {
            k: rms[k] / known['bound']['filtering'][k] for k in BOUND_KEYS}))
    lines = ['posterior Cramer-Rao bound, platform motion known (root mean square over the '
             'run and the seeds; RMS as the root mean square over the seeds):',
             f'{"":30}' + ''.join(f'{COLUMN_LABELS[k]:>12}' for k in BOUND_KEYS)]
    lines += [f'{label:30}' + ''.join(f'{values[k]:>12.4f}' for k in BOUND_KEYS)
              for label, values in rows]
    return '\n'.join(lines)
