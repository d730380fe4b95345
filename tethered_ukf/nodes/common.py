"""
What the package's rclpy nodes share: QoS profiles, parameter descriptors, message classes.

Sensor inputs are subscribed with the sensor-data QoS (best effort, volatile) so that any
driver matches; estimates are published reliable with depth 10 (DESIGN §6), which best
effort and reliable subscribers alike match.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable, Sequence
import importlib
import math
import signal
import sys
import textwrap
import threading
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)

from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from tethered_ukf.bag import BagError
from tethered_ukf.config import ConfigError, default_config_path, ParamSpec

__all__ = ['EXECUTORS', 'RELIABLE_QOS', 'ROS_ARGUMENTS', 'StopSignals', 'descriptor',
           'make_executor', 'message_class', 'node_arguments', 'node_parser',
           'parameter_summary', 'ros_usage', 'run_program', 'sensor_qos']

#: The executors a node can spin on (the estimator's ``executor`` parameter).
EXECUTORS = ('events', 'single')

#: The ``--help`` epilog of a node without parameters of its own.
ROS_ARGUMENTS = ('ROS arguments go after --ros-args, e.g. --ros-args -p use_sim_time:=true '
                 '-r __ns:=/robot --log-level debug.')

#: Width of the ``--help`` texts (the project's line length).
_WIDTH = 99

#: Estimate publishers: reliable, depth 10.
RELIABLE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)

_TYPES = {'bool': ParameterType.PARAMETER_BOOL, 'int': ParameterType.PARAMETER_INTEGER,
          'float': ParameterType.PARAMETER_DOUBLE, 'str': ParameterType.PARAMETER_STRING,
          'float[]': ParameterType.PARAMETER_DOUBLE_ARRAY,
          'str[]': ParameterType.PARAMETER_STRING_ARRAY}


def sensor_qos(depth: int = 5) -> QoSProfile:
    """
    Return the sensor-data QoS (best effort, volatile) with a chosen queue depth.

    Parameters
    ----------
    depth
        Messages kept per topic until the executor takes them; a deeper queue than the
        profile's 5 rides out a busy moment without losing samples (it costs no latency).

    Returns
    -------
    rclpy.qos.QoSProfile
        The profile.

    """
    return QoSProfile(depth=depth, reliability=qos_profile_sensor_data.reliability,
                      durability=qos_profile_sensor_data.durability,
                      history=HistoryPolicy.KEEP_LAST)


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """
    Build the ROS parameter descriptor of a spec.

    Parameters
    ----------
    spec
        The parameter's schema entry.

    Returns
    -------
    rcl_interfaces.msg.ParameterDescriptor
        Type, description with the unit, the allowed values in ``additional_constraints``,
        the numeric range and whether the parameter is read-only.

    """
    text = spec.description + (f' [{spec.unit}]' if spec.unit else '')
    d = ParameterDescriptor(name=spec.name, type=_TYPES[spec.kind], description=text,
                            additional_constraints='allowed: ' + spec.allowed(),
                            read_only=spec.read_only)
    if spec.kind == 'float' and (spec.low is not None or spec.high is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if spec.low is None else float(spec.low),
            to_value=math.inf if spec.high is None else float(spec.high), step=0.0)]
    elif spec.kind == 'int' and (spec.low is not None or spec.high is not None):
        d.integer_range = [IntegerRange(
            from_value=-2 ** 63 if spec.low is None else int(spec.low),
            to_value=2 ** 63 - 1 if spec.high is None else int(spec.high), step=0)]
    return d


def message_class(msgtype: str) -> Any:
    """
    Import the rclpy message class of a type name.

    Parameters
    ----------
    msgtype
        ``package/msg/Name``, as rosbag2 stores it.

    Returns
    -------
    type
        The generated message class.

    Raises
    ------
    ValueError
        The type is not a message type of an installed package.

    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ValueError(f'{msgtype!r} is not a message type (package/msg/Name)')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError) as exc:
        raise ValueError(f'message type {msgtype} is not installed ({exc})') from None


