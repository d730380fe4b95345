"""
``tethered-ukf latency``: the live node's output rate and latency, measured.

It plays a bag's sensor topics in real time with their stamps moved to the system clock
(``bag_player --restamp``, as if the sensors were live and their drivers stamped each
sample when it was taken), into ``estimator_node`` on the system clock, and subscribes to
``tethered_ukf/odom`` here. It prints

* the output rate, in data time and in wall time;
* the latency from the sensor stamp to the reception of the estimate by this subscriber
  (median, p99, max): what a controller sees, DDS delivery included; and of it, how late
  the player published each IMU message after its stamp (its log's figure: what a
  sensor's driver adds, not the node);
* the node's own figures from its log: latency from stamp to publication and from the
  arrival of the IMU message to publication (median, p99), and the step time;
* the node's CPU, in per cent of one core, from its first estimate plus 3 s (the kernel
  loaded, the start's window run) to the end of the bag (Linux: ``/proc/PID/stat``).

``--executor`` chooses the node's executor (its ``executor`` parameter) to compare them.
The probe reads ``tethered_ukf/odom`` only, as a controller would; ``--all-outputs`` also
subscribes to the four others, which the node then encodes and writes too.

With ``--starts N`` it measures the node's start instead: the bag plays on a loop, and
``estimator_node`` is started ``N`` times beside it; each time it prints the seconds from
the node's process start to its ``active`` log line and to the first estimate received
here. The first estimate comes after the node's imports and set-up, the DDS discovery of
the player's publishers (from nothing to a few seconds: Fast DDS's), and the start's 0.5 s
window of IMU samples.

Speed is measured here and printed, never asserted by the unit tests.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import sys
import time
from typing import Any

import numpy as np

from .demo import SHIPPED_BAG
from .processes import node_environment, ProcessSet
from ..cli import CommandError
from ..config import default_config_path, ESTIMATOR_PARAMS, load_parameters

__all__ = ['add_arguments', 'run']

_INPUTS = ['imu/data', 'tether/joint_states', 'magnetic_field', 'altimeter', 'platform/odom']
_PLAYER = re.compile(r'/imu/data published after its schedule: median ([\d.]+) ms, p99 ([\d.]+) '
                     r'ms, max ([\d.]+) ms')
_SUMMARY = re.compile(r'latency from stamp median ([\d.]+) ms, p99 ([\d.]+) ms; from arrival '
                      r'median ([\d.]+) ms, p99 ([\d.]+) ms; step mean ([\d.]+) ms, p99 '
                      r'([\d.]+) ms')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``latency`` options."""
    parser.add_argument('--bag', type=Path, default=SHIPPED_BAG,
                        help='bag with the sensor topics (default: bags/experiment1_seed1)')
    parser.add_argument('--duration', type=float, default=20.0,
                        help='seconds of the bag to play, in real time (default 20)')
    parser.add_argument('--out', type=Path, default=Path('out/latency'),
                        help='directory for the node logs (default out/latency)')
    parser.add_argument('--starts', type=int, default=0, metavar='N',
                        help='instead: start the node N times beside the looping bag and '
                             'time its start to its first estimate (--duration is unused)')
    parser.add_argument('--executor', choices=('events', 'single'), default=None,
                        help="the node's executor (default: its parameter file's, events)")
    parser.add_argument('--all-outputs', action='store_true',
                        help="also subscribe to the node's four other outputs (it encodes and "
                             'writes only the outputs somebody reads)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')


