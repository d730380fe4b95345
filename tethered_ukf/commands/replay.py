"""``tethered-ukf replay BAG``: run the estimator over a bag and write its estimates."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from ..cli import CommandError

# The estimator, scipy and rosbags are imported in run(): ``replay --help`` and usage
# errors need none of them.


#: What the exit status means, for ``--help`` (the README says the same).
EPILOG = ('Exit status: 0 when the bag was replayed; also 0, with a one-line warning on '
          'stderr, when messages were skipped (undecodable or inconsistent) or the file was '
          'truncated and read as far as it goes (the --json summary counts them under '
          '"bag_problems"); 2 for unusable input: no bag, a missing or mistyped topic, '
          'nothing readable.')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``replay`` options."""
    parser.epilog = EPILOG
    parser.add_argument('bag', type=Path, help='rosbag2 directory (MCAP or sqlite3)')
    parser.add_argument('--platform', choices=('known', 'unknown', 'auto'),
                        help='platform motion (default: the configuration, auto)')
    parser.add_argument('--config', type=Path,
                        help='estimator parameter file (default: built-in defaults)')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='estimator parameter override, after --config (repeatable; e.g. '
                             '--set timing.fusion_lag_s=0.1)')
    parser.add_argument('--out', type=Path,
                        help='output bag directory (default: BAG_estimates beside the bag '
                             'directory, never inside it)')
    parser.add_argument('--no-out', action='store_true', help='write no output bag')
    parser.add_argument('--copy-inputs', action='store_true',
                        help='copy the input topics into the output bag too')
    parser.add_argument('--force', action='store_true',
                        help='replace an existing output directory, if it is an earlier '
                             'replay output and holds nothing else')
    parser.add_argument('--json', action='store_true',
                        help='print a machine-readable summary on stdout')
    parser.add_argument('--plots', type=Path, metavar='DIR',
                        help='write figures to this directory: the estimates with their '
                             '±3σ bands, the NIS of each sensor against its χ² bounds with the '
                             'health and events, the step times, and with truth the errors '
                             'inside ±3σ')


def run(args: argparse.Namespace) -> int:
    """Replay the bag and print the summary."""
    if not args.bag.exists():
        # the reader's message, before a second of imports
        raise CommandError(f'no bag at {args.bag}')
    # the parameters checked before the numerical libraries load: a bad value is an
    # instant message
    from ..config import ConfigError, ESTIMATOR_PARAMS, load_parameters, parse_assignments
    from ..output_dirs import default_output, OutputError, prepare_output

    try:
        overrides = parse_assignments(args.set)
        if args.platform:
            overrides['platform_motion'] = args.platform
        values = load_parameters(ESTIMATOR_PARAMS, args.config, 'estimator_node', overrides,
                                 '--set/--platform')
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc)) from None

    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    from ..bag import BagError
    from ..noise_estimation import measured_text
    from ..replay import replay
    from ..replay_diagnostics import verdict
    from ..report import format_table, NEES_LEGEND, score
    from ..settings import EstimatorSettings

    try:
        settings = EstimatorSettings.from_parameters(values)
    except (ConfigError, ValueError) as exc:
        raise CommandError(str(exc)) from None
    out = None
    if not args.no_out:
        try:
            out = prepare_output(args.out or default_output(args.bag, '_estimates'),
                                 force=args.force, command='replay', inputs=[args.bag])
        except OutputError as exc:
            raise CommandError(str(exc)) from None
    try:
        with threadpool_limits(limits=1), tqdm(total=100, unit='%', disable=args.json,
                                               desc='replay', leave=False) as bar:
            # the sigmas only for the figures: 60 MB an hour less without them
            result = replay(args.bag, settings, out=out, copy_inputs=args.copy_inputs,
                            progress=lambda f: bar.update(round(100 * f) - bar.n),
                            keep_sigmas=args.plots is not None)
    except BagError as exc:
        raise CommandError(str(exc)) from None
    if not result.count:
        late = sorted(sensor for (sensor, reason) in result.rejected if reason == 'late')
        hint = (f'; {" and ".join(late)} samples were dropped as late (delivered more than '
                f'timing.fusion_lag_s = {settings.fusion_lag_s:g} s after their stamps): raise '
                'it to the largest delivery delay (--set timing.fusion_lag_s=S)' if late else '')
        raise CommandError(f'{args.bag}: the estimator never started (counts: '
                           f'{dict(result.counts)}, rejected: {dict(result.rejected)}){hint}')
    summary = score(result)
    summary['bag'] = str(args.bag)
    summary['bag_problems'] = result.problems.as_dict()
    if result.problems:
        print(f'tethered-ukf replay: warning: {args.bag}: {result.problems.summary()}',
              file=sys.stderr)
    summary['output'] = str(out) if out else None
    # The node's WARN/ERROR rules over the whole run, in words.
    summary['diagnostics'] = verdict(summary, settings.faults)
    if args.plots is not None:
        from ..plots import replay_figures
        f = settings.faults
        summary['plots'] = [str(p) for p in replay_figures(result, args.plots, integrity={
            'window_s': f.window_s, 'nis_warn': f.nis_warn, 'nis_error': f.nis_error})]
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f'{args.bag}: {summary["estimates"]} estimates over {summary["data_s"]:.1f} s, '
          f'platform motion {summary["platform_motion"]}, {summary["speed"]:.1f}x real time')
    t = summary['step_time_ms']
    print(f'step time: mean {t["mean"]:.3f} ms, p99 {t["p99"]:.3f} ms, max {t["max"]:.3f} ms')
    if 'rms' in summary:
        mode = 'known' if settings.platform_motion != 'unknown' else 'unknown'
        print()
        print(format_table([('this replay, RMS', mode, summary['rms'])]))
        n = summary['nees']
        print(f'\nNEES (18 dof): mean {n["mean"]:.2f}, 95 % band for one run '
              f'[{n["band95"][0]:.2f}, {n["band95"][1]:.2f}]')
        print(NEES_LEGEND)
    print('NIS: ' + ', '.join(f'{k} {v["mean"]:.2f} ({v["dof"]} dof)'
                              for k, v in summary['nis'].items()))
    health = summary.get('health')
    if health:
        print('health: ' + ', '.join(f'{level.upper()} {100 * health[level]:.1f} %'
                                     for level in ('ok', 'warn', 'error')))
        for reason, count in health['reasons'].items():
            print(f'  {count} estimates: {reason}')
    measured = summary.get('measured_noise')
    if measured:
        print('noise measured from the streams (noise.adaptive; per axis): ' + ', '.join(
            f'{name.split(".", 1)[1]} {measured_text(v)}' for name, v in measured.items()))
    if summary['rejected']:
        print('rejected samples: ' + ', '.join(f'{k} x{v}' for k, v in
                                               summary['rejected'].items()))
    d = summary['diagnostics']
    print(f'diagnostics (the node\'s /diagnostics rules over the run): {d["level"].upper()}')
    for line in d['lines']:
        print(f'  {"note" if line["level"] == "ok" else line["level"].upper()}: {line["text"]}')
    for line in summary['events']:
        print('event: ' + line)
    if out is not None:
        print(f'estimates written to {out}')
    for p in summary.get('plots', []):
        print(f'figure: {p}')
    return 0
