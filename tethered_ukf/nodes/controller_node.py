"""
``controller_node``: the tether controller of experiment 2, live, flying on the estimate.

::

    ros2 run tethered_ukf controller_node
    controller_node --ros-args -r tether_controller/command:=/robot/hover_input
    controller_node --ros-args -p "tether_joint_names:=[q1, q2, q3]"

A client of the estimator's topics, as a flight computer's controller would be: it
subscribes to ``tethered_ukf/odom`` (nav_msgs/Odometry) and ``tethered_ukf/tether``
(sensor_msgs/JointState, the entries ``tether_joint_names``: by default the
estimator's ``tether_q1``, ``tether_q2``, ``tether_q3``) best effort with depth 10 (a
controller wants the newest estimate, never a retransmission of a stale one; best
effort matches the estimator's reliable publishers), pairs the two messages of each
estimate by their stamp (:meth:`tethered_ukf.tether_control.TetherState.from_records`),
and runs the tether law of :mod:`tethered_ukf.tether_control` on it.

Output: ``tether_controller/command``, nav_msgs/Odometry, reliable with depth 10, one per
estimate and stamped with it: the input of the helicopter's hover controller as the law
forms it (:meth:`~tethered_ukf.tether_control.TetherController.controller_input`):

* ``header.frame_id`` ``tether_anchor`` (the anchor PS, ENU axes), ``child_frame_id``
  ``base_link``;
* ``pose.position``: the tether joint PH relative to the anchor, ``q3 c3_N`` (m; not the
  centre of mass HO: the hover controller's position loop drives PH to its reference, the
  held length straight above the anchor, which makes the tether vertical whatever the
  helicopter's tilt);
* ``pose.orientation``: the attitude, ``base_link`` to ``tether_anchor``;
* ``twist.linear``: the velocity of HO relative to the anchor, in ``base_link`` axes
  (REP-105, as in ``tethered_ukf/odom``), m/s; ``twist.angular``: the body rates, rad/s.

The tether direction the hover controller's feed-forward needs is ``pose.position`` over
its norm. ``sim_node`` on a scenario with ``feedback: estimate`` takes these commands
(README "Topics"); the position reference, the held length, is the scenario's.

A pair that does not make a state (a JointState without ``q1``, ``q2``, ``q3``) is counted
and logged once, never raised; the node logs its counts when it stops.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.config import (check_controller_parameters, ConfigError, CONTROLLER_PARAMS,
                                 validate_value)
from tethered_ukf.nodes.common import (descriptor, message_class, node_arguments, node_parser,
                                       RELIABLE_QOS, run_program, spin_node, StopSignals)
from tethered_ukf.tether_control import tether_direction_enu, TetherState

__all__ = ['COMMAND_TOPIC', 'ControllerNode', 'main']

#: The commands' topic (remap it with ``-r``).
COMMAND_TOPIC = 'tether_controller/command'
#: Estimates kept per topic while their partner is awaited (the two arrive together).
_PENDING = 20

#: How a client subscribes to the estimates: the newest, best effort.
CLIENT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                        history=HistoryPolicy.KEEP_LAST)


class ControllerNode(Node):
    """
    Pairs each estimate's odometry and tether, publishes the hover controller's input.

    Attributes
    ----------
    counts
        ``odom``, ``tether``: messages received; ``commands``: published; ``rejected``:
        pairs that did not make a tether state; ``unpaired``: messages dropped without
        their partner.
    joint_names
        The JointState entries of q1, q2, q3 (``tether_joint_names``).

    Raises
    ------
    tethered_ukf.config.ConfigError
        A bad parameter.

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('controller_node', **kwargs)
        values = {}
        for spec in CONTROLLER_PARAMS:
            try:
                param = self.declare_parameter(spec.name, spec.default, descriptor(spec))
            except Exception as exc:  # noqa: B902  rclpy raises several kinds; say which
                raise ConfigError(f'parameter {spec.name!r}: {exc}; allowed: '
                                  f'{spec.allowed()}') from exc
            values[spec.name] = validate_value(spec, param.value, 'ROS parameter')
        check_controller_parameters(values, 'ROS parameter')
        self.joint_names = tuple(values['tether_joint_names'])
        self.counts = {'odom': 0, 'tether': 0, 'commands': 0, 'rejected': 0, 'unpaired': 0}
        self._pending: dict[str, dict[int, Any]] = {'odom': {}, 'tether': {}}
        self._last_stamp_ns: int | None = None
        self._warned = False
        self.create_subscription(message_class(bag.ODOMETRY), 'tethered_ukf/odom',
                                 lambda m: self._on_message('odom', m), CLIENT_QOS)
        self.create_subscription(message_class(bag.JOINT_STATE), 'tethered_ukf/tether',
                                 lambda m: self._on_message('tether', m), CLIENT_QOS)
        self._publisher = self.create_publisher(message_class(bag.ODOMETRY), COMMAND_TOPIC,
                                                RELIABLE_QOS)

    def _on_message(self, kind: str, msg: Any) -> None:
        self.counts[kind] += 1
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        other = 'tether' if kind == 'odom' else 'odom'
        partner = self._pending[other].pop(stamp, None)
        if partner is None:
            pending = self._pending[kind]
            pending[stamp] = msg
            if len(pending) > _PENDING:      # its partner was lost: forget the oldest
                del pending[min(pending)]
                self.counts['unpaired'] += 1
            return
        odom, tether = (msg, partner) if kind == 'odom' else (partner, msg)
        # Older halves still waiting will never be paired now (the two topics keep order).
        for pending in self._pending.values():
            for old in [s for s in pending if s < stamp]:
                del pending[old]
                self.counts['unpaired'] += 1
        self._command(stamp, odom, tether)

    def _command(self, stamp_ns: int, odom: Any, tether: Any) -> None:
        try:
            state = TetherState.from_records(bag.record_from_message(odom, bag.ODOMETRY),
                                             bag.record_from_message(tether, bag.JOINT_STATE),
                                             self.joint_names)
        except (bag.RecordError, ValueError) as exc:
            self.counts['rejected'] += 1
            if not self._warned:
                self._warned = True
                self.get_logger().warning(f'estimate not flown on (counted, logged once): {exc}')
            return
        if self._last_stamp_ns is not None and stamp_ns <= self._last_stamp_ns:
            return                          # an older estimate after a newer one: stale
        self._last_stamp_ns = stamp_ns
        self._publisher.publish(command_message(stamp_ns, state))
        self.counts['commands'] += 1

    def log_summary(self) -> None:
        """Log the counts (at shutdown)."""
        c = self.counts
        self.get_logger().info(
            f'received {c["odom"]} odometry and {c["tether"]} tether estimates; published '
            f'{c["commands"]} commands; rejected {c["rejected"]}, unpaired {c["unpaired"]}')


