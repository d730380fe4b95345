"""
``sim_node``: the tethered-helicopter simulator, live.

::

    ros2 run tethered_ukf sim_node                      # experiment1, seed 1, 1x, /clock
    ros2 run tethered_ukf sim_node --ros-args -p scenario:=hover -p real_time_factor:=5.0
    ros2 run tethered_ukf sim_node --ros-args --params-file config/sim.yaml

It publishes the topics of :mod:`tethered_ukf.sim.topics` (sensors with the sensor-data
QoS, truth and platform reliable with depth 10, the constant sensor errors reliable and
transient-local) and ``/clock``, paced at ``real_time_factor`` simulated seconds per
wall-clock second (0: as fast as it can). Parameters are declared from
:data:`~tethered_ukf.sim.parameters.SIM_PARAMS`, with ``config/sim.yaml`` as defaults.
A sensor delayed by ``timing.<sensor>.delay_s`` is published at its stamp plus the delay,
after the IMU messages taken meanwhile, as a real driver delivers it
(``config/sim_realistic_timing.yaml``).
At the scenario's end it exits (or starts again with ``loop``); Ctrl-C stops it cleanly.

Closed loop. On a scenario with ``feedback: estimate`` (``experiment2``) the hover
controller flies on the commands of ``controller_node`` (``topics.tether_command``,
nav_msgs/Odometry, layout in :mod:`tethered_ukf.nodes.controller_node`), with the
scenario's held length straight above the anchor as its position reference, as the
offline loop :mod:`tethered_ukf.closed_loop` does. The simulation then steps one tick
(10 ms) at a time, and each controller step waits for its instant's wall-clock time, so
that the controller has had the previous tick's estimate to answer; it flies on the
newest command received. Until the first command arrives it holds the trim command
(:meth:`~tethered_ukf.tether_control.TetherController.hold_input`), as the offline loop
does before the first estimate. When commands stop (none has arrived for more than
``command_timeout_s`` of simulated time: the controller or the estimator stopped) it
falls back to the same trim command, warns once, and flies on the commands again as soon
as a new one arrives. Commands that keep arriving late (a loaded machine) are flown: their
age is reported, and the timeout judges arrivals, not ages. A step starved later than
20 ms goes on from its instant instead of catching up (a burst of steps would fly on one
stale command). Each controller step is published on ``topics.command_flown``
(sensor_msgs/TimeReference: the step's instant, the stamp of the command flown or zero,
``source`` ``command``, ``trim`` or ``timeout``), so that a recording says what every
step flew on. With ``wait_for_subscribers`` it also waits for a publisher of the
commands. At each run's end it logs the commands received, the steps flown on them and
held (of them timed out, in how many outages), and how old (simulated time since the
estimate's stamp) the commands flown on were.

No maths here: the node steps the very :class:`~tethered_ukf.sim.simulator.Simulation`
that ``tethered-ukf simulate`` writes to bags, and publishes the same serialised messages.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)

from tethered_ukf import bag
from tethered_ukf import quaternion as quat
from tethered_ukf.config import ConfigError, validate_value
from tethered_ukf.nodes.common import descriptor, message_class, node_arguments, node_parser
from tethered_ukf.sim.controller import ControllerInput
from tethered_ukf.sim.parameters import check_sim_parameters, load_sim_parameters, SIM_PARAMS
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.simulator import Simulation, SimulationError
from tethered_ukf.sim.topics import CLOCK, SimTopics
from tethered_ukf.tether_control import TetherController

__all__ = ['SimNode', 'TIME_REFERENCE', 'main']

#: The closed loop's counters: commands received and rejected, controller steps flown on
#: them and held at trim (before the first and in outages), steps and outages timed out,
#: and the wall time (ms) the simulation fell behind its pace and gave up (starved).
_LOOP_COUNTS = ('commands', 'rejected', 'flown', 'held', 'timed_out', 'outages', 'lag_ms')
#: Closed loop: a controller step this late (wall time, s) re-anchors the pace.
_MAX_LAG_S = 0.02
#: Per controller step, what it flew on (``topics.command_flown``).
TIME_REFERENCE = 'sensor_msgs/msg/TimeReference'

_QOS = {
    'sensor': qos_profile_sensor_data,
    'reliable': QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    'latched': QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL),
}


class SimNode(Node):
    """
    Publishes a simulated flight live.

    Raises
    ------
    tethered_ukf.config.ConfigError
        A bad parameter or scenario.
    tethered_ukf.sim.simulator.SimulationError
        A scenario the simulator cannot run.

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('sim_node', **kwargs)
        defaults = load_sim_parameters()
        self._specs = {s.name: s for s in SIM_PARAMS}
        values = {}
        for spec in SIM_PARAMS:
            try:
                param = self.declare_parameter(spec.name, defaults[spec.name], descriptor(spec))
            except Exception as exc:  # noqa: B902  rclpy raises several kinds; say which
                hint = (' (write floats with a decimal point, e.g. 20.0)'
                        if spec.kind.startswith('float') and 'INTEGER' in str(exc) else '')
                raise ConfigError(f'parameter {spec.name!r}: {exc}{hint}; allowed: '
                                  f'{spec.allowed()}') from exc
            values[spec.name] = validate_value(spec, param.value, 'ROS parameter')
        check_sim_parameters(values, 'ROS parameters')
        self.params = values
        self.real_time_factor = values['real_time_factor']
        self._rate_changed = threading.Event()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.scenario = Scenario.load(values['scenario'])
        #: Closed loop: the hover controller flies on controller_node's commands.
        self.closed_loop = self.scenario.feedback == 'estimate'
        # The pace of the current run: wall time of a simulated instant (both s).
        self._anchor = (time.monotonic(), 0.0)
        self._epoch_ns = 0
        self._command: tuple[int, ControllerInput] | None = None
        # The newest command a controller step has seen: its stamp, and that step (both ns).
        self._seen = (0, 0)
        self.loop_counts = dict.fromkeys(_LOOP_COUNTS, 0)
        self._command_timeout_ns = round(values['command_timeout_s'] * 1e9)
        self._timed_out = False                     # in an outage of the commands
        self._ages_s: list[float] = []
        self._command_sub = None
        if self.closed_loop:
            self._tether = TetherController(self.scenario.tether_length_m)
            self.sim = Simulation(values, self.scenario, feedback=self._feedback)
            self._command_sub = self.create_subscription(
                message_class(bag.ODOMETRY), values['topics.tether_command'], self._on_command,
                _QOS['reliable'])
            self._time_reference = message_class(TIME_REFERENCE)
            self._flown_pub = self.create_publisher(
                self._time_reference, values['topics.command_flown'], _QOS['reliable'])
        else:
            self.sim = Simulation(values, self.scenario)
        self.topics = SimTopics(self.sim)
        self._topic_pubs = {
            spec.topic: self.create_publisher(message_class(spec.msgtype), spec.topic,
                                              _QOS[spec.qos])
            for spec in self.topics.specs}
        self._imu_publisher = self._topic_pubs[self.topics.specs[0].topic]
        self._clock = self.create_publisher(message_class(bag.CLOCK), values['topics.clock'],
                                            _QOS['reliable'])
        self.get_logger().info(
            f'scenario {self.scenario.name} ({self.scenario.description}), '
            f'{self.sim.duration_s:g} s, seed {self.sim.seed}'
            f'{", ideal sensors" if self.sim.ideal_sensors else ""}, '
            f'real-time factor {self._rtf_text()}'
            + (f'; closed loop on the commands of {self._command_sub.topic_name}'
               if self.closed_loop else ''))
        if self.closed_loop and self.real_time_factor <= 0.0:
            self.get_logger().warning('closed loop at an unlimited rate: the commands lag '
                                      'the simulation by as much as it outpaces them')

    def _on_command(self, msg: Any) -> None:
        """Keep the newest command (spin thread); a non-finite one is counted, not flown."""
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        v, w = msg.twist.twist.linear, msg.twist.twist.angular
        joint = np.array([p.x, p.y, p.z])
        q = np.array([o.w, o.x, o.y, o.z])
        values = np.concatenate([joint, q, [v.x, v.y, v.z, w.x, w.y, w.z]])
        length = float(np.linalg.norm(joint))
        norm = float(np.linalg.norm(q))
        if not np.all(np.isfinite(values)) or length < 1e-6 or norm < 1e-6:
            self.loop_counts['rejected'] += 1
            if self.loop_counts['rejected'] == 1:
                self.get_logger().warning(
                    f'command stamped {stamp} ns not flown (counted, logged once): '
                    'non-finite, zero tether or zero quaternion')
            return
        self.loop_counts['commands'] += 1
        q = q / norm
        current = self._command
        if current is not None and current[0] >= stamp:
            return                                  # an older command after a newer one
        self._command = (stamp, ControllerInput(
            position_m=joint, velocity_m_s=quat.rotate(q, np.array([v.x, v.y, v.z])),
            quaternion=q, rates_rad_s=np.array([w.x, w.y, w.z]),
            tether_direction=joint / length,
            position_reference_m=self._tether.position_reference_m.copy()))

    def _feedback(self, t_s: float, state: list[float]) -> ControllerInput:
        """Return the hover controller's input at simulated time ``t_s`` (closed loop)."""
        rtf = self.real_time_factor
        if rtf > 0.0:
            # Wait for the instant: the controller answers the previous tick meanwhile.
            anchor_wall, anchor_sim = self._anchor
            now = time.monotonic()
            delay = anchor_wall + (t_s - anchor_sim) / rtf - now
            if delay > 0.0:
                time.sleep(delay)
            elif delay < -_MAX_LAG_S:
                # Starved (a loaded machine): go on from here at the pace instead of
                # catching up, which would fly a burst of steps on one stale command.
                self._anchor = (now, t_s)
                self.loop_counts['lag_ms'] += round(-delay * 1e3)
        now_ns = self._epoch_ns + round(t_s * 1e9)
        command = self._command
        counts = self.loop_counts
        if command is not None and command[0] != self._seen[0]:
            self._seen = (command[0], now_ns)        # it arrived since the last step
        if command is None or not self._epoch_ns <= command[0] <= now_ns:
            source = 'trim'
        elif now_ns - self._seen[1] > self._command_timeout_ns:
            source = 'timeout'
            if not self._timed_out:
                self._timed_out = True
                counts['outages'] += 1
                if counts['outages'] == 1:
                    self.get_logger().warning(
                        'commands stopped: none new since '
                        f'{(self._seen[1] - self._epoch_ns) * 1e-9:.2f} s, at {t_s:.2f} s '
                        '(command_timeout_s '
                        f'{self._command_timeout_ns * 1e-9:g}); holding trim until they '
                        'resume (logged once, counted in the summary)')
        else:
            source = 'command'
            if self._timed_out:
                self._timed_out = False
                if counts['outages'] == 1:
                    self.get_logger().info(f'commands resumed at {t_s:.2f} s')
        self._publish_flown(now_ns, command[0] if source == 'command' else 0, source)
        if source != 'command':
            counts['held'] += 1
            counts['timed_out'] += source == 'timeout'
            return self._tether.hold_input(self.scenario.yaw_reference(t_s))
        counts['flown'] += 1
        self._ages_s.append((now_ns - command[0]) * 1e-9)
        return command[1]

    def _publish_flown(self, step_ns: int, command_ns: int, source: str) -> None:
        msg = self._time_reference()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(step_ns, 1_000_000_000)
        msg.time_ref.sec, msg.time_ref.nanosec = divmod(command_ns, 1_000_000_000)
        msg.source = source
        try:
            self._flown_pub.publish(msg)
        except Exception:  # noqa: B902  rclpy's RCLError once Ctrl-C shut it down
            if rclpy.ok(context=self.context):
                raise

    def closed_loop_summary(self) -> str:
        """Say what the run's controller steps flew on (closed loop)."""
        c = self.loop_counts
        ages = np.array(self._ages_s)
        text = (f'closed loop: {c["commands"]} commands received, {c["rejected"]} rejected; '
                f'{c["flown"]} controller steps flown on them, {c["held"]} held trim '
                f'({c["timed_out"]} of them in {c["outages"]} outages, no command for more '
                f'than {self._command_timeout_ns * 1e-6:.0f} ms); the simulation fell '
                f'{c["lag_ms"] * 1e-3:.2f} s behind its pace, not caught up')
        if len(ages):
            text += (f'; command age (simulated time since its estimate) median '
                     f'{np.median(ages) * 1e3:.0f} ms, p99 '
                     f'{np.percentile(ages, 99) * 1e3:.0f} ms, max {ages.max() * 1e3:.0f} ms')
        return text

    def _rtf_text(self) -> str:
        return f'{self.real_time_factor:g}x' if self.real_time_factor > 0 else 'unlimited'

    def _on_set_parameters(self, parameters: list[Any]) -> SetParametersResult:
        for param in parameters:
            spec = self._specs.get(param.name)
            if spec is None:
                continue
            try:
                value = validate_value(spec, param.value, 'set parameter')
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if param.name == 'real_time_factor':
                self.real_time_factor = value
                self._rate_changed.set()
        return SetParametersResult(successful=True)

    def wait_for_subscribers(self) -> bool:
        """
        Block until the IMU topic has ``wait_for_subscribers`` subscribers (or shutdown).

        Then up to 2 s more until every sensor topic has as many.
        """
        wanted = self.params['wait_for_subscribers']
        if wanted <= 0:
            return True
        commands = self._command_sub
        self.get_logger().info(f'waiting for {wanted} subscriber(s) on '
                               f'{self._imu_publisher.topic_name}'
                               + (f' and a publisher on {commands.topic_name}'
                                  if commands is not None else ''))
        while rclpy.ok(context=self.context):
            if (self._imu_publisher.get_subscription_count() >= wanted
                    and (commands is None
                         or self.count_publishers(commands.topic_name) >= 1)):
                break
            time.sleep(0.05)
        else:
            return False
        # The estimator's other subscriptions are discovered a moment after its IMU one: a
        # first 10 Hz sample published before that is lost, and the estimator then starts
        # 0.1 s late, from other samples than a replay of the bag. Give them up to 2 s (a
        # sensor the estimator does not use, use_mag false, never gets one).
        sensors = [self._topic_pubs[spec.topic] for spec in self.topics.specs
                   if spec.qos == 'sensor']
        deadline = time.monotonic() + 2.0
        while (rclpy.ok(context=self.context) and time.monotonic() < deadline
               and any(p.get_subscription_count() < wanted for p in sensors)):
            time.sleep(0.05)
        return rclpy.ok(context=self.context)

    def run(self) -> int:
        """
        Publish the scenario (in a loop when ``loop`` is set) until its end or shutdown.

        Returns
        -------
        int
            0: the scenario ran to its end, or the node was shut down (Ctrl-C).

        """
        if not self.wait_for_subscribers():
            return 0
        sim, log = self.sim, self.get_logger()
        epoch = sim.epoch_ns
        run_ns = sim.n_ticks * sim.tick_ns
        while True:
            start = time.monotonic()
            if not self._publish_run(epoch):
                return 0
            wall = time.monotonic() - start
            log.info(f'scenario {self.scenario.name} done: {sim.duration_s:g} s simulated in '
                     f'{wall:.2f} s ({sim.duration_s / max(wall, 1e-9):.1f}x real time)')
            if self.closed_loop:
                log.info(self.closed_loop_summary())
            if not self.params['loop']:
                return 0
            epoch += run_ns

    def _publish_run(self, epoch_ns: int) -> bool:
        pubs, clock = self._topic_pubs, self._clock
        anchor_wall = time.monotonic()
        anchor_sim = 0.0
        self._anchor = (anchor_wall, anchor_sim)
        self._epoch_ns = epoch_ns
        self._command = None                        # a new run: no command of it yet
        self._seen = (0, epoch_ns)
        self.loop_counts.update(dict.fromkeys(_LOOP_COUNTS, 0))
        self._timed_out = False
        self._ages_s = []
        # Closed loop: one tick at a time, so that no step is simulated before its time.
        batches = self.sim.batches(ticks_per_batch=1 if self.closed_loop else 10,
                                   epoch_ns=epoch_ns)
        # Each message goes out at its delivery time (its stamp unless timing.* delays the
        # sensor), /clock at every tick before the messages due then.
        for delivery, stamp, topic, msg in self.topics.delivered(batches, clock=True):
            if not rclpy.ok(context=self.context):
                return False
            t_sim = (delivery - epoch_ns) * 1e-9
            if self._rate_changed.is_set():
                self._rate_changed.clear()
                anchor_wall, anchor_sim = time.monotonic(), t_sim
                self._anchor = (anchor_wall, anchor_sim)
                self.get_logger().info(f'real-time factor {self._rtf_text()}')
            rtf = self.real_time_factor
            if rtf > 0.0:
                delay = anchor_wall + (t_sim - anchor_sim) / rtf - time.monotonic()
                if delay > 0.0:
                    time.sleep(delay)
            try:
                if topic is CLOCK:
                    clock.publish(bag.serialize(bag.clock_message(stamp)))
                else:
                    pubs[topic].publish(bag.serialize(msg))
            except Exception:  # noqa: B902  rclpy's RCLError once Ctrl-C shut it down
                if rclpy.ok(context=self.context):
                    raise
                return False
        return True


