"""
``tethered-ukf demo``: the live pipeline on the paper's experiment 1, scored.

It starts, each as its own process on one private DDS domain,

* ``estimator_node`` with ``use_sim_time`` and ``config/estimator.yaml``,
* ``sim_node`` on ``experiment1`` (seed 1) at ``--rate`` times real time, with ``/clock``,
  waiting until both the estimator and the recorder subscribe,
* ``recorder``, writing the estimates, the truth, the IMU and ``/diagnostics`` to a bag,

and stops them all when the scenario is over (or on Ctrl-C: SIGINT, then SIGTERM, then
SIGKILL). Then it prints the RMS errors of the recorded estimates beside the paper's
Table II, compares them with the offline replay of the same flight (the shipped bag
``bags/experiment1_seed1``, or a fresh simulation when the bag is missing), replays that
flight once more with the platform motion unknown (Table II's second row), and writes
Figs. 3, 4 and 7 of those replays.

``--scenario experiment2`` closes the loop live: ``controller_node`` flies the helicopter
on the estimate (``estimator_node`` with the platform motion unknown, as in the paper),
sim_node takes its commands (sim_node waits for its publisher too), and the recorder also
records the truth and the commands. The demo then prints the RMS errors of the recorded
estimates beside the paper's Table III, and how well the tether was kept vertical, judged
on the recorded truth by :func:`tethered_ukf.closed_loop.verticality` (RMS and worst
inclination, time back under 1 deg after each platform move, length error), next to the
offline closed loop of the same seed (:func:`tethered_ukf.closed_loop.run_closed_loop`,
unless ``--no-offline``).
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
import math
from pathlib import Path
import shutil
import signal
import sys
import time
from typing import Any, TYPE_CHECKING

import numpy as np

from .processes import node_environment, ProcessSet, worker_context
from .. import bag
from .. import quaternion as quat
from ..cli import CommandError
from ..config import default_config_path

if TYPE_CHECKING:
    from ..evaluation import EstimateSeries

# The estimator and the evaluation (scipy with them) are imported where they are used:
# a bad option is refused before a second of imports.

__all__ = ['SCENARIOS', 'SHIPPED_BAG', 'add_arguments', 'compare', 'recorded_diagnostics',
           'recorded_estimates', 'recorded_verticality', 'run']

#: The shipped bag of experiment 1 (seed 1).
SHIPPED_BAG = Path(__file__).resolve().parents[2] / 'bags' / 'experiment1_seed1'
_DEG = 180.0 / math.pi
#: The scenarios the demo runs, with their default real-time factors: the closed loop at
#: 1x, since its commands answer in wall time and a loaded machine lags them the more the
#: faster the simulation runs.
SCENARIOS = {'experiment1': 3.0, 'experiment2': 1.0}
#: The commands' topic (controller_node to sim_node).
COMMAND_TOPIC = '/tether_controller/command'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``demo`` options."""
    parser.add_argument('--scenario', choices=sorted(SCENARIOS), default='experiment1',
                        help='experiment1 (default): estimator and recorder beside the '
                             'simulator; experiment2: the closed loop, with controller_node '
                             'flying on the estimate')
    parser.add_argument('--rate', type=float, default=None,
                        help='real-time factor of the simulation (default 3 for experiment1, '
                             '1 for experiment2)')
    parser.add_argument('--no-offline', action='store_true',
                        help='experiment2: skip the offline closed loop of the same seed')
    parser.add_argument('--out', type=Path, default=Path('out/demo'),
                        help='directory for the recorded bag, logs and figures '
                             '(default out/demo; its previous run is replaced)')
    parser.add_argument('--no-figures', action='store_true', help='skip the figures')


