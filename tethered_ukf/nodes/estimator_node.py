"""
``estimator_node``: the SR-UKF estimator, live.

::

    ros2 run tethered_ukf estimator_node --ros-args --params-file config/estimator.yaml
    estimator_node --ros-args -p use_sim_time:=true     # beside sim_node, bag_player --clock

A thin adapter around :class:`tethered_ukf.estimator.Estimator`, the very object that the
offline replay drives; every computation stays there, and messages are converted by
:mod:`tethered_ukf.conversions` on both paths.

Inputs (DESIGN §6, sensor-data QoS): ``imu/data``, ``tether/joint_states`` (names from
``encoder_joint_names``), ``magnetic_field``, ``altimeter`` and, optional,
``platform/odom``, whose use ``platform_motion`` selects (``known``, ``unknown`` or
``auto``: known while it arrives).

Outputs (reliable, depth 10, stamped with the IMU sample each estimate describes):
``tethered_ukf/odom`` (nav_msgs/Odometry: pose of ``base_link`` in the anchor frame with
its 6x6 covariance, twist in ``base_link``), ``tethered_ukf/pose`` (PoseStamped) and
``tethered_ukf/tether`` (JointState ``q1``, ``q2`` rad and ``q3`` m in ``position``, their
standard deviations in ``effort``); ``/diagnostics`` at 1 Hz; service ``~/reset``
(std_srvs/Trigger) reinitialises the filter from the next measurements; ``~/set_state``
(rcl_interfaces/SetParameters, the convention of :mod:`tethered_ukf.set_state`)
reinitialises it from a given tether state and attitude. TF (``publish_tf``,
when tf2_ros is importable): ``tether_anchor -> base_link`` at every estimate, the
platform frame -> ``tether_anchor`` at every platform odometry message, and the static
``base_link`` -> sensor frames of the mounting (``publish_sensor_tf``).

Timing (README "Timing"). Subscriptions are raw, deserialised by ``rosbags`` as the
offline replay reads a bag. Each message is converted and given to the estimator at once,
in the subscription callback, by the replay's own rule
(:func:`tethered_ukf.scheduling.feed`): after every accepted IMU sample the estimator
ticks and the estimate stamped with that sample is published. The estimator fuses on a
horizon ``timing.fusion_lag_s`` behind the newest IMU sample and carries its estimate
forward to that sample (:mod:`tethered_ukf.horizon`, :mod:`tethered_ukf.outputs`), so
samples arriving late or in any order within the lag give the estimates of the replay,
while the latency from an IMU message to its estimate is the step alone. No timer feeds
the filter, so neither the node clock nor ``/clock`` affects what is estimated; the node
reports its rate, latency and step time in its diagnostics and when it stops.

Robustness: a message that cannot be converted is counted (never raised); the estimator
rejects and counts bad samples; resets and platform-mode switches are logged; the
diagnostics say ERROR when the IMU is stale or the estimates stop, WARN for a missing
aiding sensor, a reset, rejected or lost samples, and not being initialised.
"""

from __future__ import annotations

import array
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
import functools
import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped
import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import parameter_value_to_python
from std_srvs.srv import Trigger
from tethered_ukf import bag, srukf_kernel
from tethered_ukf.bag.cdr import decode_record
from tethered_ukf.bag.tf import odometry_transforms, Transform, transform_from_message
from tethered_ukf.config import ConfigError, ESTIMATOR_PARAMS, ParamSpec, validate_value
from tethered_ukf.conversions import (estimate_cdr, estimate_transforms, Frames,
                                      INPUT_TOPIC_PARAMETERS, INPUT_TYPES, OUTPUT_TYPES)
from tethered_ukf.estimator import Estimate, Estimator, EstimatorSettings, MEASUREMENT_ROWS
from tethered_ukf.mounting import (MOUNTED_SENSORS, mounting_parameters_from_transforms,
                                   SampleConverter, sensor_transforms)
from tethered_ukf.nodes.common import (descriptor, message_class, node_arguments, node_parser,
                                       RELIABLE_QOS, run_program, sensor_qos, spin_node,
                                       StopSignals)
from tethered_ukf.noise_estimation import measured_text
from tethered_ukf.scheduling import feed
from tethered_ukf.set_state import state_from_values
from threadpoolctl import threadpool_info, threadpool_limits

__all__ = ['EstimatorNode', 'blas_threads', 'main', 'transform_stamped']

_OK, _WARN, _ERROR = (ord(DiagnosticStatus.OK), ord(DiagnosticStatus.WARN),
                      ord(DiagnosticStatus.ERROR))
_LEVEL_NAMES = {_OK: 'OK', _WARN: 'WARN', _ERROR: 'ERROR'}
_HEALTH_LEVELS = {'ok': _OK, 'warn': _WARN, 'error': _ERROR}
#: The node does not wait for the compiled SR-UKF step (read from numba's cache: 0.4-0.8 s
#: quiet, 2.2 s on a loaded machine): it loads while the start collects its 0.5 s window,
#: and the filter runs on numpy until it is ready, then switches (equal estimates to
#: rounding). Waiting cost the first estimate up to 1 s, twice (the node's first
#: estimator and the one of its configure transition each waited).
KERNEL_WAIT_S = 0.0


