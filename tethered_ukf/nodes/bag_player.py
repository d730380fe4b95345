"""
``bag_player``: play a rosbag2 directory onto ROS topics with the recorded timing.

::

    bag_player bags/experiment1_seed1 --clock          # then nodes with use_sim_time follow
    bag_player BAG --rate 3 --topics imu/data tether/joint_states magnetic_field altimeter
    bag_player BAG --loop --restamp                    # a live-looking, endless sensor feed

``ros2 bag play`` is not available from PyPI; this plays MCAP or sqlite3 bags with
``rosbags``. Messages go out serialised, exactly as stored, in log-time order, each at
its log time scaled by ``--rate``, with the QoS their recorded publishers offered
(``metadata.yaml``; reliable, depth 10 when the bag does not say). With ``--clock`` a
``rosgraph_msgs/Clock`` of each new log time is published on ``/clock`` just before the
messages logged at it (a bag's own ``/clock`` is then not played), so a node with
``use_sim_time`` sees the data time advance with the data.

Header stamps are kept, except that ``--restamp`` shifts every header stamp (and
``/clock``) by one offset so that the first message is stamped at the wall-clock time it
is played, as if the sensors were live; and ``--loop`` shifts each further pass by the
bag's duration so that time keeps running forward (a filter rejects stamps that go back).
A message whose first field is its stamp (a ``std_msgs/Header`` or a ``Clock``) is shifted
in its CDR bytes, where that stamp sits right after the encapsulation header; any other
is deserialised, restamped and serialised again (``rosbags``).
``--wait-for`` holds playback until the named topics have a subscriber.

At the end it logs, per topic, how late its messages went out against their schedule
(median, p99, max): with ``--restamp`` the stamps are that schedule, so this is the part of
a subscriber's latency from the stamp that the player itself adds, as a sensor's driver
would (``tethered-ukf latency`` reports the IMU topic's).
"""

from __future__ import annotations

import argparse
from array import array
import functools
import itertools
import struct
import sys
import time
from typing import Any, Sequence

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability

from tethered_ukf import bag
from tethered_ukf.nodes.common import (message_class, node_arguments, node_parser,
                                       run_program, StopSignals)

__all__ = ['BagPlayer', 'lateness_ms', 'main', 'restamped']

_CLOCK_TOPIC = '/clock'
_Time = bag.TYPESTORE.types['builtin_interfaces/msg/Time']