def recorded_estimates(reader: bag.BagReader,
                       topics: tuple[str, str] = ('/tethered_ukf/tether', '/tethered_ukf/odom')
                       ) -> EstimateSeries:
    """
    Read the estimates of a recorded run (tether JointState and Odometry) into a series.

    Parameters
    ----------
    reader
        The recorded bag.
    topics
        The tether and odometry topics.

    Returns
    -------
    EstimateSeries
        One row per stamp present on both topics (see
        :func:`tethered_ukf.evaluation.series_from_outputs`).

    """
    from ..conversions import TETHER_NAMES
    from ..evaluation import series_from_outputs

    tether = reader.arrays(topics[0], bag.JOINT_STATE)
    odom = reader.arrays(topics[1], bag.ODOMETRY)
    if not len(tether) or not len(odom):
        raise bag.BagError(f'{reader.path}: no estimates recorded')
    columns = [list(tether.names).index(n) for n in TETHER_NAMES]
    at = {int(s): i for i, s in enumerate(odom.stamp_ns)}
    rows = [i for i, s in enumerate(tether.stamp_ns) if int(s) in at]
    o = np.array([at[int(tether.stamp_ns[i])] for i in rows], dtype=int)
    q = odom['orientation_wxyz'][o]
    velocity = quat.rotate(q.T, odom['linear_velocity_m_s'][o].T).T
    return series_from_outputs(tether.stamp_s[rows], tether['position'][rows][:, columns], q,
                               velocity)


def recorded_diagnostics(reader: bag.BagReader) -> list[dict[str, Any]]:
    """
    Read the estimator's ``filter`` statuses from a recorded ``/diagnostics``.

    Parameters
    ----------
    reader
        The recorded bag.

    Returns
    -------
    list of dict
        Per message: ``level`` (int), ``message`` and the key-value pairs.

    """
    if '/diagnostics' not in reader.topics:
        return []
    out = []
    for _, _, msgtype, data in reader.raw_messages(['/diagnostics']):
        for status in bag.TYPESTORE.deserialize_cdr(data, msgtype).status:
            if status.name.endswith(': filter'):
                out.append({'level': int(status.level), 'message': status.message,
                            **{kv.key: kv.value for kv in status.values}})
    return out


def compare(live: EstimateSeries, offline: EstimateSeries, close_q3_m: float = 0.002,
            close_attitude_deg: float = 0.01) -> dict[str, float]:
    """
    Differences between two runs' estimates at their common stamps.

    Parameters
    ----------
    live, offline
        The two series (only tether and attitude are compared).
    close_q3_m, close_attitude_deg
        What counts as close, for ``beyond``.

    Returns
    -------
    dict
        ``common`` (stamps in both), ``identical`` (of those, bit-equal tether and
        quaternion), ``beyond`` (of those, farther apart than close), ``only_offline``,
        the largest ``q1_deg``, ``q2_deg``, ``q3_m`` and ``attitude_deg`` (rotation angle
        between the attitudes) differences, and the median ``q3_median_m`` and
        ``attitude_median_deg``.

    """
    from ..evaluation import pair_by_stamp

    i, j = pair_by_stamp(live.stamp_s, offline.stamp_s)
    a, b = live.state[i], offline.state[j]
    dp = np.abs(a[:, :3] - b[:, :3])
    dq = quat.multiply(a[:, 6:10].T, quat.conjugate(b[:, 6:10].T))
    angle = np.linalg.norm(quat.to_rotation_vector(dq), axis=0) if len(i) else np.zeros(0)
    same = np.all(a[:, :3] == b[:, :3], axis=1) & np.all(a[:, 6:10] == b[:, 6:10], axis=1)

    beyond = (dp[:, 2] > close_q3_m) | (angle * _DEG > close_attitude_deg)

    def worst(x: np.ndarray) -> float:
        return float(x.max()) if x.size else math.nan

    def median(x: np.ndarray) -> float:
        return float(np.median(x)) if x.size else math.nan

    return {'common': int(len(i)), 'identical': int(same.sum()), 'beyond': int(beyond.sum()),
            'only_offline': int(len(offline.stamp_s) - len(j)),
            'q1_deg': worst(dp[:, 0]) * _DEG, 'q2_deg': worst(dp[:, 1]) * _DEG,
            'q3_m': worst(dp[:, 2]), 'attitude_deg': worst(angle) * _DEG,
            'q3_median_m': median(dp[:, 2]), 'attitude_median_deg': median(angle) * _DEG}


def _replay(path: str, platform: str) -> Any:
    from threadpoolctl import threadpool_limits

    from ..replay import replay
    from ..settings import EstimatorSettings
    with threadpool_limits(limits=1):
        return replay(path, EstimatorSettings.load(overrides={'platform_motion': platform}))


