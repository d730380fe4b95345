"""
``tethered-ukf simulate``: simulate a tethered flight and write it to a rosbag2 bag.

::

    tethered-ukf simulate --scenario experiment1 --seed 1 --out bags/experiment1_seed1
    tethered-ukf simulate --scenario my_scenario.yaml --ideal-sensors --out /tmp/run
    tethered-ukf simulate --scenario experiment2 --feedback truth --duration 5 --out /tmp/e2

The bag (MCAP storage, zstd-compressed chunks) holds the sensor topics, the platform
odometry and the truth of :mod:`tethered_ukf.sim.topics`, stamped in simulation time from
the configured epoch. ``metadata.yaml``'s ``custom_data`` records how it was made: the
command, scenario, seed, every parameter and the drawn sensor errors.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from pathlib import Path
import shlex
import shutil
import time
from typing import Any

from tethered_ukf import __version__
from tethered_ukf.cli import CommandError
from tethered_ukf.config import ConfigError, default_config_path
from tethered_ukf.output_dirs import OutputError, prepare_output, WRITER_KEY

__all__ = ['SCENARIO_OPTIONS', 'add_arguments', 'parse_overrides', 'run', 'summarize']


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``simulate`` options to ``parser``."""
    parser.add_argument('--scenario', default=None, metavar='NAME|PATH',
                        help='scenario: a shipped name (experiment1, experiment2, hover) or '
                             "a scenario file (default: the config's, experiment1)")
    parser.add_argument('--seed', type=int, default=None,
                        help='seed of the sensor errors, noise and gusts (default: the '
                             "config's, 1)")
    parser.add_argument('--out', required=True, metavar='DIR',
                        help='bag directory to create')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help="simulated time, s (default: the scenario's duration_s)")
    parser.add_argument('--ideal-sensors', action='store_true',
                        help='noise-free, bias-free sensors')
    parser.add_argument('--force', action='store_true',
                        help='replace DIR if it is an existing bag')
    parser.add_argument('--config', default=None, metavar='PATH',
                        help='simulator parameter file (default: config/sim.yaml)')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        dest='overrides',
                        help='override a simulator parameter, e.g. --set tether.tension_n=60 '
                             '(YAML value; repeatable)')
    parser.add_argument('--feedback', choices=('truth', 'estimate'), default=None,
                        help="override the scenario's controller feedback")
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help='rosbag2 storage (default: mcap)')
    parser.add_argument('--no-compression', action='store_true',
                        help='do not zstd-compress')
    parser.add_argument('--quiet', action='store_true', help='no progress bar, no summary')


#: Scenario parameters that ``simulate`` has an option for, named by the --set error.
SCENARIO_OPTIONS = {'duration_s': '--duration', 'feedback': '--feedback'}


def parse_overrides(items: list[str], option: str = '--set',
                    scenario_options: Mapping[str, str] = SCENARIO_OPTIONS) -> dict[str, Any]:
    """
    Parse ``NAME=VALUE`` simulator overrides, refusing scenario parameters by name.

    Parameters
    ----------
    items
        The option's values, each ``NAME=VALUE`` with a YAML value.
    option
        The option's name, for the messages (``--set``, or ``--sim-set`` of evaluate).
    scenario_options
        Scenario parameter -> the command's option that sets it, offered instead.

    Returns
    -------
    dict
        Name -> value; the names are checked against the simulator's schema later.

    Raises
    ------
    tethered_ukf.cli.CommandError
        A malformed item, or a scenario parameter (it is not a simulator parameter).

    """
    from tethered_ukf.config import ConfigError, parse_assignments
    from tethered_ukf.sim.parameters import SCENARIO_PARAMS, SIM_PARAMS

    simulator = {s.name for s in SIM_PARAMS}
    scenario = {s.name for s in SCENARIO_PARAMS}
    try:
        out = parse_assignments(items, option)
    except ConfigError as exc:
        raise CommandError(str(exc)) from None
    for name in out:
        if name in scenario and name not in simulator:
            # The overrides reach config/sim.yaml's parameters only, never the scenario's.
            other = scenario_options.get(name)
            raise CommandError(f'{name} is a scenario parameter; use '
                               + (f'{other} or ' if other else '') + 'a scenario file '
                               '(--scenario FILE, e.g. an edited copy of '
                               f'{default_config_path("experiment1.yaml")})')
    return out


