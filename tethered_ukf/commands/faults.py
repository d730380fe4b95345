"""
``tethered-ukf evaluate --faults``: the fault-injection suite.

For each seed the scenario is simulated once into a bag; that bag is replayed clean and
once per fault of the table (:mod:`tethered_ukf.sim.faults`), each replay a task of a
process pool. Per fault and seed it measures:

* ``rejected``: samples the faulted run rejected beyond the clean run's, by sensor and
  reason (the replay's counters are totals, not timed);
* ``max_error``: the largest ``|error|`` per variable over the report window
  ``[start, end + fusion lag]`` (the filter fuses a sample the lag after its stamp; the
  published estimate is carried over it by the IMU);
* ``max_error_after``: the same over ``[end + fusion lag, end + 5 s]``, the span the
  recovery target allows;
* ``recovery_s``: from the fault's end until the RMS error of every variable over 1 s is
  within 2x the clean run's over the same instants
  (:func:`tethered_ukf.fault_scores.recovery_time_s`), null when it never is: the fault's
  effect gone, the run back on the clean run's track (the target's measure);
* ``recovery_nominal_s``: the same against 2x the clean run's RMS over the whole flight
  (its estimates after initialising): back at nominal accuracy. For a slowly varying error
  the clean run's RMS over 1 s can be a small fraction of its flight's (roll on seed 4 at
  34-44 s: 0.004-0.02 deg against 0.059 deg), and a faulted run 0.02 deg off it, half a
  sigma, has not recovered by the first measure; by this one it has;
* ``reported``: whether, in the report window, an estimate had ``health`` other than
  ``ok``, or an event of level warn/error was emitted that the clean run did not emit, or
  (untimed) the faulted sensor had rejections the clean run did not; ``reported_by``
  says which, ``first_report_s`` when (from the start) for the timed ones;
* ``ok_beyond_3sigma_s``: from the fault's start to the end of the run, the time with
  health ``ok`` while some variable's error is beyond 3 sigma (initialisation excluded),
  beside the clean run's over the same span;
* with ``--bound``, for a fault that resets the filter (an IMU outage): ``bound_recovery_s``,
  the recovery of the bound itself, a restart at the fault's end against the run without
  it (:mod:`tethered_ukf.restart_bound`): how soon any restarted estimator could be back,
  in expectation, against which one seed's ``recovery_s`` compares.

A replay has no wall clock: a stream that stops is noticed only by the next estimate,
and during an IMU gap there is no estimate at all, so an IMU gap is reported, if at all,
when the IMU returns.
"""

from __future__ import annotations

import argparse
from collections import Counter
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
import json
import math
from pathlib import Path
import shutil
import sys
import tempfile
from typing import Any

import numpy as np

from .evaluate import simulate_seed
from .processes import worker_context
from ..cli import CommandError

#: The suite's targets.
TARGETS = {'recovery_s': 5.0, 'recovery_factor': 2.0, 'sustain_s': 1.0,
           'ok_beyond_3sigma_s': 0.0}
_UNITS = {'q1': 'deg', 'q2': 'deg', 'q3': 'm', 'roll': 'deg', 'pitch': 'deg', 'yaw': 'deg'}


def _settings(config: str | None, overrides: dict[str, Any] | None = None):
    from ..estimator import EstimatorSettings
    return EstimatorSettings.load(config, overrides)


