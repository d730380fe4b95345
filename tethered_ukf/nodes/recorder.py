"""
``recorder``: write chosen topics of a live system to a rosbag2 MCAP directory.

::

    recorder --out run1 --topics tethered_ukf/odom tethered_ukf/pose tethered_ukf/tether
    recorder --out run2 --topics /diagnostics:diagnostic_msgs/msg/DiagnosticArray
    recorder --out run3 --topics sim/truth/odom --ros-args -p use_sim_time:=true

``ros2 bag record`` is not available from PyPI; this records the way it does: raw
(serialised) subscriptions, each message written untouched by the ``rosbags`` writer of
:class:`tethered_ukf.bag.BagWriter` with its arrival time on the node clock as the log time
(sim time under ``use_sim_time``). Each topic is given as ``TOPIC`` or ``TOPIC:TYPE``.
The recorder waits (``--discovery-timeout``) for a publisher of every topic, and takes
the type from it when none is given, and its QoS: reliable only if every publisher is,
transient-local only if every publisher is, so that it matches them all. A topic without
a publisher by then is subscribed best effort if its type is known (best effort matches
any publisher) and left out otherwise. SIGINT or SIGTERM closes the bag properly.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from tethered_ukf import bag
from tethered_ukf.nodes.common import (message_class, node_arguments, node_parser,
                                       run_program, StopSignals)

__all__ = ['Recorder', 'main', 'parse_topic']


def parse_topic(text: str) -> tuple[str, str | None]:
    """
    Split ``TOPIC[:TYPE]``.

    Parameters
    ----------
    text
        A topic name, optionally followed by ``:package/msg/Name``.

    Returns
    -------
    tuple
        The fully qualified topic and the type (None when not given).

    """
    topic, sep, msgtype = text.partition(':')
    if not topic:
        raise ValueError(f'no topic name in {text!r}')
    return bag.topic_name(topic), (msgtype or None) if sep else None


class Recorder(Node):
    """
    Subscribes raw to topics and writes every message to a bag.

    Parameters
    ----------
    out
        The bag directory to create.
    topics
        ``(topic, msgtype or None)`` pairs.
    discovery_timeout_s
        How long to wait for the publishers.
    kwargs
        Passed to :class:`rclpy.node.Node`.

    """

    def __init__(self, out: str, topics: list[tuple[str, str | None]],
                 discovery_timeout_s: float = 10.0, **kwargs: Any) -> None:
        super().__init__('recorder', **kwargs)
        self._out = out
        self._wanted = dict(topics)
        self._timeout_s = discovery_timeout_s
        self.writer: bag.BagWriter | None = None
        self.counts: dict[str, int] = {}

    def discover(self, executor: SingleThreadedExecutor,
                 stop: StopSignals | None = None) -> list[tuple[str, str, str]]:
        """
        Wait for publishers and settle each topic's type and QoS kind.

        Parameters
        ----------
        executor
            Spun while waiting, so that discovery proceeds.
        stop
            Ends the wait early when a stop is requested.

        Returns
        -------
        list
            ``(topic, msgtype, qos kind)`` with the kind ``sensor``, ``reliable`` or
            ``latched`` (the profiles of :data:`tethered_ukf.bag.QOS_PROFILES`).

        """
        end = time.monotonic() + self._timeout_s
        while rclpy.ok(context=self.context) and not (stop is not None and stop.requested):
            found = {t for t in self._wanted if self.count_publishers(t) > 0}
            if len(found) == len(self._wanted) or time.monotonic() >= end:
                break
            executor.spin_once(timeout_sec=0.05)
        plan = []
        log = self.get_logger()
        for topic, msgtype in self._wanted.items():
            infos = self.get_publishers_info_by_topic(topic)
            types = {i.topic_type for i in infos}
            if msgtype is None:
                if len(types) != 1:
                    log.error(f'not recording {topic}: '
                              + ('no publisher, and no type given (TOPIC:TYPE)' if not types
                                 else f'publishers of several types {sorted(types)}'))
                    continue
                msgtype = types.pop()
            if not infos:
                log.warning(f'{topic}: no publisher yet; subscribing best effort')
                kind = 'sensor'
            elif all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                     and i.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                     for i in infos):
                kind = 'latched'
            elif all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos):
                kind = 'reliable'
            else:
                kind = 'sensor'
            plan.append((topic, msgtype, kind))
        return plan

    def start(self, plan: list[tuple[str, str, str]]) -> None:
        """
        Open the bag and subscribe to the planned topics.

        Parameters
        ----------
        plan
            What :meth:`discover` returned.

        """
        qos = {'sensor': QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT,
                                    history=HistoryPolicy.KEEP_LAST),
               'reliable': QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                      history=HistoryPolicy.KEEP_LAST),
               'latched': QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                     history=HistoryPolicy.KEEP_LAST)}
        self.writer = bag.BagWriter(self._out, plan)
        self.writer.__enter__()
        for topic, msgtype, kind in plan:
            self.create_subscription(message_class(msgtype), topic,
                                     functools.partial(self._write, topic), qos[kind], raw=True)
            self.counts[topic] = 0
        self.get_logger().info(f'recording to {self._out}: '
                               + ', '.join(f'{t} ({m}, {k})' for t, m, k in plan))

    def _write(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the bag."""
        if self.writer is not None:
            self.writer.__exit__(None, None, None)
            self.writer = None
            self.get_logger().info(f'wrote {self._out}: '
                                   + ', '.join(f'{t} x{n}' for t, n in self.counts.items()))


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    parser = node_parser(
        'recorder', 'Record ROS 2 topics to a rosbag2 MCAP directory.')
    parser.add_argument('--out', required=True, help='bag directory to create')
    parser.add_argument('--topics', nargs='+', required=True, metavar='TOPIC[:TYPE]',
                        help='topics to record, optionally with their type')
    parser.add_argument('--discovery-timeout', type=float, default=10.0, metavar='S',
                        help='seconds to wait for the publishers (default 10)')
    return parser


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder``: returns the exit status."""
    argv = sys.argv if args is None else args
    cli = node_arguments(build_parser(), argv)
    try:
        topics = [parse_topic(t) for t in cli.topics]
        if os.path.exists(cli.out):
            raise ValueError(f'{cli.out} exists already; not overwriting it')
    except ValueError as exc:
        print(f'recorder: error: {exc}', file=sys.stderr)
        return 2

    def body(stop: StopSignals) -> int:
        node = Recorder(cli.out, topics, cli.discovery_timeout)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            plan = node.discover(executor, stop)
            if stop.requested:
                return 0
            if not plan:
                print('recorder: error: nothing to record', file=sys.stderr)
                return 2
            node.start(plan)
            stop.spin(executor)
        finally:
            node.close()
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
        return 0

    return run_program('recorder', argv, body)


if __name__ == '__main__':
    sys.exit(main())