def parameter_summary(specs: Iterable[ParamSpec]) -> str:
    """
    List parameters briefly: each top-level one with its description, groups by prefix.

    Parameters
    ----------
    specs
        The node's parameter schema.

    Returns
    -------
    str
        Lines for a ``--help`` text: ``name  description [unit]`` for undotted names, then
        ``prefix.*  first, second, ...`` for each dotted group.

    """
    single: list[ParamSpec] = []
    groups: dict[str, list[str]] = {}
    for spec in specs:
        prefix, dot, rest = spec.name.partition('.')
        if dot:
            groups.setdefault(prefix, []).append(rest)
        else:
            single.append(spec)
    width = max([len(s.name) for s in single] + [len(g) + 2 for g in groups] + [0]) + 2
    entries = [(s.name, s.description + (f' [{s.unit}]' if s.unit else '')) for s in single]
    entries += [(g + '.*', ', '.join(names)) for g, names in groups.items()]
    return '\n'.join(textwrap.fill(text, _WIDTH, initial_indent=f'  {name:{width}}',
                                   subsequent_indent=' ' * (width + 2),
                                   break_on_hyphens=False)
                     for name, text in entries)


def ros_usage(specs: Iterable[ParamSpec], params_file: str, schema: str) -> str:
    """
    Say how to set a node's ROS parameters, and list them, for a ``--help`` epilog.

    Parameters
    ----------
    specs
        The node's parameter schema.
    params_file
        The shipped parameter file, e.g. ``config/estimator.yaml``.
    schema
        Where each parameter's unit and range are documented (a module).

    Returns
    -------
    str
        The text.

    """
    defaults = f'defaults in {params_file}, ' if params_file else 'defaults, '
    head = ('ROS parameters: --ros-args -p NAME:=VALUE, or --ros-args --params-file FILE; '
            f'{defaults}units and ranges in {schema} or '
            '"ros2 param describe" on the running node.')
    return textwrap.fill(head, _WIDTH, break_on_hyphens=False) + '\n' + parameter_summary(specs)


def node_parser(program: str, description: str, specs: Iterable[ParamSpec] | None = None,
                params_file: str = '', schema: str = '') -> argparse.ArgumentParser:
    """
    Build the command-line parser of a node, with its ROS parameters in the epilog.

    Parameters
    ----------
    program
        The executable's name.
    description
        What the node does, one sentence.
    specs
        The node's parameter schema; None for a node without parameters of its own.
    params_file
        The shipped parameter file's name in the config directory, e.g. ``estimator.yaml``.
    schema
        The module documenting each parameter, e.g. ``tethered_ukf/config.py``.

    Returns
    -------
    argparse.ArgumentParser
        A parser that refuses abbreviated options; add the node's own options to it.

    """
    if specs is None:
        epilog = textwrap.fill(ROS_ARGUMENTS, _WIDTH, break_on_hyphens=False)
    else:
        try:
            where = str(default_config_path(params_file)) if params_file else ''
        except ConfigError:
            where = f'config/{params_file}'
        epilog = ros_usage(specs, where, schema)
    return argparse.ArgumentParser(prog=program, description=textwrap.fill(description, _WIDTH),
                                   epilog=epilog,
                                   allow_abbrev=False,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def node_arguments(parser: argparse.ArgumentParser,
                   args: Sequence[str] | None = None) -> argparse.Namespace:
    """
    Parse a node's own command line, its ROS arguments left aside, before rclpy starts.

    ``--help`` prints the usage and exits here, so that it starts nothing (no rclpy
    context, no DDS participant); a bad argument exits with status 2 and the usage.

    Parameters
    ----------
    parser
        The node's parser; its ``prog`` names the program.
    args
        The full command line with the program name first (None: ``sys.argv``).

    Returns
    -------
    argparse.Namespace
        The parsed arguments.

    """
    argv = list(sys.argv if args is None else args)
    return parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])