def _qos(profiles: list[Any]) -> QoSProfile:
    """Return the rclpy profile of recorded QoS profiles (reliable, depth 10 if unknown)."""
    if not profiles:
        return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    p = profiles[0]
    reliable = all(q.reliability != QosReliability.BEST_EFFORT for q in profiles)
    latched = all(q.durability == QosDurability.TRANSIENT_LOCAL for q in profiles)
    return QoSProfile(
        depth=max(int(p.depth), 1) if p.depth else 10, history=HistoryPolicy.KEEP_LAST,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _shift(time_msg: Any, offset_ns: int) -> Any:
    sec, nanosec = divmod(int(time_msg.sec) * 1_000_000_000 + int(time_msg.nanosec) + offset_ns,
                          1_000_000_000)
    return _Time(sec=sec, nanosec=nanosec)


def restamped(data: bytes, msgtype: str, offset_ns: int) -> bytes:
    """
    Shift a serialised message's header stamp (or a Clock's time) by ``offset_ns``.

    A message that starts with its header, and a Clock, is shifted in its bytes (the stamp
    follows the 4-byte encapsulation header); another type with a header through
    ``rosbags``.

    Parameters
    ----------
    data
        CDR bytes.
    msgtype
        Its type.
    offset_ns
        The shift, ns.

    Returns
    -------
    bytes
        The restamped message, or ``data`` itself when it has no stamp or its type is
        unknown to ``rosbags``.

    """
    if offset_ns == 0:
        return data
    if len(data) >= 12 and data[0] == 0 and data[1] in (0, 1) and _stamp_first(msgtype):
        # CDR (big or little endian): int32 sec, uint32 nanosec right after the
        # encapsulation header, at their natural alignment
        layout = '<iI' if data[1] == 1 else '>iI'
        sec, nanosec = struct.unpack_from(layout, data, 4)
        sec, nanosec = divmod(sec * 1_000_000_000 + nanosec + offset_ns, 1_000_000_000)
        if -2 ** 31 <= sec < 2 ** 31:
            out = bytearray(data)
            struct.pack_into(layout, out, 4, sec, nanosec)
            return bytes(out)
    try:
        msg = bag.TYPESTORE.deserialize_cdr(data, msgtype)
    except Exception:  # noqa: B902  a type rosbags cannot read is played unchanged
        return data
    if hasattr(msg, 'header'):
        msg.header.stamp = _shift(msg.header.stamp, offset_ns)
    elif msgtype == bag.CLOCK:
        msg.clock = _shift(msg.clock, offset_ns)
    else:
        return data
    return bag.serialize(msg)


@functools.lru_cache(maxsize=None)
def _stamp_first(msgtype: str) -> bool:
    """Whether ``msgtype`` is a Clock or starts with a header, whose stamp leads its CDR."""
    # exactly the types the deserialising route shifts (a Log's or a ParameterEvent's
    # leading time is not a header stamp: played unchanged, as before)
    fields = bag.TYPESTORE.fielddefs.get(msgtype, ((), ()))[1]
    return msgtype == bag.CLOCK or (bool(fields) and fields[0][0] == 'header'
                                    and fields[0][1][1] == 'std_msgs/msg/Header')


def lateness_ms(late_s: Sequence[float]) -> dict[str, float]:
    """Return the median, p99 and max of publication delays (s) in ms (empty: NaN)."""
    if not len(late_s):
        return {'median': float('nan'), 'p99': float('nan'), 'max': float('nan')}
    ms = np.asarray(late_s, dtype=float) * 1e3
    return {'median': float(np.median(ms)), 'p99': float(np.percentile(ms, 99)),
            'max': float(ms.max())}


class BagPlayer(Node):
    """
    Publishes one bag's topics.

    Parameters
    ----------
    reader
        The open bag.
    topics
        Topics to play (None: all).
    clock
        Publish ``/clock``.
    kwargs
        Passed to :class:`rclpy.node.Node`.

    """

    def __init__(self, reader: bag.BagReader, topics: list[str] | None, clock: bool,
                 **kwargs: Any) -> None:
        super().__init__('bag_player', **kwargs)
        self.reader = reader
        have = reader.topics
        wanted = [bag.topic_name(t) for t in topics] if topics else list(have)
        missing = [t for t in wanted if t not in have]
        if missing:
            raise bag.BagError(f'bag {reader.path} has no topic {", ".join(missing)}; it has: '
                               + ', '.join(sorted(have)))
        if clock and _CLOCK_TOPIC in wanted:
            wanted.remove(_CLOCK_TOPIC)
        self.publishers_by_topic = {}
        for topic in wanted:
            try:
                cls = message_class(have[topic])
            except ValueError as exc:
                self.get_logger().warning(f'not playing {topic}: {exc}')
                continue
            self.publishers_by_topic[topic] = self.create_publisher(
                cls, topic, _qos(reader.offered_qos(topic)))
        if not self.publishers_by_topic:
            raise bag.BagError(f'nothing to play from {reader.path}')
        self.clock = (self.create_publisher(message_class(bag.CLOCK), _CLOCK_TOPIC,
                                            QoSProfile(depth=10,
                                                       reliability=ReliabilityPolicy.RELIABLE))
                      if clock else None)
        self.played = 0
        #: Per topic, how late its last 100000 to 200000 messages went out against their
        #: schedule, s.
        self.late_s: dict[str, array[float]] = {t: array('d') for t in self.publishers_by_topic}

    def wait_for(self, topics: list[str], stop: StopSignals) -> bool:
        """
        Wait until each of ``topics`` (played ones or ``/clock``) has a subscriber.

        Parameters
        ----------
        topics
            Topic names.
        stop
            Ends the wait when a stop is requested.

        Returns
        -------
        bool
            False when stopped first.

        """
        pubs = []
        for topic in topics:
            name = bag.topic_name(topic)
            pub = self.clock if name == _CLOCK_TOPIC else self.publishers_by_topic.get(name)
            if pub is None:
                raise bag.BagError(f'--wait-for {name}: not a played topic')
            pubs.append(pub)
        self.get_logger().info('waiting for subscribers on ' + ', '.join(topics))
        while not stop.requested:
            if all(p.get_subscription_count() > 0 for p in pubs):
                return True
            time.sleep(0.02)
        return False

    def play(self, stop: StopSignals, rate: float = 1.0, start_offset_s: float = 0.0,
             duration_s: float | None = None, loop: bool = False,
             restamp: bool = False) -> bool:
        """
        Publish the bag (once, or until stopped with ``loop``).

        Parameters
        ----------
        stop
            Ends playback when a stop is requested.
        rate
            Playback speed, log-time seconds per wall-clock second.
        start_offset_s
            Skip this much of the bag's start, s.
        duration_s
            Play only this much, s (None: to the end).
        loop
            Start again at the end, time shifted forward by the played span.
        restamp
            Shift stamps so that the first message is stamped now (system clock).

        Returns
        -------
        bool
            True if it played to the end, False if stopped.

        """
        start_ns = self.reader.start_ns + int(start_offset_s * 1e9)
        stop_ns = None if duration_s is None else start_ns + int(duration_s * 1e9)
        topics = list(self.publishers_by_topic)
        shift0 = time.time_ns() - start_ns if restamp else 0
        wall0 = time.monotonic()
        span_ns = None
        late_s = self.late_s
        for n_loop in itertools.count():
            first = last = None
            steps: list[int] = []
            loop_ns = 0 if span_ns is None else n_loop * span_ns
            shift = shift0 + loop_ns
            last_clock = None
            for topic, log_ns, msgtype, data in self.reader.raw_messages(
                    topics, start_ns=start_ns, stop_ns=stop_ns):
                if first is None:
                    first = log_ns
                elif log_ns != last and len(steps) < 1000:
                    steps.append(log_ns - last)
                last = log_ns
                due = wall0 + (log_ns - start_ns + loop_ns) * 1e-9 / rate
                if not self._wait_until(due, stop):
                    return False
                if self.clock is not None and log_ns != last_clock:
                    self.clock.publish(bag.serialize(bag.clock_message(log_ns + shift)))
                    last_clock = log_ns
                self.publishers_by_topic[topic].publish(restamped(data, msgtype, shift))
                late = late_s[topic]
                late.append(time.monotonic() - due)
                if len(late) >= 200_000:
                    del late[:100_000]
                self.played += 1
            if not loop or first is None:
                return True
            if span_ns is None:
                # The next pass starts one typical message interval after this one ends.
                span_ns = last - start_ns + (int(np.median(steps)) if steps else 1_000_000)

    def flush(self, timeout_s: float = 1.0) -> None:
        """
        Let the last messages reach their subscribers before the node goes away.

        Parameters
        ----------
        timeout_s
            Longest wait for the reliable topics' acknowledgements, s.

        """
        for pub in list(self.publishers_by_topic.values()) + [self.clock]:
            if pub is not None and pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                pub.wait_for_all_acked(Duration(seconds=timeout_s))
        # Best-effort messages have no acknowledgement: give the last ones a moment.
        time.sleep(0.2)

    @staticmethod
    def _wait_until(deadline: float, stop: StopSignals) -> bool:
        while True:
            if stop.requested:
                return False
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return True
            time.sleep(min(remaining, 0.1))


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser."""
    parser = node_parser(
        'bag_player', 'Play a rosbag2 directory (MCAP or sqlite3) onto ROS topics with the '
                      'recorded timing.')
    parser.add_argument('bag', help='rosbag2 directory')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (default 1)')
    parser.add_argument('--loop', action='store_true',
                        help='play again at the end, with time running on')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='topics to play (default: all)')
    parser.add_argument('--clock', action='store_true',
                        help='publish /clock at the log times (for use_sim_time)')
    parser.add_argument('--restamp', action='store_true',
                        help='shift stamps so that the data looks live (system clock)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help="skip the bag's first S seconds")
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='play only S seconds')
    parser.add_argument('--wait-for', nargs='+', default=[], metavar='TOPIC',
                        help='wait until these topics have a subscriber before playing')
    parser.add_argument('--delay', type=float, default=0.0, metavar='S',
                        help='wait S seconds before playing (after --wait-for)')
    return parser


def main(args: list[str] | None = None) -> int:
    """Entry point of ``bag_player``: returns the exit status."""
    argv = sys.argv if args is None else args
    cli = node_arguments(build_parser(), argv)
    if not cli.rate > 0.0:
        print('bag_player: error: --rate must be positive', file=sys.stderr)
        return 2

    def body(stop: StopSignals) -> int:
        with bag.BagReader(cli.bag) as reader:
            node = BagPlayer(reader, cli.topics, cli.clock)
            try:
                return _play(node, cli, stop)
            finally:
                node.destroy_node()

    return run_program('bag_player', argv, body)


def _play(node: BagPlayer, cli: argparse.Namespace, stop: StopSignals) -> int:
    log = node.get_logger()
    if cli.wait_for and not node.wait_for(cli.wait_for, stop):
        return 0
    if cli.delay > 0.0 and not BagPlayer._wait_until(time.monotonic() + cli.delay, stop):
        return 0
    log.info(f'playing {node.reader.path} ({len(node.publishers_by_topic)} topics'
             f'{", /clock" if cli.clock else ""}) at {cli.rate:g}x'
             f'{", looping" if cli.loop else ""}{", restamped" if cli.restamp else ""}')
    started = time.monotonic()
    done = node.play(stop, cli.rate, cli.start_offset, cli.duration, cli.loop, cli.restamp)
    played_s = time.monotonic() - started
    node.flush()
    log.info(f'{"played" if done else "stopped after"} {node.played} messages in '
             f'{played_s:.3f} s')
    for topic, late_s in node.late_s.items():
        if late_s:
            late = lateness_ms(late_s[-100_000:])
            log.info(f'{topic} published after its schedule: median {late["median"]:.3f} ms, '
                     f'p99 {late["p99"]:.3f} ms, max {late["max"]:.3f} ms')
    return 0


if __name__ == '__main__':
    sys.exit(main())