def _flight_bag(out: Path) -> Path:
    """Return the shipped bag of the flight, or simulate it when it is missing."""
    if (SHIPPED_BAG / 'metadata.yaml').is_file():
        return SHIPPED_BAG
    from ..cli import main as cli_main
    path = out / 'experiment1_seed1'
    if not (path / 'metadata.yaml').is_file():
        status = cli_main(['simulate', '--scenario', 'experiment1', '--seed', '1', '--quiet',
                           '--force', '--out', str(path)])
        if status != 0:
            raise CommandError('could not simulate experiment1 for the offline replay')
    return path


def _live_run(out: Path, rate: float, scenario: str = 'experiment1',
              ) -> tuple[float, dict[str, int | None], list[str]]:
    """Run the nodes; return the wall time, their exit statuses and sim_node's log lines."""
    from ..sim.scenario import Scenario
    duration_s = Scenario.load(scenario).duration_s
    closed = scenario == 'experiment2'
    live = out / 'live'
    python = sys.executable
    env = node_environment()
    recorded = ['/tethered_ukf/odom', '/tethered_ukf/pose', '/tethered_ukf/tether',
                '/sim/truth/odom', '/sim/truth/tether', '/sim/truth/biases', '/imu/data',
                '/diagnostics:diagnostic_msgs/msg/DiagnosticArray']
    if closed:
        recorded.append(COMMAND_TOPIC)
    print(f'live: sim_node ({scenario}, seed 1, {duration_s:g} s at {rate:g}x real time) -> '
          f'estimator_node (use_sim_time{", platform motion unknown" if closed else ""}) -> '
          + ('controller_node -> sim_node, and ' if closed else '')
          + f'recorder ({live}); ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]}, logs in '
          f'{out / "logs"}', flush=True)
    started = time.monotonic()
    with ProcessSet(out / 'logs', env) as procs:
        procs.start('estimator_node', [
            python, '-m', 'tethered_ukf.nodes.estimator_node', '--ros-args',
            '--params-file', str(default_config_path('estimator.yaml')),
            '-p', 'use_sim_time:=true']
            + (['-p', 'platform_motion:=unknown'] if closed else []))
        if closed:
            procs.start('controller_node', [python, '-m', 'tethered_ukf.nodes.controller_node'])
        procs.start('recorder', [
            python, '-m', 'tethered_ukf.nodes.recorder', '--out', str(live), '--topics',
            *recorded, '--discovery-timeout', '60', '--ros-args', '-p', 'use_sim_time:=true'])
        procs.start('sim_node', [
            python, '-m', 'tethered_ukf.nodes.sim_node', '--ros-args',
            '-p', f'scenario:={scenario}', '-p', 'seed:=1',
            '-p', f'real_time_factor:={float(rate)}', '-p', 'wait_for_subscribers:=2'])
        deadline = time.monotonic() + duration_s / rate + 120.0
        while procs.procs['sim_node'].poll() is None:
            failed = {n: s for n, s in procs.exited().items() if n != 'sim_node'}
            if failed:
                name = next(iter(failed))
                raise CommandError(f'{name} stopped (status {failed[name]}):\n'
                                   + procs.log_tail(name))
            if time.monotonic() > deadline:
                raise CommandError('the simulation did not finish in time:\n'
                                   + procs.log_tail('sim_node'))
            time.sleep(0.1)
        if procs.procs['sim_node'].returncode != 0:
            raise CommandError('sim_node failed:\n' + procs.log_tail('sim_node'))
        time.sleep(1.0)                          # the last estimates, still in flight
        statuses = procs.stop(['controller_node', 'estimator_node', 'recorder'] if closed
                              else ['estimator_node', 'recorder'])
        statuses['sim_node'] = procs.procs['sim_node'].returncode
        for name, status in statuses.items():
            if status != 0:
                raise CommandError(f'{name} exited with status {status}:\n'
                                   + procs.log_tail(name))
        summary = [line for line in procs.log_tail('estimator_node', 40).splitlines()
                   if 'published' in line]
        if closed:
            summary += [line for line in procs.log_tail('controller_node', 40).splitlines()
                        if 'published' in line]
        sim_log = [line.split('] ', 2)[-1]
                   for line in procs.log_tail('sim_node', 40).splitlines()]
    for line in summary:
        print('  ' + line.split('] ', 2)[-1])
    if closed:
        print('\n'.join('  ' + line for line in sim_log if 'closed loop:' in line))
    return time.monotonic() - started, statuses, sim_log