class StopSignals:
    """
    SIGINT and SIGTERM as a request to stop, honoured between callbacks, within a poll.

    rclpy's own handlers shut the context down at once, under a running callback, and
    a node then cannot log its summary or close its bag; start rclpy with
    ``signal_handler_options=SignalHandlerOptions.NO`` and spin with :meth:`spin`.
    """

    def __init__(self) -> None:
        self._event = threading.Event()
        for number in (signal.SIGINT, signal.SIGTERM):
            signal.signal(number, self._handle)

    def _handle(self, number: int, frame: Any) -> None:
        self._event.set()

    @property
    def requested(self) -> bool:
        """Whether a stop was asked for."""
        return self._event.is_set()

    def spin(self, executor: Executor, poll_s: float = 0.1) -> None:
        """
        Spin ``executor`` until a stop is requested or its context shuts down.

        Parameters
        ----------
        executor
            The executor, with its nodes added.
        poll_s
            Longest wait between two checks of the request, s.

        """
        # Each call runs every callback due within poll_s: the EventsExecutor's loop in C++,
        # with no Python loop and context check per message (about a twentieth of the
        # estimator's CPU); the future, never completed, only bounds the call.
        while not self._event.is_set() and executor.context.ok():
            try:
                executor.spin_until_future_complete(Future(), timeout_sec=poll_s)
            except ExternalShutdownException:
                break


def make_executor(kind: str = 'single', context: Any = None,
                  logger: Any = None) -> Executor:
    """
    Return a new executor of ``kind`` (one of :data:`EXECUTORS`).

    ``events`` is rclpy's EventsExecutor (``rclpy.experimental``): the middleware's events
    queue the callbacks, so no wait set is rebuilt in Python for each message. On the
    estimator's input load (about 320 messages and 500 publications a second) it takes half
    the CPU of the SingleThreadedExecutor (README "Speed"). The estimator's only timer (its
    diagnostics) runs on the steady clock, so how an executor's timers follow the node
    clock's jumps does not concern it. Where rclpy has no EventsExecutor, or it fails to
    start, ``events`` falls back to ``single`` with a warning on ``logger``.

    Raises
    ------
    ValueError
        ``kind`` is not one of :data:`EXECUTORS`.

    """
    if kind not in EXECUTORS:
        raise ValueError(f'executor {kind!r}: expected one of {", ".join(EXECUTORS)}')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            return EventsExecutor(context=context)
        except Exception as exc:  # noqa: B902  missing, or failing in its construction
            if logger is not None:
                logger.warning(f'executor events: rclpy has no working EventsExecutor '
                               f'({exc}); spinning on the SingleThreadedExecutor')
    return SingleThreadedExecutor(context=context)


def spin_node(stop: StopSignals, node: Any, kind: str = 'single') -> int:
    """
    Spin ``node`` on an executor of its own until a stop; then log its summary, destroy it.

    Parameters
    ----------
    stop
        The program's stop request (:func:`run_program` passes it to its body).
    node
        The node; it has a ``log_summary()``.
    kind
        Which executor (:func:`make_executor`).

    Returns
    -------
    int
        0, the exit status.

    """
    executor = make_executor(kind, logger=node.get_logger())
    executor.add_node(node)
    try:
        stop.spin(executor)
    finally:
        node.log_summary()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
    return 0


def run_program(program: str, args: list[str] | None,
                body: Callable[[StopSignals], int]) -> int:
    """
    Run a node program: rclpy without its signal handlers, errors as one line.

    Parameters
    ----------
    program
        Its name, for the error message.
    args
        The command line (None: ``sys.argv``), ROS arguments included.
    body
        Creates, spins and destroys the node; returns the exit status. SIGINT and SIGTERM
        reach it as ``stop.requested``.

    Returns
    -------
    int
        The exit status: 2 for a bad parameter or bag (printed, no traceback).

    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopSignals()
    try:
        return body(stop)
    except (BagError, ConfigError) as exc:
        print(f'{program}: error: {exc}', file=sys.stderr)
        return 2
    except ExternalShutdownException:
        return 0
    finally:
        rclpy.try_shutdown()
