"""
What the package's rclpy nodes share: QoS profiles, parameter descriptors, message classes.

Sensor inputs are subscribed with the sensor-data QoS (best effort, volatile) so that any
driver matches; estimates are published reliable with depth 10 (DESIGN §6), which best
effort and reliable subscribers alike match.
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import math
import signal
import sys
import threading
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)
import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, qos_profile_sensor_data, QoSProfile,
                       ReliabilityPolicy)

from rclpy.signals import SignalHandlerOptions

from tethered_ukf.bag import BagError
from tethered_ukf.config import ConfigError, ParamSpec

__all__ = ['RELIABLE_QOS', 'StopSignals', 'descriptor', 'message_class', 'run_program',
           'sensor_qos']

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


class StopSignals:
    """
    SIGINT and SIGTERM as a request to stop, honoured between callbacks.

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
        while not self._event.is_set() and executor.context.ok():
            executor.spin_once(timeout_sec=poll_s)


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