def _interrupt(number: int, frame: Any) -> None:
    raise KeyboardInterrupt


#: The file that marks a directory as the demo's own: only there it replaces anything.
DEMO_MARKER = '.tethered_ukf_demo'
#: What the demo writes into its directory.
DEMO_ENTRIES = ('live', 'figures', 'logs', 'experiment1_seed1', DEMO_MARKER)


def run(args: argparse.Namespace) -> int:
    """Run the demo."""
    rate = SCENARIOS[args.scenario] if args.rate is None else args.rate
    if not 0.0 < rate <= 20.0:
        raise CommandError('--rate must be in (0, 20]')
    # Ctrl-C and a plain kill both stop the nodes first (a shell may have left SIGINT
    # ignored for a background job; the demo is then stopped with SIGTERM).
    signal.signal(signal.SIGTERM, _interrupt)
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _interrupt)
    out = args.out
    marker = out / DEMO_MARKER
    if out.exists() and not (out.is_dir() and (
            marker.is_file() or {e.name for e in out.iterdir()} <= set(DEMO_ENTRIES))):
        raise CommandError(f'{out} exists and is not an earlier demo output; not writing '
                           'into it: choose another --out')
    for stale in ('live', 'figures', 'logs'):
        if (out / stale).exists():
            shutil.rmtree(out / stale)
    out.mkdir(parents=True, exist_ok=True)
    marker.write_text('written by tethered-ukf demo; the demo replaces live/, figures/ and '
                      'logs/ here\n')
    from ..report import format_table
    from ..replay import read_truth
    from ..evaluation import rms_errors

    if args.scenario == 'experiment2':
        return _run_closed_loop(args, out, rate)
    wall, _, _ = _live_run(out, rate)
    with bag.BagReader(out / 'live') as reader:
        live = recorded_estimates(reader)
        truth = read_truth(reader)
        imu_count = reader.message_count('/imu/data')
        diagnostics = recorded_diagnostics(reader)
    if truth is None:
        raise CommandError(f'{out / "live"}: the truth was not recorded')
    rate = (len(live.stamp_s) - 1) / (live.stamp_s[-1] - live.stamp_s[0])
    print(f'  {len(live.stamp_s)} estimates recorded for {imu_count} IMU samples, '
          f'{rate:.1f} Hz in data time; live run {wall:.1f} s')
    # The windows while estimates flowed (not the start-up wait, not the end).
    busy = [d for d in diagnostics if d.get('output rate [Hz]', '0.0') != '0.0']
    if busy:
        worst = max(busy, key=lambda d: d['level'])
        levels = ('OK', 'WARN', 'ERROR', 'STALE')
        print(f'  diagnostics while estimating: worst {levels[worst["level"]]} '
              f'({worst["message"]}), {len(busy)} reports')

    flight = _flight_bag(out)
    started = time.monotonic()
    with ProcessPoolExecutor(max_workers=2, mp_context=worker_context()) as pool:
        known_job = pool.submit(_replay, str(flight), 'auto')
        unknown_job = pool.submit(_replay, str(flight), 'unknown')
        known, unknown = known_job.result(), unknown_job.result()
    diff = compare(live, known.series)
    print(f'offline replay of {flight} ({time.monotonic() - started:.1f} s); live vs offline '
          f'at {diff["common"]} common stamps: {diff["identical"]} identical, '
          f'{diff["beyond"]} beyond 2 mm or 0.01 deg (a 10 Hz sample a step late); largest '
          f'differences q1 {diff["q1_deg"]:.2g} deg, q2 {diff["q2_deg"]:.2g} deg, '
          f'q3 {diff["q3_m"]:.2g} m, attitude {diff["attitude_deg"]:.2g} deg'
          + (f'; {diff["only_offline"]} offline estimates not live'
             if diff['only_offline'] else ''))
    print()
    print(format_table([('live, platform known', 'known', rms_errors(live, truth)),
                        ('offline, platform unknown', 'unknown',
                         rms_errors(unknown.series, unknown.truth))]))
    if not args.no_figures:
        from ..plots import experiment_figures
        paths = experiment_figures({'known': known, 'unknown': unknown}, out / 'figures')
        print('\nfigures (the offline replays of the same flight): '
              + ', '.join(str(p) for p in paths))
    return 0