def replay_run(bag_dir: str, fault: Any, config: str | None, work_dir: str,
               overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    Replay ``bag_dir`` clean (``fault`` None) or with ``fault`` injected; return its series.

    The faulted copy is written under ``work_dir`` and removed after the replay.
    """
    from ..bag import BagReader, TYPESTORE
    from ..fault_scores import error_series
    from ..replay import input_topics, replay
    from ..sim.faults import inject

    settings = _settings(config, overrides)
    topics = input_topics(settings)
    path = Path(bag_dir)
    injection = None
    if fault is not None:
        path = Path(work_dir) / f'{Path(bag_dir).name}_{fault.name}'
        injection = inject(bag_dir, path, fault, topics,
                           settings.parameters['encoder_joint_names'])
        t0_s = injection.t0_s
    else:
        with BagReader(bag_dir) as reader:
            _, _, msgtype, data = next(reader.raw_messages([topics['imu']]))
            stamp = TYPESTORE.deserialize_cdr(data, msgtype).header.stamp
            t0_s = (int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)) / 1e9
    try:
        result = replay(path, settings, keep_estimates=True)   # 50 s runs: 30 MB
    finally:
        if fault is not None:
            shutil.rmtree(path, ignore_errors=True)
    if result.truth is None:
        raise RuntimeError(f'{bag_dir}: the bag has no simulator truth to score against')
    stamps = np.array([e.stamp_s for e in result.estimates], dtype=float)
    if fault is not None:
        stamps = fault.true_stamps(stamps)
    series = error_series(result.estimates, result.truth, stamps)
    return {'t0_s': t0_s, 'series': series,
            'rejected': dict(result.rejected), 'counts': dict(result.counts),
            'events': [(e.stamp_s, e.level, e.message) for e in result.events],
            'estimates': len(result.estimates), 'wall_s': result.wall_s,
            'injection': None if injection is None else
            {'changed': injection.changed, 'dropped': injection.dropped},
            'fusion_lag_s': settings.fusion_lag_s}


def restart_recovery(bag_dir: str, restart_s: float, config: str | None,
                     overrides: dict[str, Any] | None = None) -> float | None:
    """Return the bound's recovery after a restart at ``restart_s`` (s after the start)."""
    from threadpoolctl import threadpool_limits

    from ..bound import trajectory_from_bag
    from ..replay import input_topics
    from ..restart_bound import bound_recovery_s, restart_bound

    settings = _settings(config, {**(overrides or {}), 'platform_motion': 'known'})
    with threadpool_limits(limits=1):
        t = trajectory_from_bag(bag_dir, input_topics(settings))
        full, restart = restart_bound(t, restart_s,
                                      float(settings.parameters['initial.velocity_m_s']))
    return bound_recovery_s(full, restart, TARGETS['recovery_factor'], TARGETS['sustain_s'])


def _resets(fault: Any) -> bool:
    """Whether ``fault`` resets the filter: an IMU outage beyond the largest gap held."""
    return fault.kind == 'drop' and 'imu' in fault.sensors


def _convert(values: np.ndarray | None) -> dict[str, float] | None:
    """Radians to degrees for the angles; keyed by variable."""
    from ..fault_scores import ERROR_KEYS
    if values is None:
        return None
    return {k: float(v) * (1.0 if _UNITS[k] == 'm' else 180.0 / math.pi)
            for k, v in zip(ERROR_KEYS, values)}


def score_fault(fault: Any, clean: dict[str, Any], run: dict[str, Any]) -> dict[str, Any]:
    """Score one faulted run against its clean run (see the module notes)."""
    from ..fault_scores import (align, ERROR_KEYS, max_abs_error, ok_beyond_sigma_s,
                                recovery_time_s)

    t0 = clean['t0_s']
    start, end = t0 + fault.start_s, t0 + fault.end_s
    report_end = end + run['fusion_lag_s']
    s, c = run['series'], clean['series']
    # Rejections beyond the clean run's.
    extra = Counter(run['rejected'])
    extra.subtract(Counter(clean['rejected']))
    rejected = {f'{k[0]}: {k[1]}': int(n) for k, n in sorted(extra.items()) if n > 0}
    by_sensor = sum(n for k, n in extra.items() if n > 0 and k[0] in fault.sensors)
    # Events the clean run did not emit; after a time jump they are in the new time base.
    new_events = Counter(run['events'])
    new_events.subtract(Counter(clean['events']))
    shift = float(fault.params.get('shift_s', 0.0)) if fault.kind == 'time_jump' else 0.0
    events = sorted((stamp - shift, level, message)
                    for (stamp, level, message), n in new_events.items() if n > 0
                    for _ in range(n))
    warn_events = [e for e in events
                   if e[1] in ('warn', 'error') and start - 1e-9 <= e[0] <= report_end + 1e-9]
    in_window = (s.stamp_s >= start - 1e-9) & (s.stamp_s <= report_end + 1e-9)
    flagged = np.flatnonzero(in_window & (s.health != 'ok'))
    reported_by = []
    first = []
    if len(flagged):
        reported_by.append('health')
        first.append(s.stamp_s[flagged[0]] - start)
    if warn_events:
        reported_by.append('event')
        first.append(warn_events[0][0] - start)
    if by_sensor:
        reported_by.append('rejections')
    reasons = sorted({r for i in flagged for r in s.reasons[i]})
    # Recovery: the faulted errors at the clean run's instants (NaN where it published
    # nothing), against the clean errors there.
    fault_error = align(c.stamp_s, s.stamp_s, s.error)
    recovery = recovery_time_s(c.stamp_s, fault_error, c.error, end, TARGETS['recovery_factor'],
                               TARGETS['sustain_s'])
    by_variable = {k: recovery_time_s(c.stamp_s, fault_error[:, i], c.error[:, i], end,
                                      TARGETS['recovery_factor'], TARGETS['sustain_s'])
                   for i, k in enumerate(ERROR_KEYS)}
    settled = c.error[~c.initialising]
    nominal = np.sqrt(np.mean(settled ** 2, axis=0)) if len(settled) else np.zeros(6)
    recovery_nominal = recovery_time_s(c.stamp_s, fault_error,
                                       np.broadcast_to(nominal, c.error.shape), end,
                                       TARGETS['recovery_factor'], TARGETS['sustain_s'])
    ok_beyond = ok_beyond_sigma_s(s.stamp_s, s.error, s.sigma, s.health, s.initialising,
                                  since_s=start)
    clean_ok_beyond = ok_beyond_sigma_s(c.stamp_s, c.error, c.sigma, c.health,
                                        c.initialising, since_s=start)
    out = {
        'rejected': rejected, 'rejected_total': int(sum(rejected.values())),
        'rejected_faulted_sensor': int(by_sensor),
        'max_error': _convert(max_abs_error(s.stamp_s, s.error, start, report_end)),
        # The peak over the recovery target's span after it: a fault that lasts one sample,
        # or resets the filter, shows its cost here.
        'max_error_after': _convert(max_abs_error(s.stamp_s, s.error, report_end,
                                                  end + TARGETS['recovery_s'])),
        'recovery_s': recovery, 'recovery_s_by_variable': by_variable,
        'recovery_nominal_s': recovery_nominal,
        'reported': bool(reported_by), 'reported_by': reported_by,
        'first_report_s': float(min(first)) if first else None,
        'health_reasons': reasons,
        'events': [f'{t - t0:.2f} s {level}: {message}' for t, level, message in events],
        'ok_beyond_3sigma_s': ok_beyond, 'clean_ok_beyond_3sigma_s': clean_ok_beyond,
        'resets': int(run['counts'].get('resets', 0)),
        'estimates': run['estimates'], 'injection': run['injection'],
    }
    out['meets_targets'] = _meets(out)
    return out


def _meets(r: dict[str, Any]) -> dict[str, bool]:
    recovered = r['recovery_s'] is not None and r['recovery_s'] <= TARGETS['recovery_s']
    consistent = r['ok_beyond_3sigma_s'] <= TARGETS['ok_beyond_3sigma_s'] + 1e-9
    return {'recovery': recovered, 'reported': r['reported'],
            'ok_beyond_3sigma': consistent, 'all': recovered and r['reported'] and consistent}


def _worst(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Return the worst over the seeds of each figure (the text table shows these)."""
    errors = [r['max_error'] for r in per_seed if r['max_error'] is not None]
    recoveries = [r['recovery_s'] for r in per_seed]
    out = {
        'rejected_total': max(r['rejected_total'] for r in per_seed),
        'max_error': ({k: max(e[k] for e in errors) for k in errors[0]} if errors else None),
        'recovery_s': None if any(v is None for v in recoveries) else max(recoveries),
        'recovery_nominal_s': max(
            (r['recovery_nominal_s'] for r in per_seed), key=lambda v: math.inf if v is None
            else v),
        'reported': all(r['reported'] for r in per_seed),
        'reported_by': sorted({b for r in per_seed for b in r['reported_by']}),
        'first_report_s': max((r['first_report_s'] for r in per_seed
                               if r['first_report_s'] is not None), default=None),
        'ok_beyond_3sigma_s': max(r['ok_beyond_3sigma_s'] for r in per_seed),
    }
    out['meets_targets'] = _meets(out)
    return out


def _clean_summary(clean: dict[str, Any]) -> dict[str, Any]:
    from ..fault_scores import ok_beyond_sigma_s

    c = clean['series']
    rms = np.sqrt(np.mean(c.error ** 2, axis=0))
    return {'rms': _convert(rms),
            'ok_beyond_3sigma_s': ok_beyond_sigma_s(c.stamp_s, c.error, c.sigma, c.health,
                                                    c.initialising),
            'rejected': {f'{k[0]}: {k[1]}': int(n) for k, n in sorted(clean['rejected'].items())},
            'estimates': clean['estimates']}


def _format(summary: dict[str, Any]) -> str:
    from ..report import plural

    seeds = summary['seeds']
    lines = [f'{summary["scenario"]}: {len(summary["faults"])} faults, '
             f'{plural(len(seeds), "seed")} ({", ".join(map(str, seeds))})'
             + ('; each figure the worst over the seeds' if len(seeds) > 1 else '')]
    for entry in summary['clean']:
        rms = ', '.join(f'{k} {v:.3f}' for k, v in entry['rms'].items())
        lines.append(f'clean run, seed {entry["seed"]}: RMS {rms} (deg, q3 m); '
                     f'OK beyond 3 sigma {entry["ok_beyond_3sigma_s"]:.2f} s')
    head = (f'{"fault":23} {"start":>5} {"dur":>5} {"rej":>4}  {"max |error| in the fault":^47}'
            f' {"recover":>8} {"reported (first, from start)":29} {"OK>3sig":>7}  targets')
    sub = (f'{"":23} {"s":>5} {"s":>5} {"":>4}  {"q1":>7}{"q2":>7}{"q3 m":>7}{"roll":>8}'
           f'{"pitch":>8}{"yaw":>8}  {"s":>8} {"":29} {"s":>7}')
    lines += ['', head, sub]
    for f in summary['faults']:
        w = f['worst']
        e = w['max_error']
        err = (f'{"-":>7}{"-":>7}{"-":>7}{"-":>8}{"-":>8}{"-":>8}' if e is None else
               f'{e["q1"]:7.2f}{e["q2"]:7.2f}{e["q3"]:7.3f}{e["roll"]:8.2f}'
               f'{e["pitch"]:8.2f}{e["yaw"]:8.2f}')
        rec = 'never' if w['recovery_s'] is None else f'{w["recovery_s"]:.2f}'
        rep = 'no'
        if w['reported']:
            rep = 'yes: ' + '+'.join(w['reported_by'])
            if w['first_report_s'] is not None:
                rep += f' {w["first_report_s"]:+.2f} s'
        m = w['meets_targets']
        missed = [n for n, k in (('recovery', 'recovery'), ('report', 'reported'),
                                 ('3 sigma', 'ok_beyond_3sigma')) if not m[k]]
        lines.append(f'{f["name"]:23} {f["start_s"]:5.1f} {f["duration_s"]:5.2f} '
                     f'{w["rejected_total"]:4d}  {err}  {rec:>8} {rep:29} '
                     f'{w["ok_beyond_3sigma_s"]:7.2f}  '
                     + ('met' if m['all'] else 'missed: ' + ', '.join(missed)))
    met = sum(f['worst']['meets_targets']['all'] for f in summary['faults'])
    lines += ['', f'{met} of {len(summary["faults"])} faults meet all three targets '
              f'(recovery within {TARGETS["recovery_factor"]:g}x the clean error, '
              f'sustained {TARGETS["sustain_s"]:g} s, within {TARGETS["recovery_s"]:g} s; '
              'reported during the fault; 0 s OK beyond 3 sigma)',
              'max |error| over [start, end + fusion lag], deg except q3 (m); rej: samples '
              'rejected beyond the clean run; reported by health, event (both timed) or '
              'rejections (untimed); OK>3sig: from the start to the end of the run']
    return '\n'.join(lines)


def run_faults(args: argparse.Namespace, seeds: list[int], duration_s: float) -> int:
    """
    Run the suite and print its table (or JSON); ``duration_s`` is the run's length.

    Raises
    ------
    CommandError
        An unknown fault, a fault that ends too late to measure its recovery, a failed run.

    """
    from tqdm import tqdm

    from ..sim.faults import select_faults

    try:
        faults = select_faults(args.fault, args.fault_start)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    for f in faults:
        if f.end_s + TARGETS['sustain_s'] > duration_s:
            raise CommandError(f'fault {f.name} ends at {f.end_s:g} s, too late in a '
                               f'{duration_s:g} s run to measure its recovery (it needs '
                               f'{TARGETS["sustain_s"]:g} s after it); use --fault-start')
    config = str(args.config) if args.config else None
    results: dict[tuple[int, str | None], dict[str, Any]] = {}
    bounded = [f for f in faults if _resets(f)] if getattr(args, 'bound', False) else []
    total = len(seeds) * (2 + len(faults) + len(bounded))
    with tempfile.TemporaryDirectory(prefix='tethered_ukf_faults_') as tmp, \
            ProcessPoolExecutor(max_workers=args.jobs, mp_context=worker_context()) as pool, \
            tqdm(total=total, unit='run', desc='faults', file=sys.stderr, leave=False) as bar:
        tasks = {pool.submit(simulate_seed, args.scenario, seed, args.ideal_sensors,
                             args.sim_set, args.duration, str(Path(tmp) / f'seed{seed}'),
                             str(args.sim_config) if args.sim_config else None):
                 (seed, 'simulate') for seed in seeds}
        pending = set(tasks)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                seed, what = tasks.pop(future)
                try:
                    value = future.result()
                except Exception as exc:  # noqa: B902  report any worker failure, by run
                    raise CommandError(f'seed {seed} {what or "clean"} failed: {exc}') from exc
                bar.update(1)
                if what == 'simulate':
                    for fault in [None] + faults:
                        f = pool.submit(replay_run, value, fault, config, tmp,
                                        args.estimator_overrides)
                        tasks[f] = (seed, None if fault is None else fault.name)
                        pending.add(f)
                    for fault in bounded:
                        f = pool.submit(restart_recovery, value, fault.end_s, config,
                                        args.estimator_overrides)
                        tasks[f] = (seed, f'bound:{fault.name}')
                        pending.add(f)
                else:
                    results[(seed, what)] = value
    summary: dict[str, Any] = {
        'scenario': args.scenario, 'seeds': seeds, 'duration_s': duration_s,
        'platform_motion': _settings(config, args.estimator_overrides).platform_motion,
        'targets': TARGETS,
        'clean': [dict(seed=seed, **_clean_summary(results[(seed, None)])) for seed in seeds],
        'faults': []}
    for fault in faults:
        per_seed = [dict(seed=seed, **score_fault(fault, results[(seed, None)],
                                                  results[(seed, fault.name)]))
                    for seed in seeds]
        if fault in bounded:
            for r in per_seed:
                r['bound_recovery_s'] = results[(r['seed'], f'bound:{fault.name}')]
        summary['faults'].append(dict(**fault.as_dict(), per_seed=per_seed,
                                      worst=_worst(per_seed)))
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(_format(summary))
    return 0