def summarize(time_s: Any, position_m: Any, quaternion: Any, q1_rad: Any, q2_rad: Any,
              q3_m: Any) -> dict[str, Any]:
    """
    Figures of a run's truth: hover steadiness and tether excursions.

    Parameters
    ----------
    time_s
        ``(n,)`` s.
    position_m
        ``(n, 3)`` HO, world ENU.
    quaternion
        ``(n, 4)`` ``[w, x, y, z]``.
    q1_rad, q2_rad, q3_m
        ``(n,)`` true tether variables.

    Returns
    -------
    dict
        Position deviation from the start (max, std per axis, m), roll/pitch/yaw (paper
        eqs. 54-56, deg: min, max, std) and q1, q2 (deg), q3 (m) min and max.

    """
    import numpy as np
    from scipy.spatial.transform import Rotation

    deviation = position_m - position_m[0]
    euler = np.degrees(Rotation.from_quat(quaternion[:, [1, 2, 3, 0]]).as_euler('XYZ'))
    return {
        'duration_s': float(time_s[-1] - time_s[0]),
        'position_max_deviation_m': np.abs(deviation).max(axis=0).tolist(),
        'position_std_m': position_m.std(axis=0).tolist(),
        'roll_pitch_yaw_min_deg': euler.min(axis=0).tolist(),
        'roll_pitch_yaw_max_deg': euler.max(axis=0).tolist(),
        'roll_pitch_yaw_std_deg': euler.std(axis=0).tolist(),
        'q1_range_deg': [float(np.degrees(q1_rad.min())), float(np.degrees(q1_rad.max()))],
        'q2_range_deg': [float(np.degrees(q2_rad.min())), float(np.degrees(q2_rad.max()))],
        'q3_range_m': [float(q3_m.min()), float(q3_m.max())],
    }


def _command_line(args: argparse.Namespace) -> str:
    words = ['tethered-ukf', 'simulate']
    for flag, value in (('--config', args.config), ('--scenario', args.scenario),
                        ('--seed', args.seed), ('--duration', args.duration),
                        ('--feedback', args.feedback),
                        ('--storage', args.storage if args.storage != 'mcap' else None)):
        if value is not None:
            words += [flag, str(value)]
    for item in args.overrides:
        words += ['--set', item]
    for flag, on in (('--ideal-sensors', args.ideal_sensors),
                     ('--no-compression', args.no_compression)):
        if on:
            words.append(flag)
    return shlex.join(words + ['--out', str(args.out)])


def _custom_data(sim: Any, scenario_params: Mapping[str, Any],
                 command: str) -> dict[str, str]:
    import yaml

    def dump(value: Any) -> str:
        return yaml.safe_dump(value, sort_keys=False, default_flow_style=None, width=99)

    # The timing parameters are listed only when a sensor uses them, so that a bag made
    # without them is byte for byte what it was before they existed.
    timed = any(not t.exact for t in sim.timing.values())
    parameters = {k: v for k, v in sim.params.items() if timed or not k.startswith('timing.')}

    return {
        WRITER_KEY: 'simulate',
        'tethered_ukf.version': __version__,
        'tethered_ukf.sim.command': command,
        'tethered_ukf.sim.scenario': sim.scenario.name,
        'tethered_ukf.sim.seed': str(sim.seed),
        'tethered_ukf.sim.ideal_sensors': str(sim.ideal_sensors).lower(),
        'tethered_ukf.sim.parameters': dump(parameters),
        'tethered_ukf.sim.scenario_parameters': dump({k: v for k, v in scenario_params.items()
                                                      if k != 'path'}),
        'tethered_ukf.sim.sensor_errors': dump(dict(sim.errors.named())),
        'tethered_ukf.sim.earth_field_T': dump(sim.earth_field_T.tolist()),
    }


def _tf_sources(p: Mapping[str, Any]) -> dict[str, Any]:
    """
    Return topic -> a function of its record giving its transforms, for the bag's ``/tf``.

    The platform odometry gives ``world -> platform -> tether_anchor``, the truth odometry
    ``tether_anchor -> frames.truth_base_link`` (the estimator's TF owns ``base_link``).
    """
    from tethered_ukf import bag
    from tethered_ukf.bag.tf import odometry_transforms, Transform

    anchor, truth = p['frames.anchor'], p['frames.truth_base_link']
    return {
        bag.topic_name(p['topics.platform_odom']): lambda r: odometry_transforms(r, anchor),
        bag.topic_name(p['topics.truth_odom']): lambda r: [Transform(
            r.stamp_ns, anchor, truth, r.position_m, r.orientation_wxyz)],
    }