def _cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system) process ``pid`` has used; None without ``/proc``."""
    try:
        # after the parenthesised command name, which may hold spaces: fields 14 and 15
        fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _percentiles(ms: np.ndarray) -> dict[str, float]:
    return {'median': float(np.median(ms)), 'p99': float(np.percentile(ms, 99)),
            'max': float(ms.max())}


def run(args: argparse.Namespace) -> int:
    """Measure and print."""
    if not (args.bag / 'metadata.yaml').is_file():
        raise CommandError(f'no bag at {args.bag}')
    if not 1.0 <= args.duration <= 3600.0:
        raise CommandError('--duration must be in [1, 3600] s')
    if not 0 <= args.starts <= 100:
        raise CommandError('--starts must be in [0, 100]')
    env = node_environment()
    # This process subscribes too: it must join the nodes' domain before rclpy starts.
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'RMW_IMPLEMENTATION'):
        os.environ[key] = env[key]
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from ..nodes.common import make_executor, message_class

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('latency_probe')
    received: list[tuple[int, int]] = []

    def on_odom(data: bytes) -> None:
        now = time.time_ns()
        # The header stamp's sec and nanosec follow the 4-byte CDR encapsulation header.
        sec = int.from_bytes(data[4:8], 'little', signed=True)
        nanosec = int.from_bytes(data[8:12], 'little')
        received.append((now, sec * 1_000_000_000 + nanosec))

    probe = node.create_subscription(
        message_class('nav_msgs/msg/Odometry'), 'tethered_ukf/odom', on_odom,
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE), raw=True)
    # the node's parameter file, as it runs with it
    values = load_parameters(ESTIMATOR_PARAMS, default_config_path('estimator.yaml'))
    others = []
    if args.all_outputs:
        from ..conversions import OUTPUT_TYPES
        others = [node.create_subscription(
            message_class(msgtype), values[f'topics.{key}'], lambda data: None,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE), raw=True)
            for key, msgtype in OUTPUT_TYPES.items() if key != 'odom']
    # a subscriber as a Python controller would best run, on the EventsExecutor
    executor = make_executor('events', logger=node.get_logger())
    executor.add_node(node)
    python = sys.executable
    if args.starts:
        try:
            with ProcessSet(args.out, env) as procs:
                starts = _time_starts(args, procs, executor, received)
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown()
        return _print_starts(starts, args.json)
    try:
        with ProcessSet(args.out, env) as procs:
            procs.start('estimator_node', [
                python, '-m', 'tethered_ukf.nodes.estimator_node', '--ros-args',
                '--params-file', str(default_config_path('estimator.yaml'))]
                + (['-p', f'executor:={args.executor}'] if args.executor else []))
            node_pid = procs.procs['estimator_node'].pid
            # Discovery of a new participant can take seconds: play once this probe hears
            # the node, or its first estimates are missed.
            deadline = time.monotonic() + 60.0
            while (probe.get_publisher_count() == 0
                   or not all(o.get_publisher_count() for o in others)) \
                    and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
                if procs.procs['estimator_node'].poll() is not None:
                    raise CommandError('estimator_node stopped:\n'
                                       + procs.log_tail('estimator_node'))
            procs.start('bag_player', [
                python, '-m', 'tethered_ukf.nodes.bag_player', str(args.bag), '--restamp',
                '--duration', str(args.duration), '--topics', *_INPUTS, '--wait-for', *_INPUTS,
                '--delay', '1.0'])
            if not args.json:
                print(f'playing {args.duration:g} s of {args.bag} in real time, restamped, '
                      f'into estimator_node (ROS_DOMAIN_ID {env["ROS_DOMAIN_ID"]})', flush=True)
            deadline = time.monotonic() + args.duration + 60.0
            first_s: float | None = None
            cpu: list[tuple[float, float | None]] = []
            while procs.procs['bag_player'].poll() is None and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
                if procs.procs['estimator_node'].poll() is not None:
                    raise CommandError('estimator_node stopped:\n'
                                       + procs.log_tail('estimator_node'))
                if first_s is None and received:
                    first_s = time.monotonic()
                if not cpu and first_s is not None and time.monotonic() > first_s + 3.0:
                    cpu.append((time.monotonic(), _cpu_s(node_pid)))
            cpu.append((time.monotonic(), _cpu_s(node_pid)))
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            statuses = procs.stop(['bag_player', 'estimator_node'])
            log = procs.log_tail('estimator_node', 40)
            player_log = procs.log_tail('bag_player', 20)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    if statuses['estimator_node'] != 0:
        raise CommandError(f'estimator_node exited with status {statuses["estimator_node"]}:'
                           f'\n{log}')
    if len(received) < 2:
        raise CommandError('no estimates received:\n' + log)
    published = re.search(r'published (\d+) estimates', log)
    recv = np.array(received, dtype=np.int64)
    latency_ms = (recv[:, 0] - recv[:, 1]) * 1e-6
    span_data = (recv[-1, 1] - recv[0, 1]) * 1e-9
    span_wall = (recv[-1, 0] - recv[0, 0]) * 1e-9
    result: dict[str, Any] = {
        'estimates': len(recv),
        'published': int(published.group(1)) if published else None,
        'rate_hz': (len(recv) - 1) / span_data,
        'rate_wall_hz': (len(recv) - 1) / span_wall,
        'latency_stamp_to_reception_ms': _percentiles(latency_ms),
        'executor': args.executor or values['executor'],
        'node_cpu_percent': None,
        'outputs_read': 5 if args.all_outputs else 1,
    }
    if len(cpu) == 2 and cpu[0][1] is not None and cpu[1][1] is not None \
            and cpu[1][0] - cpu[0][0] > 1.0:
        result['node_cpu_percent'] = 100.0 * (cpu[1][1] - cpu[0][1]) / (cpu[1][0] - cpu[0][0])
    written = re.search(r'messages written, by output \(only while read\): (.*)', log)
    if written:
        result['written'] = {k: int(n) for k, n in (
            item.split() for item in written.group(1).strip().split(', '))}
    match = _PLAYER.search(player_log)
    if match:
        v = [float(x) for x in match.groups()]
        result['player_late_ms'] = {'median': v[0], 'p99': v[1], 'max': v[2]}
    match = _SUMMARY.search(log)
    if match:
        v = [float(x) for x in match.groups()]
        result['node'] = {'latency_stamp_to_publication_ms': {'median': v[0], 'p99': v[1]},
                          'latency_arrival_to_publication_ms': {'median': v[2], 'p99': v[3]},
                          'step_ms': {'mean': v[4], 'p99': v[5]}}
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    r = result['latency_stamp_to_reception_ms']
    print(f'{result["estimates"]} estimates received (of {result["published"]} published) '
          f'at {result["rate_hz"]:.1f} Hz (data time), {result["rate_wall_hz"]:.1f} Hz (wall)')
    print(f'latency from sensor stamp to reception: median {r["median"]:.2f} ms, '
          f'p99 {r["p99"]:.2f} ms, max {r["max"]:.2f} ms')
    if 'player_late_ms' in result:
        p = result['player_late_ms']
        print(f'of which the player, publishing the IMU after its stamp: median '
              f'{p["median"]:.2f} ms, '
              f'p99 {p["p99"]:.2f} ms, max {p["max"]:.2f} ms')
    if 'node' in result:
        n = result['node']
        print(f'in the node: stamp to publication median '
              f'{n["latency_stamp_to_publication_ms"]["median"]:.2f} ms, p99 '
              f'{n["latency_stamp_to_publication_ms"]["p99"]:.2f} ms; IMU arrival to '
              f'publication median {n["latency_arrival_to_publication_ms"]["median"]:.2f} ms, '
              f'p99 {n["latency_arrival_to_publication_ms"]["p99"]:.2f} ms; step mean '
              f'{n["step_ms"]["mean"]:.2f} ms, p99 {n["step_ms"]["p99"]:.2f} ms')
    if result['node_cpu_percent'] is not None:
        print(f'node CPU ({result["executor"]} executor, {result["outputs_read"]} of its 5 '
              f'outputs read): {result["node_cpu_percent"]:.1f} % of one core, from 3 s after '
              'its first estimate to the end of the bag')
    return 0


_ACTIVE = re.compile(r'\[INFO\] \[(\d+\.\d+)\] \[estimator_node\]: active: estimating')


def _time_starts(args: argparse.Namespace, procs: ProcessSet, executor: Any,
                 received: list[tuple[int, int]]) -> list[dict[str, float]]:
    """Start the node ``args.starts`` times beside the looping bag; time each start."""
    python = sys.executable
    procs.start('bag_player', [python, '-m', 'tethered_ukf.nodes.bag_player', str(args.bag),
                               '--restamp', '--loop', '--topics', *_INPUTS])
    node_argv = [python, '-m', 'tethered_ukf.nodes.estimator_node', '--ros-args',
                 '--params-file', str(default_config_path('estimator.yaml'))] + (
        ['-p', f'executor:={args.executor}'] if args.executor else [])
    starts = []
    for k in range(args.starts):
        # a second between starts: the player is playing, the previous node is gone
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
        received.clear()
        name = f'estimator_node_{k + 1}'
        t0_ns = time.time_ns()
        procs.start(name, node_argv)
        deadline = time.monotonic() + 60.0
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
            if procs.procs[name].poll() is not None:
                raise CommandError(f'{name} stopped:\n' + procs.log_tail(name))
        if not received:
            raise CommandError(f'{name}: no estimate within 60 s:\n' + procs.log_tail(name))
        first_s = (received[0][0] - t0_ns) * 1e-9
        procs.stop([name])
        active = _ACTIVE.search(procs.log_tail(name, 200))
        # None when the log's format hides the line's stamp (RCUTILS_CONSOLE_OUTPUT_FORMAT)
        starts.append({'first_estimate_s': first_s,
                       'active_s': float(active.group(1)) - t0_ns * 1e-9 if active
                       else None})
        if not args.json:
            when = starts[-1]['active_s']
            said = f'active after {when:.2f} s, ' if when is not None else ''
            print(f'start {k + 1}: {said}first estimate after {first_s:.2f} s (load average '
                  f'{os.getloadavg()[0]:.1f})', flush=True)
    procs.stop(['bag_player'])
    return starts


def _print_starts(starts: list[dict[str, float]], as_json: bool) -> int:
    def spread(values: list[float]) -> dict[str, float] | None:
        if not values:
            return None
        a = np.array(values)
        return {'median': float(np.median(a)), 'min': float(a.min()), 'max': float(a.max())}

    first = spread([s['first_estimate_s'] for s in starts])
    active = spread([s['active_s'] for s in starts if s['active_s'] is not None])
    result = {'starts': starts, 'first_estimate_s': first, 'active_s': active}
    if as_json:
        print(json.dumps(result, indent=2))
        return 0
    said = ('active after median {median:.2f} s ({min:.2f}-{max:.2f}); '.format(**active)
            if active else '')
    print(f'{len(starts)} starts: {said}first estimate after median {first["median"]:.2f} s '
          f'({first["min"]:.2f}-{first["max"]:.2f})')
    return 0