@dataclass
class _Input:
    """What the diagnostics say about one input topic."""

    topic: str
    received: int = 0
    lost: int = 0
    last_stamp_s: float | None = None
    last_accepted_wall_s: float | None = None
    last_accepted_stamp_s: float | None = None
    window_received: int = 0
    window_first_stamp_s: float | None = None
    reported_rejected: int = 0
    reported_lost: int = 0


@dataclass
class _Window:
    """Figures since the last diagnostics message."""

    started_wall_s: float
    estimates: int = 0
    first_stamp_s: float | None = None
    last_stamp_s: float | None = None
    step_s: list[float] = field(default_factory=list)
    #: the ticks that ran a start's window (initial.replay_window): a one-off, outside the
    #: mean that says whether the steps leave a margin in the period
    start_step_s: list[float] = field(default_factory=list)
    latency_stamp_s: list[float] = field(default_factory=list)
    latency_wall_s: list[float] = field(default_factory=list)
    nis: dict[str, list[float]] = field(default_factory=dict)
    resets: list[str] = field(default_factory=list)
    health_level: int = 0
    health_reasons: tuple[str, ...] = ()


def _python_value(value: Any) -> Any:
    """ROS parameter value as the schema expects it (arrays as lists)."""
    if isinstance(value, (array.array, np.ndarray)):
        return list(value.tolist())
    return value


def _percentile_ms(values: Iterable[float], q: float) -> float:
    data = np.fromiter(values, dtype=float)
    return float(np.percentile(data, q) * 1e3) if data.size else math.nan


def transform_stamped(t: Transform) -> TransformStamped:
    """Convert a :class:`~tethered_ukf.bag.tf.Transform` to the rclpy message tf2_ros sends."""
    msg = TransformStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(t.stamp_ns), 1_000_000_000)
    msg.header.frame_id = t.parent
    msg.child_frame_id = t.child
    tr, rot = msg.transform.translation, msg.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in t.translation_m)
    rot.w, rot.x, rot.y, rot.z = (float(v) for v in t.rotation_wxyz)
    return msg


def blas_threads() -> int:
    """Return the largest thread count of the loaded BLAS/OpenMP libraries (1 if none)."""
    return max([int(lib.get('num_threads', 1)) for lib in threadpool_info()] or [1])


class _BlasThreads:
    """
    :func:`blas_threads`, asked again at most every ``refresh_s``.

    It scans the loaded libraries: about 1.5 % of the node's CPU when the 1 Hz diagnostics
    asked it each time.
    """

    def __init__(self, refresh_s: float = 30.0) -> None:
        self.refresh_s = refresh_s
        self._asked_s = -math.inf
        self._value = 1

    def __call__(self) -> int:
        now = time.monotonic()
        if now - self._asked_s >= self.refresh_s:
            self._value, self._asked_s = blas_threads(), now
        return self._value