def command_message(stamp_ns: int, state: TetherState) -> Any:
    """
    Build the command (the hover controller's input) of one tether state.

    Parameters
    ----------
    stamp_ns
        The estimate's stamp, ns.
    state
        The tether state flown on.

    Returns
    -------
    nav_msgs.msg.Odometry
        The rclpy message (layout in the module notes).

    """
    q = quat.normalise(np.asarray(state.quaternion, dtype=float))
    joint = state.q3_m * tether_direction_enu(state.q1_rad, state.q2_rad, q)
    # The velocity in the body axes, as REP-105 puts an odometry's twist.
    body_velocity = quat.rotate_inverse(q, np.asarray(state.velocity_enu_m_s, dtype=float))
    msg = message_class(bag.ODOMETRY)()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = 'tether_anchor'
    msg.child_frame_id = 'base_link'
    p, o = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (float(v) for v in joint)
    o.w, o.x, o.y, o.z = (float(v) for v in q)
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    v.x, v.y, v.z = (float(c) for c in body_velocity)
    w.x, w.y, w.z = (float(c) for c in state.rates_body_rad_s)
    return msg


def main(args: list[str] | None = None) -> int:
    """Entry point of ``controller_node``: returns the exit status."""
    # Before rclpy starts: --help prints the usage and exits, starting nothing.
    node_arguments(node_parser(
        'controller_node', 'The tether controller of experiment 2, live: tethered_ukf/odom '
        'and tethered_ukf/tether in, the input of the hover controller (nav_msgs/Odometry: the '
        'tether joint relative to the anchor, attitude, velocity and rates) out on '
        f'{COMMAND_TOPIC}, for sim_node in closed loop.', CONTROLLER_PARAMS, '',
        'tethered_ukf/config.py'), args)
    return run_program('controller_node', args, _run)


def _run(stop: StopSignals) -> int:
    return spin_node(stop, ControllerNode())


if __name__ == '__main__':
    sys.exit(main())