def recorded_verticality(truth: Any, scenario: Any, epoch_s: float) -> dict[str, Any]:
    """
    Judge the tether's verticality on a recorded truth.

    Parameters
    ----------
    truth
        The recorded :class:`~tethered_ukf.evaluation.TruthSeries` (true q1, q2 in the
        body, q3, and the attitude, at each truth stamp).
    scenario
        The :class:`~tethered_ukf.sim.scenario.Scenario` flown: its held length and
        platform moves.
    epoch_s
        The stamp of simulated time 0, s (``epoch_s`` of the simulator's parameters).

    Returns
    -------
    dict
        :func:`tethered_ukf.closed_loop.verticality` of the recorded flight.

    """
    from ..closed_loop import verticality
    from ..model import tether_direction_body
    from ..tether_control import inclination_rad

    direction = quat.rotate(quat.normalise(truth.quaternion.T),
                            tether_direction_body(truth.tether[:, 0], truth.tether[:, 1])).T
    return verticality(truth.stamp_s - epoch_s, inclination_rad(direction), truth.tether[:, 2],
                       scenario.tether_length_m, scenario.platform.step_times_s.tolist())


def _offline_closed_loop() -> Any:
    from ..closed_loop import run_closed_loop
    from ..sim.parameters import load_sim_parameters
    from ..settings import EstimatorSettings
    from ..sim.scenario import Scenario
    settings = EstimatorSettings.load(overrides={'platform_motion': 'unknown'})
    return run_closed_loop(load_sim_parameters(), Scenario.load('experiment2'), settings,
                           seed=1, feedback='estimate')


def _verticality_line(label: str, v: dict[str, Any]) -> str:
    settle = ', '.join(f'{t:g} s: ' + ('not back' if w is None else f'{w:.2f} s')
                       for t, w in zip(v['move_times_s'], v['settle_s']))
    return (f'{label:9} tether inclination from the vertical: RMS '
            f'{v["rms_inclination_deg"]:.3f} deg, worst {v["max_inclination_deg"]:.2f} deg at '
            f'{v["max_at_s"]:.2f} s; back under {v["threshold_deg"]:g} deg after the move at '
            f'{settle}; length error RMS {v["rms_length_error_m"]:.3f} m, worst '
            f'{v["max_length_error_m"]:.3f} m; {"stable" if v["stable"] else "NOT stable"}')


def _run_closed_loop(args: argparse.Namespace, out: Path, rate: float) -> int:
    """Experiment 2 live: the closed loop on the estimate, scored on the recorded truth."""
    from ..evaluation import PAPER_TABLE_III, rms_errors
    from ..replay import read_truth
    from ..report import format_table
    from ..sim.parameters import load_sim_parameters
    from ..sim.scenario import Scenario

    scenario = Scenario.load('experiment2')
    wall, _, _ = _live_run(out, rate, 'experiment2')
    with bag.BagReader(out / 'live') as reader:
        live = recorded_estimates(reader)
        truth = read_truth(reader)
        commands = reader.message_count(COMMAND_TOPIC)
        imu_count = reader.message_count('/imu/data')
    if truth is None:
        raise CommandError(f'{out / "live"}: the truth was not recorded')
    print(f'  {len(live.stamp_s)} estimates and {commands} commands recorded for '
          f'{imu_count} IMU samples; live run {wall:.1f} s')
    judged = recorded_verticality(truth, scenario, load_sim_parameters()['epoch_s'])
    rows = [('live, estimate feedback', 'unknown', rms_errors(live, truth))]
    offline = None
    if not args.no_offline:
        # After the live run, not beside it: the nodes have the cores to themselves.
        started = time.monotonic()
        offline = _offline_closed_loop()
        print(f'offline closed loop of the same flight (seed 1, in one process): '
              f'{time.monotonic() - started:.1f} s')
        rows.append(('offline, estimate feedback', 'unknown',
                     rms_errors(offline.series, offline.truth)))
    print()
    print(format_table(rows, PAPER_TABLE_III, 'Table III'))
    print(_verticality_line('live', judged))
    if offline is not None:
        print(_verticality_line('offline', offline.verticality))
    return 0