class EstimatorNode(LifecycleNode):
    """
    The estimator as a ROS 2 node (see the module documentation).

    Parameters
    ----------
    kwargs
        Passed to :class:`rclpy.lifecycle.LifecycleNode` (``context``,
        ``parameter_overrides``, ...).

    A lifecycle node (``~/change_state``, ...): its topics, services and diagnostics
    exist from the start, but input messages reach the estimator only while it is
    active; they are counted as ``inactive`` rejections otherwise. ``configure`` makes a
    new estimator from the current parameters, ``cleanup`` drops it. With ``autostart``
    (default) it configures and activates itself at once, so ``ros2 run`` just works.

    Attributes
    ----------
    values
        The validated parameter values, by dotted name (as
        :func:`tethered_ukf.config.load_parameters` returns them).
    settings
        The estimator settings built from them.
    est
        The estimator.
    published
        Estimates published.
    sent
        Messages written, by output (``odom``, ``pose``, ...): an output is encoded and
        written only while it has a subscriber.

    Raises
    ------
    tethered_ukf.config.ConfigError
        A parameter that cannot be used, with the reason.

    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('estimator_node', **kwargs)
        self._specs: dict[str, ParamSpec] = {s.name: s for s in ESTIMATOR_PARAMS}
        self.values = {spec.name: self._declare(spec) for spec in ESTIMATOR_PARAMS}
        try:
            self.settings = EstimatorSettings.from_parameters(self.values)
        except ValueError as exc:
            raise ConfigError(f'estimator parameters: {exc}') from exc
        self._staged: tuple[dict[str, Any], EstimatorSettings] | None = None
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self.est = Estimator(self.settings, kernel_wait_s=KERNEL_WAIT_S)
        self.frames = Frames.from_parameters(self.values)
        self._converter = SampleConverter.from_parameters(self.values)
        self._period_s = 1.0 / self.settings.rate_hz
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        self.inputs: dict[str, _Input] = {}
        for sensor, msgtype in INPUT_TYPES.items():
            if sensor in self.settings.switched_off:     # use_mag, use_altimeter false
                continue
            topic = self.values[INPUT_TOPIC_PARAMETERS[sensor]]
            subscription = self.create_subscription(
                message_class(msgtype), topic,
                functools.partial(self._on_message, sensor, msgtype),
                # deep: a busy flight computer may stall the executor for a while
                sensor_qos(depth=500), raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    message_lost=functools.partial(self._on_lost, sensor)))
            self.inputs[sensor] = _Input(subscription.topic_name)
        self._outputs = {
            key: self.create_publisher(message_class(msgtype), self.values[f'topics.{key}'],
                                       RELIABLE_QOS)
            for key, msgtype in OUTPUT_TYPES.items()}
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', RELIABLE_QOS)
        self.tf_broadcaster = self._start_tf()
        self._tf_buffer = self._start_tf_mounting()
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetParameters, '~/set_state', self._on_set_state)

        self.published = 0
        self.sent = dict.fromkeys(self._outputs, 0)    # messages written, by output
        self.imu_gaps = 0
        self._blas_threads = _BlasThreads()
        self._last_imu_stamp: float | None = None
        self._window = _Window(time.monotonic())
        self._run = {'step_s': deque(maxlen=100_000), 'latency_stamp_s': deque(maxlen=100_000),
                     'latency_wall_s': deque(maxlen=100_000)}
        self._first_stamp_s: float | None = None
        self._last_stamp_s: float | None = None
        self._node_time_at_diagnostics: float | None = None
        self._level = _OK
        self.create_timer(1.0, self._on_diagnostics, clock=self._steady)
        self.active = False
        # the start-up line says which path runs; a kernel still loading is said once ready
        self._kernel_reported = self.est.kernel is None or self.est.kernel.ready
        if self.values['autostart']:
            self.trigger_configure()
            self.trigger_activate()
        self.get_logger().info(
            f'estimating at {self.settings.rate_hz:g} Hz on the '
            f'{"simulated" if self._use_sim_time() else "system"} clock, platform motion '
            f'{self.settings.platform_motion}; inputs '
            + ', '.join(i.topic for i in self.inputs.values()) + '; outputs '
            + ', '.join(p.topic_name for p in self._outputs.values())
            + f'; SR-UKF step: {srukf_kernel.describe(self.est.kernel)}')

    # -- lifecycle ----------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Make a new estimator from the current parameters."""
        self.est = Estimator(self.settings, kernel_wait_s=KERNEL_WAIT_S)
        self._last_imu_stamp = None
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Give the input messages to the estimator from now on."""
        self.active = True
        self.get_logger().info('active: estimating')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop estimating; the filter keeps its state (a reactivation may reset it)."""
        self.active = False
        self.get_logger().info('inactive: input messages are counted, not estimated')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Drop the filter; configure makes a new one."""
        self.est.reset('lifecycle cleanup')
        return TransitionCallbackReturn.SUCCESS

    def _start_tf(self) -> Any:
        """Start the TF broadcasters when ``publish_tf`` asks and tf2_ros is installed."""
        if not self.values['publish_tf']:
            return None
        try:
            # Lazily: tf2_ros comes with a ROS install (tf2_ros_py), not with the PyPI
            # wheels; without it the node runs, without TF.
            from tf2_ros import StaticTransformBroadcaster, TransformBroadcaster
        except ImportError as exc:
            self.get_logger().warning(f'publish_tf: tf2_ros is not importable ({exc}); no '
                                      'TF is broadcast (install ros-jazzy-tf2-ros-py)')
            return None
        # With mounting.from_tf the sensor frames are someone else's (a URDF): not sent.
        if self.values['publish_sensor_tf'] and not self.values['mounting.from_tf']:
            self._tf_static = StaticTransformBroadcaster(self)
            self._tf_static.sendTransform([transform_stamped(t) for t in sensor_transforms(
                self.values, self.get_clock().now().nanoseconds)])
        return TransformBroadcaster(self)

    def _start_tf_mounting(self) -> Any:
        """
        With ``mounting.from_tf``: a tf2 buffer and listener for the sensors' mounting.

        Raises
        ------
        tethered_ukf.config.ConfigError
            tf2_ros is not importable (no ROS install: the PyPI wheels lack it).

        """
        #: Mounted sensors whose transform from base_link is still awaited.
        self._tf_wanted = {s for s in MOUNTED_SENSORS if s in self.inputs} \
            if self.values['mounting.from_tf'] else set()
        self._tf_values: dict[str, Any] = {}
        if not self._tf_wanted:
            return None
        try:
            # Lazily, as for publish_tf: tf2_ros comes with a ROS install only.
            from tf2_ros import Buffer, TransformListener
        except ImportError as exc:
            raise ConfigError(
                f"parameter 'mounting.from_tf' = True needs tf2_ros, which is not importable "
                f'({exc}): it comes with a ROS 2 install (ros-jazzy-tf2-ros-py), not with '
                'pip; set mounting.from_tf false and give mounting.imu_rpy_deg, '
                'mounting.magnetometer_rpy_deg and geometry.imu_from_com_m') from None
        buffer = Buffer()
        self._tf_listener = TransformListener(buffer, self)
        self.get_logger().info(f'mounting.from_tf: waiting for /tf_static '
                               f'{self.values["frames.base_link"]} -> the frame_id of '
                               f'{", ".join(sorted(self._tf_wanted))}')
        return buffer

    def _mounting_known(self, sensor: str, frame_id: str) -> bool:
        """
        ``mounting.from_tf``: whether the mounting is known; look ``sensor``'s up if not.

        Until every mounted sensor's transform has been found, their samples are rejected
        (``mounting not in /tf_static yet``): the converter would rotate them by the
        parameters. Then the mounting becomes the parameter values the transforms give
        (:func:`tethered_ukf.mounting.mounting_parameters_from_transforms`), and the
        estimator, which has had no IMU sample yet, is made again with them.
        """
        if sensor in self._tf_wanted:
            base = self.values['frames.base_link']
            try:
                from rclpy.time import Time
                msg = self._tf_buffer.lookup_transform(base, frame_id, Time())
                self._tf_values.update(mounting_parameters_from_transforms(
                    {sensor: transform_from_message(msg)}, base, {sensor: frame_id}))
            except ValueError as exc:
                self.est.reject(sensor, 'bad mounting transform')
                if self.est.rejected[(sensor, 'bad mounting transform')] == 1:
                    self.get_logger().warning(f'mounting.from_tf: {exc} (logged once)')
                return False
            except Exception:  # noqa: B902  tf2's Lookup/Connectivity/ExtrapolationException
                self.est.reject(sensor, 'mounting not in /tf_static yet')
                return False
            self._tf_wanted.discard(sensor)
            self.get_logger().info(
                f'mounting.from_tf: {base} -> {frame_id}: '
                + ', '.join(f'{k} {v}' for k, v in self._tf_values.items() if sensor in k
                            or (sensor == 'imu' and k.startswith('geometry'))))
            if not self._tf_wanted:
                values = {**self.values, **self._tf_values}
                self.values, self.settings = values, EstimatorSettings.from_parameters(values)
                self._converter = SampleConverter.from_parameters(values)
                # Made again with the TF's mounting; its rejections so far carried over (the
                # diagnostics count them), and the compiled step awaited no longer than at
                # start, never for a whole compile inside this callback.
                waited = self.est
                self.est = Estimator(self.settings, kernel_wait_s=KERNEL_WAIT_S)
                self.est.rejected.update(waited.rejected)
        if self._tf_wanted:
            self.est.reject(sensor, 'mounting not in /tf_static yet')
            return False
        return True

    # -- parameters ---------------------------------------------------------------------
    def _declare(self, spec: ParamSpec) -> Any:
        try:
            param = self.declare_parameter(spec.name, spec.default, descriptor(spec))
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            hint = (' (write floats with a decimal point, e.g. 100.0)'
                    if spec.kind.startswith('float') and 'INTEGER' in str(exc) else '')
            raise ConfigError(f'parameter {spec.name!r}: {exc}{hint}; allowed: '
                              f'{spec.allowed()}') from None
        return validate_value(spec, _python_value(param.value), 'ROS parameter')

    def _validate_parameters(self, parameters: list[Any]) -> SetParametersResult:
        """Refuse a change the schema does not allow, with the reason (before it is set)."""
        values = dict(self.values)
        ours = False
        for param in parameters:
            spec = self._specs.get(param.name)
            if spec is None:
                continue
            ours = True
            try:
                values[param.name] = validate_value(spec, _python_value(param.value),
                                                    'set parameter')
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if ours:
            try:
                self._staged = (values, EstimatorSettings.from_parameters(values))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Any]) -> None:
        """Adopt an accepted change: noise at once, ``initial.*`` at the next initialisation."""
        if self._staged is None:
            return
        values, settings = self._staged
        self._staged = None
        changed = {k: v for k, v in values.items() if self.values[k] != v}
        self.values, self.settings = values, settings
        self.est.set_noise(settings)
        if changed:
            self.get_logger().info('parameters changed: '
                                   + ', '.join(f'{k} = {v}' for k, v in changed.items()))

    def _use_sim_time(self) -> bool:
        return bool(self.get_parameter('use_sim_time').value)

    # -- inputs ---------------------------------------------------------------------------
    def _on_message(self, sensor: str, msgtype: str, data: bytes) -> None:
        stats = self.inputs[sensor]
        stats.received += 1
        stats.window_received += 1
        if not self.active:
            self.est.reject(sensor, 'inactive')
            return
        try:
            # The offline replay's deserialisers: the fixed-layout one (tethered_ukf.bag.cdr),
            # and rosbags' (a quarter of rclpy's cost) for what that one declines.
            record = decode_record(data, msgtype)
            if record is None:
                record = bag.record_from_message(bag.TYPESTORE.deserialize_cdr(data, msgtype),
                                                 msgtype)
            if self._tf_wanted and sensor in MOUNTED_SENSORS \
                    and not self._mounting_known(sensor, record.frame_id):
                return
            sample = self._converter.convert(self.est, sensor, record)
        except bag.RecordError as exc:    # e.g. 'missing joint names'
            self.est.reject(sensor, exc.reason)
            return
        except Exception:  # noqa: B902  a sensor message must never stop the node
            self.est.reject(sensor, 'unreadable message')
            return
        if stats.window_first_stamp_s is None:
            stats.window_first_stamp_s = sample.stamp_s
        stats.last_stamp_s = sample.stamp_s
        received = time.monotonic()
        accepted = self.est.accepted[sensor]
        window_steps = self.est.counts['start_window_steps']
        estimate = feed(self.est, sensor, sample)
        if self.est.accepted[sensor] != accepted:
            stats.last_accepted_wall_s = received
            stats.last_accepted_stamp_s = sample.stamp_s
            if sensor == 'imu':
                self._count_imu_gaps(sample.stamp_s)
            elif sensor == 'platform' and self.tf_broadcaster is not None:
                # platform -> anchor only: world -> platform is the odometry source's
                self.tf_broadcaster.sendTransform([transform_stamped(t) for t in
                                                   odometry_transforms(record,
                                                                       self.frames.anchor,
                                                                       False)])
        self._log_events()
        if estimate is not None:
            self._publish(estimate, received,
                          self.est.counts['start_window_steps'] != window_steps)

    def _on_lost(self, sensor: str, info: Any) -> None:
        self.inputs[sensor].lost += int(getattr(info, 'total_count_change', 1))

    # -- the filter -----------------------------------------------------------------------
    def _count_imu_gaps(self, stamp_s: float) -> None:
        if self._last_imu_stamp is not None:
            missing = round((stamp_s - self._last_imu_stamp) / self._period_s) - 1
            self.imu_gaps += max(missing, 0)
        self._last_imu_stamp = stamp_s

    def _publish(self, estimate: Estimate, received_s: float, started: bool) -> None:
        # The messages carry the IMU message's exact integer stamp (Estimate.stamp_ns).
        # as CDR bytes: those of bag.serialize(estimate_messages(...)), without the messages.
        # Only the outputs somebody reads: the outputs are volatile, so an output without a
        # subscriber reaches nobody, and encoding and writing one costs about 15 µs of CPU.
        outputs = self._outputs
        wanted = [key for key, publisher in outputs.items()
                  if publisher.get_subscription_count()]
        sent = self.sent
        for key, data in estimate_cdr(estimate, self.frames, wanted).items():
            outputs[key].publish(data)
            sent[key] += 1
        if self.tf_broadcaster is not None:
            self.tf_broadcaster.sendTransform(
                [transform_stamped(t) for t in estimate_transforms(estimate, self.frames)])
        wall = time.monotonic()
        latency_stamp = (self.get_clock().now().nanoseconds - estimate.stamp_ns) * 1e-9
        latency_wall = wall - received_s
        self.published += 1
        w = self._window
        w.estimates += 1
        if w.first_stamp_s is None:
            w.first_stamp_s = estimate.stamp_s
        w.last_stamp_s = estimate.stamp_s
        if self._first_stamp_s is None:
            self._first_stamp_s = estimate.stamp_s
        self._last_stamp_s = estimate.stamp_s
        for name, value in (('step_s', estimate.step_time_s), ('latency_stamp_s', latency_stamp),
                            ('latency_wall_s', latency_wall)):
            getattr(w, 'start_step_s' if started and name == 'step_s' else name).append(value)
            self._run[name].append(value)
        for sensor, value in estimate.nis.items():
            w.nis.setdefault(sensor, []).append(value)
        # The window reports its worst estimate's health (the latest of equal levels).
        level = _HEALTH_LEVELS[estimate.health]
        if level >= w.health_level and estimate.health_reasons:
            w.health_level, w.health_reasons = level, estimate.health_reasons

    def _log_events(self) -> None:
        log = self.get_logger()
        for event in self.est.pop_events():
            text = f'{event.stamp_s:.2f} s: {event.message}'
            # rclpy ties one severity to each logging call site, hence three calls.
            if event.level == 'error':
                log.error(text)
            elif event.level == 'warn':
                log.warning(text)
            else:
                log.info(text)
            if 'reset' in event.message:
                self._window.resets.append(text)

    def _on_reset(self, request: Any, response: Any) -> Any:
        self.est.reset('requested on ~/reset')
        self._last_imu_stamp = None
        self._log_events()
        response.success = True
        response.message = 'filter reset; it reinitialises from the next measurements'
        return response

    def _on_set_state(self, request: Any, response: Any) -> Any:
        """Reinitialise from a given state (:mod:`tethered_ukf.set_state` convention)."""
        try:
            values = {p.name: parameter_value_to_python(p.value) for p in request.parameters}
            tether, quaternion = state_from_values(values)
            self.est.set_state(tether, quaternion)
        except (ValueError, TypeError) as exc:
            reason = f'state not set: {exc}'
            self.get_logger().warning(f'~/set_state: {reason}')
            ok = False
        else:
            reason, ok = 'state set; the filter initialises from it at the next IMU sample', True
            self._last_imu_stamp = None
            self._log_events()
        response.results = [SetParametersResult(successful=ok, reason=reason)
                            for _ in request.parameters] or [
            SetParametersResult(successful=False, reason=reason)]
        return response

    # -- diagnostics ----------------------------------------------------------------------
    def _on_diagnostics(self) -> None:
        kernel = self.est.kernel
        if kernel is not None and not self._kernel_reported and (kernel.ready
                                                                 or kernel.failed):
            self._kernel_reported = True
            self.get_logger().info(f'SR-UKF step: now {srukf_kernel.describe(kernel)}')
        array_msg = DiagnosticArray()
        array_msg.header.stamp = self.get_clock().now().to_msg()
        array_msg.status = self.diagnostics()
        self._diagnostics.publish(array_msg)

    def diagnostics(self) -> list[DiagnosticStatus]:
        """
        Summarise the last window, start a new one, and return the statuses to publish.

        Returns
        -------
        list of diagnostic_msgs.msg.DiagnosticStatus
            ``estimator_node: filter`` (level with its reasons, output rate, latency, step
            time, NIS, counts) and one ``estimator_node: input <topic>`` per input.

        """
        wall = time.monotonic()
        w, self._window = self._window, _Window(wall)
        span = max(wall - w.started_wall_s, 1e-9)
        now_s = self.get_clock().now().nanoseconds * 1e-9
        clock_stopped = (self._node_time_at_diagnostics is not None
                         and now_s == self._node_time_at_diagnostics)
        self._node_time_at_diagnostics = now_s
        arriving = any(st.window_received for st in self.inputs.values())
        name = self.get_name()
        est, s = self.est, self.settings
        stale_s = s.max_imu_gap_s
        reasons: list[tuple[int, str]] = []
        inputs = []
        for sensor, stats in self.inputs.items():
            level, text, values = self._input_status(sensor, stats, wall, now_s, stale_s)
            inputs.append(_status(level, f'{name}: input {stats.topic}', text, values,
                                  self.get_fully_qualified_name()))
            if level != _OK:
                reasons.append((level, f'{sensor}: {text}'))
            stats.window_received = 0
            stats.window_first_stamp_s = None
        if clock_stopped and arriving and self._use_sim_time():
            reasons.append((_ERROR, 'node clock stopped: use_sim_time is set but /clock does '
                                    'not advance'))
        if not self.active:
            reasons.append((_WARN, 'inactive (lifecycle): input messages are not estimated'))
        elif not est.initialised:
            needed = [x for x in ('imu', 'encoders', 'magnetometer', 'altimeter')
                      if x not in s.switched_off] + (
                ['platform'] if s.platform_motion == 'known' else [])
            missing = [x for x in needed if est.latest_stamp(x) is None]
            reasons.append((_WARN, 'not initialised' + (
                f' (waiting for {", ".join(missing)})' if missing else '')))
        elif w.estimates == 0:
            reasons.append((_ERROR, f'no estimate for {span:.1f} s'))
        for text in w.resets:
            reasons.append((_WARN, text))
        rejected = sum(est.rejected.values())
        # an IMU sample the middleware dropped (its message_lost event) is also a gap in the
        # accepted stamps: counted once, as the larger of the two
        lost = (sum(st.lost for sensor, st in self.inputs.items() if sensor != 'imu')
                + max(self.inputs['imu'].lost, self.imu_gaps)
                + est.horizon.dropped)
        mean_step = float(np.mean(w.step_s)) if w.step_s else math.nan
        if w.step_s and mean_step > 0.8 * self._period_s:
            reasons.append((_WARN, f'mean step time {mean_step * 1e3:.2f} ms leaves no margin '
                                   f'in the {self._period_s * 1e3:.1f} ms period'))
        nis_values = []
        for sensor, dof in MEASUREMENT_ROWS.items():
            values = w.nis.get(sensor)
            if not values:
                continue
            mean = float(np.mean(values))
            nis_values.append(KeyValue(key=f'NIS {sensor} mean ({dof} dof)', value=f'{mean:.3f}'))
        # The estimator's integrity monitor: gated sensors, inconsistent innovations, held
        # IMU samples, biases at their limits, initialising (tethered_ukf/integrity.py).
        reasons.extend((w.health_level, text) for text in w.health_reasons)
        level = max([lvl for lvl, _ in reasons], default=_OK)
        message = '; '.join(text for lvl, text in sorted(reasons, key=lambda r: -r[0])) or \
            'estimating'
        data_rate = ((w.estimates - 1) / (w.last_stamp_s - w.first_stamp_s)
                     if w.estimates > 1 and w.last_stamp_s > w.first_stamp_s else 0.0)
        values = [
            ('initialised', str(est.initialised).lower()),
            ('platform motion', f'{s.platform_motion}'
             + ('' if est.last_estimate is None else
                f' ({"known" if est.last_estimate.platform_known else "unknown"})')),
            ('estimates', str(self.published)),
            ('output rate [Hz]', f'{data_rate:.1f}'),
            ('output rate, wall clock [Hz]', f'{w.estimates / span:.1f}'),
            ('step time mean [ms]', _ms(mean_step)),
            ('step time max [ms]', _ms(max(w.step_s + w.start_step_s, default=math.nan))),
            ('latency from stamp, median [ms]', _ms(_median(w.latency_stamp_s))),
            ('latency from stamp, p99 [ms]', f'{_percentile_ms(w.latency_stamp_s, 99):.2f}'),
            ('latency from arrival, median [ms]', _ms(_median(w.latency_wall_s))),
            ('latency from arrival, p99 [ms]', f'{_percentile_ms(w.latency_wall_s, 99):.2f}'),
            ('rejected samples', str(rejected)),
            ('dropped samples', str(lost)),
            ('IMU gaps (samples)', str(self.imu_gaps)),
            ('buffer overflow', str(est.horizon.dropped)),
            ('fusion lag [ms]', f'{s.fusion_lag_s * 1e3:.0f}'),
            ('late samples', str(sum(n for (_, r), n in est.rejected.items() if r == 'late'))),
            ('resets', str(est.counts.get('resets', 0))),
            ('time updates only', str(est.counts.get('time_updates_only', 0))),
            ('BLAS threads', str(self._blas_threads())),
        ]
        # noise.adaptive: the noise the filter runs on, as measured (its noise.* names)
        for key, measured in (est.measured_noise() or {}).items():
            values.append((f'measured {key}', measured_text(measured)))
        filter_status = _status(level, f'{name}: filter', message, values,
                                self.get_fully_qualified_name())
        filter_status.values.extend(nis_values)
        self._report_level(level, message)
        return [filter_status] + inputs

    def _keeping_up_with_the_imu(self, stats: _Input, wall: float, stale_s: float) -> bool:
        """
        Say whether an aiding input is fresh in data time though late on the wall clock.

        A stream slower than real time (a bag played at 0.1x, a simulation or a test
        process that cannot keep up) brings a 10 Hz sensor's samples more than
        ``stale_s`` of wall time apart while no sample is missing: the input is not stale
        when the IMU arrives (within ``stale_s`` of wall time) and the input's newest
        accepted stamp is within ``stale_s`` of the IMU's, before or after it (a stamp
        further ahead is no sign of keeping up: after the IMU's stamps jumped back, a
        sensor that died with them read 'arriving' until the IMU's new stamps caught up
        with its last, 2-3 s for a 2 s jump).
        """
        imu = self.inputs['imu']
        return (imu.last_accepted_wall_s is not None
                and wall - imu.last_accepted_wall_s <= stale_s
                and imu.last_accepted_stamp_s is not None
                and stats.last_accepted_stamp_s is not None
                and abs(imu.last_accepted_stamp_s - stats.last_accepted_stamp_s) <= stale_s)

    def _input_status(self, sensor: str, stats: _Input, wall: float, now_s: float,
                      stale_s: float) -> tuple[int, str, list[tuple[str, str]]]:
        est = self.est
        rejected = {r: n for (x, r), n in est.rejected.items() if x == sensor}
        since = None if stats.last_accepted_wall_s is None else wall - stats.last_accepted_wall_s
        optional = sensor == 'platform' and self.settings.platform_motion != 'known'
        stale = since is None or since > stale_s
        if stale and since is not None and sensor != 'imu':
            stale = not self._keeping_up_with_the_imu(stats, wall, stale_s)
        if stale:
            what = 'no valid sample' if since is None else f'stale ({since:.2f} s)'
            if rejected:
                what += ' (rejected: ' + ', '.join(f'{r} x{n}' for r, n in rejected.items()) + ')'
            if optional:
                level, text = _OK, what + ': platform motion unknown'
            else:
                level = _ERROR if sensor == 'imu' else _WARN
                text = {'imu': 'stale IMU: ', 'encoders': 'no encoders: '}.get(sensor, '') + what
        elif stats.last_stamp_s is not None and abs(now_s - stats.last_stamp_s) > 1.0:
            level, text = _WARN, (f'stamps {now_s - stats.last_stamp_s:+.3g} s from the node '
                                  'clock (use_sim_time without /clock, or clocks not in sync?)')
        else:
            level, text = _OK, 'arriving'
        fresh_rejected = sum(rejected.values()) - stats.reported_rejected
        fresh_lost = stats.lost - stats.reported_lost
        stats.reported_rejected, stats.reported_lost = sum(rejected.values()), stats.lost
        news = ([f'{fresh_rejected} rejected ('
                 + ', '.join(f'{r} x{n}' for r, n in rejected.items()) + ')']
                if fresh_rejected else []) + ([f'{fresh_lost} lost'] if fresh_lost else [])
        if news:
            level = max(level, _WARN)
            text = ('' if text == 'arriving' else text + '; ') + ', '.join(news) + \
                ' since the last report'
        rate = 0.0
        if stats.window_received > 1 and stats.last_stamp_s is not None and \
                stats.window_first_stamp_s is not None and \
                stats.last_stamp_s > stats.window_first_stamp_s:
            rate = (stats.window_received - 1) / (stats.last_stamp_s - stats.window_first_stamp_s)
        values = [
            ('rate [Hz]', f'{rate:.1f}'),
            ('age [s]', 'none' if stats.last_stamp_s is None else
             f'{now_s - stats.last_stamp_s:.3f}'),
            ('since last valid sample, wall clock [s]', 'never' if since is None else
             f'{since:.3f}'),
            ('received', str(stats.received)),
            ('accepted', str(est.accepted.get(sensor, 0))),
            ('rejected', str(sum(rejected.values()))),
            ('lost', str(stats.lost)),
        ] + [(f'rejected: {r}', str(n)) for r, n in rejected.items()]
        return level, text, values

    def _report_level(self, level: int, message: str) -> None:
        if level == self._level:
            return
        log = self.get_logger()
        text = f'diagnostics {_LEVEL_NAMES[level]}: {message}'
        if level == _ERROR:
            log.error(text)
        elif level == _WARN:
            log.warning(text)
        else:
            log.info(text)
        self._level = level

    # -- summary --------------------------------------------------------------------------
    def summary(self) -> dict[str, float]:
        """
        Figures of the run so far: output rate, latency and step time.

        Returns
        -------
        dict
            ``estimates``, ``rate_hz`` (in data time), ``latency_stamp_ms`` and
            ``latency_arrival_ms`` (``median``, ``p99``), ``step_ms`` (``mean``, ``p99``,
            ``max``), over the latest 100 000 estimates.

        """
        run = self._run
        span = (self._last_stamp_s - self._first_stamp_s) if self.published > 1 else 0.0
        return {
            'estimates': self.published,
            'rate_hz': (self.published - 1) / span if span > 0 else 0.0,
            'latency_stamp_ms': {'median': _percentile_ms(run['latency_stamp_s'], 50),
                                 'p99': _percentile_ms(run['latency_stamp_s'], 99)},
            'latency_arrival_ms': {'median': _percentile_ms(run['latency_wall_s'], 50),
                                   'p99': _percentile_ms(run['latency_wall_s'], 99)},
            'step_ms': {'mean': float(np.mean(run['step_s']) * 1e3) if run['step_s'] else
                        math.nan, 'p99': _percentile_ms(run['step_s'], 99),
                        'max': float(max(run['step_s'], default=math.nan) * 1e3)},
        }

    def log_summary(self) -> None:
        """Log the run's figures (at shutdown)."""
        s = self.summary()
        if not s['estimates']:
            self.get_logger().info('published no estimate')
            return
        self.get_logger().info(
            f'published {s["estimates"]} estimates at {s["rate_hz"]:.1f} Hz; latency from '
            f'stamp median {s["latency_stamp_ms"]["median"]:.2f} ms, p99 '
            f'{s["latency_stamp_ms"]["p99"]:.2f} ms; from arrival median '
            f'{s["latency_arrival_ms"]["median"]:.2f} ms, p99 '
            f'{s["latency_arrival_ms"]["p99"]:.2f} ms; step mean {s["step_ms"]["mean"]:.2f} '
            f'ms, p99 {s["step_ms"]["p99"]:.2f} ms, max {s["step_ms"]["max"]:.2f} ms; '
            f'rejected {sum(self.est.rejected.values())}, resets '
            f'{self.est.counts.get("resets", 0)}')
        self.get_logger().info('messages written, by output (only while read): '
                               + ', '.join(f'{k} {n}' for k, n in self.sent.items()))