def run(args: argparse.Namespace) -> int:
    """Run ``tethered-ukf simulate``."""
    import numpy as np
    from tqdm import tqdm

    from tethered_ukf import bag
    from tethered_ukf.bag.tf import TF_TOPICS, TfWriter
    from tethered_ukf.sim.parameters import load_scenario_parameters, load_sim_parameters
    from tethered_ukf.sim.scenario import Scenario
    from tethered_ukf.sim.simulator import Simulation, SimulationError
    from tethered_ukf.sim.topics import SimTopics

    out = Path(args.out)
    scenario_overrides: dict[str, Any] = {}
    if args.feedback:
        scenario_overrides['feedback'] = args.feedback
    if args.duration is not None:
        scenario_overrides['duration_s'] = args.duration
    try:
        params = load_sim_parameters(args.config, parse_overrides(args.overrides), '--set')
        scenario_params = load_scenario_parameters(args.scenario or params['scenario'],
                                                   scenario_overrides, '--duration')
        scenario = Scenario.from_parameters(scenario_params)
        if scenario.feedback == 'estimate':
            # The simulator's own message cannot know this command's option.
            raise CommandError(f'scenario {scenario.name!r} closes the loop on the estimate '
                               '(feedback: estimate), which needs the estimator in the loop; '
                               'run it on truth feedback: add --feedback truth (tethered-ukf '
                               'evaluate --scenario SCENARIO flies it closed loop, without a '
                               'bag)')
        sim = Simulation(params, scenario, seed=args.seed,
                         ideal_sensors=True if args.ideal_sensors else None)
    except (ConfigError, SimulationError) as exc:
        raise CommandError(str(exc)) from exc
    try:
        prepare_output(out, force=args.force, command='simulate')
    except OutputError as exc:
        raise CommandError(str(exc)) from None

    topics = SimTopics(sim)
    tf_sources = _tf_sources(params)
    start = time.perf_counter()
    written = False
    keep: dict[str, list[Any]] = {k: [] for k in ('t', 'p', 'q', 'q1', 'q2', 'q3')}
    try:
        declared = [(s.topic, s.msgtype, s.qos) for s in topics.specs] + [TF_TOPICS[0]]
        with bag.BagWriter(out, declared,
                           storage=args.storage, compress=not args.no_compression,
                           custom_data=_custom_data(sim, scenario_params,
                                                    _command_line(args))) as writer, \
                tqdm(total=round(sim.duration_s, 3), unit='sim-s', desc='simulate',
                     disable=True if args.quiet else None, leave=False,
                     bar_format='{l_bar}{bar}| {n:.0f}/{total:.0f} s [{elapsed}<{remaining}]'
                     ) as progress:
            def recorded(batches: Any) -> Any:
                for batch in batches:
                    for key, value in (('t', batch.time_s), ('p', batch.position_m),
                                       ('q', batch.quaternion), ('q1', batch.tether.q1_rad),
                                       ('q2', batch.tether.q2_rad), ('q3', batch.tether.q3_m)):
                        keep[key].append(value)
                    yield batch
                    progress.update(len(batch.tick) / sim.tick_rate_hz)

            # Log time is the delivery time (the stamp unless a sensor is delayed), and
            # the messages go in log-time order, as a recorder would have written them.
            tf = TfWriter(writer)
            for log_ns, _, topic, msg in topics.delivered(recorded(sim.batches())):
                writer.write(topic, log_ns, msg)
                source = tf_sources.get(bag.topic_name(topic))
                if source is not None:
                    tf.write(source(bag.record_from_message(msg)), log_ns)
        written = True
    finally:
        if not written and out.exists():
            shutil.rmtree(out, ignore_errors=True)
    wall = time.perf_counter() - start

    if not args.quiet:
        data = {k: np.concatenate(v) for k, v in keep.items()}
        s = summarize(data['t'], data['p'], data['q'], data['q1'], data['q2'], data['q3'])
        size = sum(f.stat().st_size for f in out.iterdir() if f.is_file())
        print(f'wrote {out} ({size / 1e6:.2f} MB): scenario {scenario.name}, seed {sim.seed}'
              f'{", ideal sensors" if sim.ideal_sensors else ""}, '
              f'{sim.duration_s:g} s simulated in {wall:.2f} s '
              f'({sim.duration_s / wall:.1f}x real time)')
        for topic, count in writer.counts.items():
            print(f'  {topic:24s} {count:6d} messages')
        dev = s['position_max_deviation_m']
        print('  truth: HO max deviation from start [m] '
              + ' '.join(f'{v:.4f}' for v in dev)
              + f'; q1 {s["q1_range_deg"][0]:+.2f}..{s["q1_range_deg"][1]:+.2f} deg'
              f', q2 {s["q2_range_deg"][0]:+.2f}..{s["q2_range_deg"][1]:+.2f} deg'
              f', q3 {s["q3_range_m"][0]:.2f}..{s["q3_range_m"][1]:.2f} m')
    return 0