def main(args: list[str] | None = None) -> int:
    """Entry point of ``sim_node``: returns the exit status."""
    # Before rclpy starts: --help prints the usage and exits, starting nothing.
    node_arguments(node_parser(
        'sim_node', 'The tethered-helicopter simulator, live: publishes the sensor topics, '
        'the platform odometry, the truth and /clock, paced at real_time_factor; the '
        'scenario parameter is a shipped name (experiment1, experiment2, hover) or a '
        'scenario file; on one with feedback: estimate (experiment2) the hover controller '
        'flies on the commands of controller_node (topics.tether_command).', SIM_PARAMS,
        'sim.yaml', 'tethered_ukf/sim/parameters.py'), args)
    rclpy.init(args=args)
    node = None
    spinner = None
    status = 0
    executor = SingleThreadedExecutor()
    try:
        node = SimNode()
        executor.add_node(node)
        # Parameter services and graph events run in the background; publishing paces
        # itself in this thread.
        spinner = threading.Thread(target=_spin, args=(executor,), name='sim_node spin')
        spinner.start()
        status = node.run()
    except (ConfigError, SimulationError) as exc:
        print(f'sim_node: error: {exc}', file=sys.stderr)
        status = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 0
    finally:
        # Stop the spinning thread before anything is destroyed under it.
        try:
            rclpy.try_shutdown()
        except RuntimeError:
            # rclpy's SIGINT handler shuts the context down in a thread of its own: on a
            # busy machine it can do so between try_shutdown's check and its shutdown
            # (RCLError "rcl_shutdown already called"). Shut down is shut down.
            if rclpy.ok():
                raise
        if spinner is not None:
            spinner.join(timeout=5.0)
        executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
    return status


def _spin(executor: SingleThreadedExecutor) -> None:
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


if __name__ == '__main__':
    sys.exit(main())