def _median(values: list[float]) -> float:
    return float(np.median(values)) if values else math.nan


def _ms(seconds: float) -> str:
    return 'none' if math.isnan(seconds) else f'{seconds * 1e3:.3f}'


def _status(level: int, name: str, message: str, values: list[tuple[str, str]],
            hardware_id: str) -> DiagnosticStatus:
    return DiagnosticStatus(level=bytes([level]), name=name, message=message,
                            hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in values])


def main(args: list[str] | None = None) -> int:
    """Entry point of ``estimator_node``: returns the exit status."""
    # Before rclpy starts: --help prints the usage and exits, starting nothing.
    node_arguments(node_parser(
        'estimator_node', 'The SR-UKF attitude and tether-relative position estimator, live: '
        'sensor topics in, tethered_ukf/odom, pose, tether and /diagnostics out.',
        ESTIMATOR_PARAMS, 'estimator.yaml', 'tethered_ukf/config.py'), args)
    # One BLAS thread: the filter's matrices are small, and threads only add tail latency.
    threadpool_limits(limits=1)
    return run_program('estimator_node', args, _run)


def _run(stop: StopSignals) -> int:
    node = EstimatorNode()
    return spin_node(stop, node, node.values['executor'])


if __name__ == '__main__':
    sys.exit(main())
