"""
Parameters: one schema, read from ROS 2 parameter files by the node and the offline tools.

A parameter file has the ROS 2 layout::

    /**:
      ros__parameters:
        noise:
          gyro_rms_deg_s: 0.05

Nested mappings become dotted names (``noise.gyro_rms_deg_s``), exactly as ``rclpy`` names
them. Each parameter has a :class:`ParamSpec` (type, default, allowed range or choices,
description, whether it may change at run time); the node declares its ROS parameters from
the same specs, so the file, the node and the offline tools cannot disagree. Every value is
validated, and an unknown or bad parameter raises :class:`ConfigError` with a message that
names the parameter, the file and what is allowed.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
import math
import os
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    'ConfigError',
    'ParamSpec',
    'CONTROLLER_PARAMS',
    'ESTIMATOR_PARAMS',
    'GEOMETRY_PARAMS',
    'MOUNTING_PARAMS',
    'WMM_PARAMS',
    'check_controller_parameters',
    'config_dir',
    'default_config_path',
    'flatten',
    'load_parameters',
    'node_section_applies',
    'validate_value',
]


class ConfigError(ValueError):
    """A parameter file or value that cannot be used, with the reason."""


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: its dotted name, default, type and allowed values.

    ``low``/``high`` bound a number or every element of a number array (inclusive);
    ``length`` fixes the length of an array; ``choices`` lists the allowed strings.
    ``read_only`` parameters cannot change while a node runs.
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    low: float | None = None
    high: float | None = None
    length: int | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False

    @property
    def kind(self) -> str:
        """One of ``bool``, ``int``, ``float``, ``str``, ``float[]``, ``str[]``."""
        d = self.default
        if isinstance(d, bool):
            return 'bool'
        if isinstance(d, int):
            return 'int'
        if isinstance(d, float):
            return 'float'
        if isinstance(d, str):
            return 'str'
        if isinstance(d, (list, tuple)):
            return 'str[]' if d and isinstance(d[0], str) else 'float[]'
        raise TypeError(f'parameter {self.name}: unsupported default {d!r}')

    def allowed(self) -> str:
        """Human-readable statement of the allowed values."""
        parts = []
        if self.choices is not None:
            parts.append('one of ' + ', '.join(repr(c) for c in self.choices))
        if self.length is not None:
            parts.append(f'{self.length} elements')
        if self.low is not None or self.high is not None:
            lo = '-inf' if self.low is None else f'{self.low:g}'
            hi = 'inf' if self.high is None else f'{self.high:g}'
            parts.append(f'in [{lo}, {hi}]' + (f' {self.unit}' if self.unit else ''))
        return f'{self.kind}' + (' ' + ', '.join(parts) if parts else '')


def validate_value(spec: ParamSpec, value: Any, where: str = '') -> Any:
    """
    Check ``value`` against ``spec`` and return it in its canonical Python type.

    Integers are accepted where a float is expected (YAML ``1`` for ``1.0``); tuples
    become lists. Raises :class:`ConfigError` naming the parameter and what is allowed.
    """
    prefix = f'{where}: ' if where else ''

    def fail(reason: str) -> ConfigError:
        return ConfigError(f'{prefix}parameter {spec.name!r} = {value!r} {reason}; '
                           f'allowed: {spec.allowed()}')

    def number(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise fail('is not a number')
        v = float(v)
        if not math.isfinite(v):
            raise fail('is not finite')
        if (spec.low is not None and v < spec.low) or (spec.high is not None and v > spec.high):
            raise fail('is out of range')
        return v

    kind = spec.kind
    if kind == 'bool':
        if not isinstance(value, bool):
            raise fail('is not true/false')
        return value
    if kind == 'int':
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail('is not an integer')
        number(value)
        return int(value)
    if kind == 'float':
        return number(value)
    if kind == 'str':
        if not isinstance(value, str):
            raise fail('is not a string')
        if spec.choices is not None and value not in spec.choices:
            raise fail('is not allowed')
        if spec.choices is None and not value:
            raise fail('is empty')
        return value
    if not isinstance(value, (list, tuple)):
        raise fail('is not a list')
    if spec.length is not None and len(value) != spec.length:
        raise fail(f'has {len(value)} elements')
    if kind == 'str[]':
        if not all(isinstance(v, str) and v for v in value):
            raise fail('is not a list of non-empty strings')
        return list(value)
    return [number(v) for v in value]


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Flatten nested mappings into ROS 2 dotted parameter names."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def parse_assignments(items: Iterable[str], option: str = '--set') -> dict[str, Any]:
    """
    Parse command-line ``NAME=VALUE`` items, each value a YAML scalar or list.

    Parameters
    ----------
    items
        The option's values.
    option
        The option's name, for the messages.

    Returns
    -------
    dict
        Name -> value, in order; the names are checked against a schema later
        (:func:`load_parameters`).

    Raises
    ------
    ConfigError
        A malformed item or a value that is not YAML.

    """
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition('=')
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f'{option} expects NAME=VALUE, got {item!r}')
        try:
            out[name] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f'{option} {name}: {text!r} is not a YAML value ({exc})') from exc
    return out


def config_dir() -> Path:
    """
    Directory holding the package's YAML files.

    After ``colcon build`` that is ``share/tethered_ukf/config``; in a source checkout or a
    ``pip install -e`` it is the ``config/`` folder beside the package.
    ``TETHERED_UKF_CONFIG_DIR`` overrides both.
    """
    env = os.environ.get('TETHERED_UKF_CONFIG_DIR')
    if env:
        return Path(env)
    source = Path(__file__).resolve().parent.parent / 'config'
    if source.is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('tethered_ukf')) / 'config'
    except (ImportError, LookupError) as exc:
        raise ConfigError('cannot find the tethered_ukf config directory; '
                          'set TETHERED_UKF_CONFIG_DIR') from exc


def default_config_path(name: str) -> Path:
    """Path of a shipped configuration file, e.g. ``estimator.yaml``."""
    return config_dir() / name


def load_parameters(specs: Iterable[ParamSpec], path: str | os.PathLike | None = None,
                    node_name: str = 'estimator_node',
                    overrides: Mapping[str, Any] | None = None,
                    overrides_where: str | None = None) -> dict[str, Any]:
    """
    Read and validate one node's parameters; missing ones take their defaults.

    Parameters
    ----------
    specs
        The schema of the node's parameters.
    path
        A ROS 2 parameter file, or None for the built-in defaults alone.
    node_name
        The node whose sections to read: every top-level key that applies to it, as
        :func:`node_section_applies` decides (``/**``, ``estimator_node``,
        ``/uav/estimator_node``, ``/**/estimator_node``, ...), merged in file order
        with the later ones winning, as in ROS 2. A bare name matches in any namespace;
        a fully qualified one (``/uav/estimator_node``) only in its own.
    overrides
        Dotted name -> value, applied after the file (command-line ``--set``).
    overrides_where
        Where the overrides came from (e.g. ``--set``), named when one is wrong; default:
        the file, or ``overrides`` without one.

    Returns
    -------
    dict
        Every dotted parameter name mapped to its validated value.

    """
    by_name = {s.name: s for s in specs}
    values = {name: validate_value(s, s.default, 'built-in default')
              for name, s in by_name.items()}
    where = str(path) if path is not None else 'overrides'
    if path is not None:
        try:
            with open(path, encoding='utf-8') as stream:
                document = yaml.safe_load(stream)
        except OSError as exc:
            raise ConfigError(f'cannot read parameter file {path}: {exc.strerror}') from exc
        except yaml.YAMLError as exc:
            raise ConfigError(f'{path} is not valid YAML: {exc}') from exc
        values.update(_read_node_section(document, path, node_name, by_name))
    where = overrides_where or where
    for name, value in (overrides or {}).items():
        if name not in by_name:
            raise ConfigError(f'{where}: unknown parameter {name!r}{_suggest(name, by_name)}')
        values[name] = validate_value(by_name[name], value, where)
    return values


def _key_tokens(key: str) -> list[str]:
    # A relative key ``estimator_node`` names the node in the root namespace, as in rcl.
    return [t for t in key.strip('/').split('/') if t]


def _tokens_match(pattern: list[str], name: list[str]) -> bool:
    # ROS 2 parameter-file wildcards: ``*`` is one token, ``**`` zero or more tokens.
    if not pattern:
        return not name
    head, rest = pattern[0], pattern[1:]
    if head == '**':
        return any(_tokens_match(rest, name[i:]) for i in range(len(name) + 1))
    return bool(name) and head in ('*', name[0]) and _tokens_match(rest, name[1:])


def node_section_applies(key: str, node_name: str) -> bool:
    """
    Whether a parameter-file section key applies to a node, as ROS 2 decides it.

    Parameters
    ----------
    key
        A top-level key of a ROS 2 parameter file: a node name (``estimator_node``), a
        fully qualified name (``/uav/estimator_node``) or a wildcard pattern (``/**``,
        ``/**/estimator_node``, ``/uav/*``).
    node_name
        A fully qualified node name (``/uav/estimator_node``), or a bare node name
        (``estimator_node``) for a node whose namespace is not known (the offline tools):
        then every key that would match the node in some namespace applies.

    Returns
    -------
    bool
        True when the node would read the section's ``ros__parameters``.

    """
    pattern = _key_tokens(key)
    if node_name.startswith('/'):
        return _tokens_match(pattern, _key_tokens(node_name))
    # Some namespace exists for which the pattern matches /<ns>/<node_name> exactly when
    # the pattern's last token matches the node name: the tokens before it can all be
    # matched by a namespace of that many literal tokens.
    return bool(pattern) and pattern[-1] in ('*', '**', node_name)


def _read_node_section(document: Any, path: Any, node_name: str,
                       by_name: Mapping[str, ParamSpec]) -> dict[str, Any]:
    if document is None:
        return {}
    if not isinstance(document, Mapping):
        raise ConfigError(f'{path}: expected a mapping "/**: ros__parameters: ..."')
    sections = [(str(k), v) for k, v in document.items()
                if node_section_applies(str(k), node_name)]
    if not sections:
        keys = (f'"{node_name}:"' if node_name.startswith('/')
                else f'"{node_name}:" or "/<namespace>/{node_name}:"')
        raise ConfigError(f'{path}: no section for node {node_name!r}: expected "/**:" or '
                          f'{keys} (found: {", ".join(map(str, document)) or "nothing"})')
    # With no namespace known, sections for two different literal namespaces cannot
    # both be right: refuse rather than silently merge them. A trailing ``**`` can
    # absorb any namespace, so it names none.
    namespaces = set()
    for key, _ in sections:
        tokens = _key_tokens(key)
        if tokens[-1] != '**' and not {'*', '**'} & set(tokens[:-1]):
            namespaces.add('/' + '/'.join(tokens[:-1]))
    if not node_name.startswith('/') and len(namespaces) > 1:
        raise ConfigError(f'{path}: sections {", ".join(k for k, _ in sections)} give '
                          f'{node_name!r} in several namespaces '
                          f'({", ".join(sorted(namespaces))}); keep one')
    values = {}
    # Later sections override earlier ones, parameter by parameter, as in rclpy.
    for key, section in sections:
        if not isinstance(section, Mapping) or 'ros__parameters' not in section:
            raise ConfigError(f'{path}: section {key!r} must hold "ros__parameters:"')
        params = section['ros__parameters'] or {}
        if not isinstance(params, Mapping):
            raise ConfigError(f'{path}: {key}.ros__parameters must be a mapping')
        for name, value in flatten(params).items():
            if name in ('use_sim_time',):
                continue
            if name not in by_name:
                raise ConfigError(f'{path}: unknown parameter {name!r}'
                                  f'{_suggest(name, by_name)}')
            values[name] = validate_value(by_name[name], value, str(path))
    return values


def _suggest(name: str, by_name: Mapping[str, ParamSpec]) -> str:
    import difflib
    close = difflib.get_close_matches(name, list(by_name), n=1)
    return f' (did you mean {close[0]!r}?)' if close else ''


def _p(name: str, default: Any, description: str, unit: str = '', **kw: Any) -> ParamSpec:
    return ParamSpec(name, default, description, unit, **kw)


#: The vehicle geometry (paper Fig. 1, eqs. 40, 45, 49), shared by the estimator and the
#: simulator so that their names, units and defaults cannot drift apart.
GEOMETRY_PARAMS: tuple[ParamSpec, ...] = (
    _p('geometry.com_above_joint_m', 0.30,
       'd: distance of the centre of mass HO above the tether joint PH, along h3', 'm',
       low=0.0, high=5.0, read_only=True),
    _p('geometry.imu_from_com_m', [0.05, 0.0, 0.10],
       'IMU position from HO in the body frame (FLU)', 'm', low=-5.0, high=5.0, length=3,
       read_only=True),
    _p('geometry.altimeter_from_joint_m', [0.25, 0.0, 0.05],
       'Altimeter PA position from the tether joint PH in the body frame (FLU)', 'm',
       low=-5.0, high=5.0, length=3, read_only=True),
    _p('geometry.gravity_m_s2', 9.80665, 'Acceleration of gravity', 'm/s^2',
       low=9.7, high=9.9, read_only=True),
)

#: How the IMU and the magnetometer are mounted: the rotation of their axes from base_link
#: (:mod:`tethered_ukf.mounting`); shared with the simulator, which can mount them so.
MOUNTING_PARAMS: tuple[ParamSpec, ...] = tuple(
    _p(f'mounting.{sensor}_rpy_deg', [0.0, 0.0, 0.0],
       f'{what} axes in base_link: roll, pitch, yaw of the transform base_link -> '
       f'frames.{sensor} (fixed axes x, y, z, as tf2 and URDF; [180, 0, 0] for an FRD '
       'sensor)', 'deg', low=-360.0, high=360.0, length=3, read_only=True)
    for sensor, what in (('imu', 'IMU'), ('magnetometer', 'Magnetometer')))

#: Where and when the World Magnetic Model gives B0 (paper eq. 51); shared with the simulator.
WMM_PARAMS: tuple[ParamSpec, ...] = (
    _p('wmm.model', 'WMM2010', 'World Magnetic Model release',
       choices=('WMM2010', 'WMM2015', 'WMM2015v2', 'WMM2020', 'WMM2025'), read_only=True),
    _p('wmm.latitude_deg', 37.41, 'Latitude of the operating area (Seville by default)',
       'deg', low=-90.0, high=90.0, read_only=True),
    _p('wmm.longitude_deg', -5.99, 'Longitude, east positive', 'deg', low=-180.0,
       high=180.0, read_only=True),
    _p('wmm.altitude_m', 0.0, 'Height above the WGS-84 ellipsoid', 'm', low=-1000.0,
       high=20000.0, read_only=True),
    _p('wmm.decimal_year', 2012.5, 'Date of the field, as a decimal year inside the '
       "model's lifespan", 'year', low=1900.0, high=2100.0, read_only=True),
)

#: The estimator's parameters (``config/estimator.yaml``). Noise defaults are the paper's
#: Table I; geometry is that of a small helicopter (12-15 kg class).
ESTIMATOR_PARAMS: tuple[ParamSpec, ...] = (
    # Frames and topics (DESIGN §3, §6).
    _p('frames.anchor', 'tether_anchor',
       'Frame of the tether anchor PS, ENU axes: the pose parent', read_only=True),
    _p('frames.base_link', 'base_link',
       'Helicopter body frame (FLU, origin at the centre of mass HO)', read_only=True),
    _p('frames.imu', 'imu_link', 'Frame id the IMU messages carry (mounted by '
       'mounting.imu_rpy_deg)', read_only=True),
    _p('frames.magnetometer', 'magnetometer_link', 'Frame id the magnetometer messages '
       'carry (mounted by mounting.magnetometer_rpy_deg)', read_only=True),
    _p('frames.altimeter', 'altimeter_link', 'Frame id the altimeter messages carry',
       read_only=True),
    _p('frames.encoders', 'base_link', 'Frame id the tether encoder JointState carries',
       read_only=True),
    _p('frames.check_frame_ids', True,
       "Compare each input message's frame_id with frames.<sensor>: a mismatch is counted "
       'and warned about once per sensor (the sample is still used)', read_only=True),
    *MOUNTING_PARAMS,
    _p('mounting.from_tf', False,
       'estimator_node: take the IMU and magnetometer mounting (rotation; the IMU lever arm '
       "too) from /tf_static, base_link -> the message's frame_id, instead of mounting.* "
       'and geometry.imu_from_com_m; needs tf2_ros (a Jazzy install), refused without it',
       read_only=True),
    _p('inputs.use_message_covariance', False,
       "Take each sample's measurement noise from its message's covariance when valid "
       '(Imu angular_velocity/linear_acceleration_covariance, MagneticField '
       'magnetic_field_covariance, Range variance; JointState has none); -1 in element 0 '
       'or all zeros: unknown, a non-finite or non-positive-definite one is rejected and '
       'counted; both fall back to noise.*', read_only=True),
    _p('autostart', True,
       'estimator_node is a lifecycle node: configure and activate it at start (false: it '
       'waits, unconfigured, for ros2 lifecycle set ... configure, then activate)',
       read_only=True),
    _p('executor', 'events',
       "estimator_node's rclpy executor: events (rclpy's EventsExecutor, half the CPU "
       'on this input load; the SingleThreadedExecutor where rclpy lacks it) or single '
       '(the SingleThreadedExecutor)', choices=('events', 'single'), read_only=True),
    _p('publish_tf', True,
       'Broadcast TF live (when tf2_ros is installed): frames.anchor -> frames.base_link '
       "at every estimate, the platform odometry's child frame -> frames.anchor at every "
       'platform message; the replay always writes them into its output bag',
       read_only=True),
    _p('publish_sensor_tf', True,
       'Also give the static transforms frames.base_link -> the sensor frames from the '
       'mounting and the geometry (turn off when a URDF / robot_state_publisher gives them)',
       read_only=True),
    _p('topics.imu', 'imu/data', 'sensor_msgs/Imu input, 100 Hz', read_only=True),
    _p('topics.encoders', 'tether/joint_states',
       'sensor_msgs/JointState input with the tether joint angles, 100 Hz', read_only=True),
    _p('topics.magnetometer', 'magnetic_field',
       'sensor_msgs/MagneticField input (Tesla), 10 Hz', read_only=True),
    _p('topics.altimeter', 'altimeter', 'sensor_msgs/Range input, 10 Hz', read_only=True),
    _p('topics.platform_odom', 'platform/odom',
       'nav_msgs/Odometry of the platform (velocity, attitude), optional', read_only=True),
    _p('topics.odom', 'tethered_ukf/odom', 'nav_msgs/Odometry output', read_only=True),
    _p('topics.pose', 'tethered_ukf/pose', 'geometry_msgs/PoseStamped output', read_only=True),
    _p('topics.tether', 'tethered_ukf/tether',
       'sensor_msgs/JointState output: q1, q2 (rad), q3 (m) in position (named '
       'encoder_joint_names and tether_length_joint_name)', read_only=True),
    _p('topics.pose_with_covariance', 'tethered_ukf/pose_with_covariance',
       'geometry_msgs/PoseWithCovarianceStamped output (the odometry pose and its '
       'covariance)', read_only=True),
    _p('topics.tether_std', 'tethered_ukf/tether_std',
       'geometry_msgs/Vector3Stamped output: x, y, z the standard deviations of q1, q2 '
       '(rad) and q3 (m)', read_only=True),
    _p('encoder_joint_names', ['tether_q1', 'tether_q2'],
       'JointState names of the two tether joint angles q1, q2 (input and output)',
       length=2, read_only=True),
    _p('tether_length_joint_name', 'tether_q3',
       'JointState name of the tether length q3 in the tethered_ukf/tether output',
       read_only=True),
    # Sensor switches, like imu_tools' use_mag (README "Sensor sets").
    _p('use_mag', True,
       'Fuse the magnetometer; false: heading from without_mag.initial_yaw_deg, then the '
       'gyroscopes (and the platform moves) alone', read_only=True),
    _p('use_altimeter', True,
       'Fuse the altimeter; false: q3 from without_altimeter.initial_tether_length_m, then '
       'the dynamics alone', read_only=True),
    _p('without_mag.initial_yaw_deg', 0.0,
       'With use_mag false: the heading the filter starts from (ENU yaw, 0 = body x east, '
       'counter-clockwise positive), with the sigma initial.attitude_deg', 'deg',
       low=-180.0, high=180.0, read_only=True),
    _p('without_altimeter.initial_tether_length_m', 10.0,
       'With use_altimeter false: the tether length q3 the filter starts from, with the '
       'sigma initial.tether_length_m', 'm', low=0.1, high=1000.0, read_only=True),
    _p('platform_motion', 'auto',
       'Platform velocity/attitude: known (from platform odometry), unknown (zero and '
       'identity), or auto (known while platform odometry arrives)',
       choices=('known', 'unknown', 'auto')),
    _p('rate_hz', 100.0, 'Filter step rate', 'Hz', low=1.0, high=1000.0, read_only=True),
    _p('platform_timeout_s', 0.5,
       'In auto mode, platform motion counts as unknown when its odometry is older than this',
       's', low=0.01, high=60.0),
    _p('max_imu_gap_s', 0.5,
       'An IMU gap longer than this reinitialises the filter (the estimate is reported '
       'lost); IMU stamps further than this from the stream are a glitch until confirmed',
       's', low=0.02, high=60.0, read_only=True),
    _p('initialising_s', 3.0,
       'Estimates are flagged as initialising for this long after an initialisation', 's',
       low=0.0, high=600.0),
    # Timing (README "Timing"): the delayed fusion horizon and the sensors' stamps.
    _p('timing.fusion_lag_s', 0.05,
       'The filter fuses on a horizon this far behind the newest IMU sample: samples '
       'arriving up to this late are fused at their stamps, older ones are dropped as late '
       '(more than 0: a sample stamped at an IMU instant arrives after that IMU sample)',
       's', low=0.001, high=2.0, read_only=True),
    *(_p(f'timing.{sensor}_stamp_offset_s', 0.0,
         f'Added to every {sensor} stamp before fusion (negative for a driver that stamps '
         'on reception, by its latency)', 's', low=-1.0, high=1.0, read_only=True)
      for sensor in ('encoders', 'magnetometer', 'altimeter', 'platform')),
    _p('timing.max_stamp_lead_s', 5.0,
       'An aiding sample stamped further than this after the newest IMU sample is '
       'rejected as implausible', 's', low=0.01, high=60.0, read_only=True),
    # Noise, paper Table I.
    _p('noise.accel_density_ug_rthz', 400.0,
       'Accelerometer white-noise density', 'ug/sqrt(Hz)', low=1e-3, high=1e5),
    _p('noise.gyro_rms_deg_s', 0.05,
       'Gyroscope noise, rms per sample at rate_hz', 'deg/s', low=1e-6, high=100.0),
    _p('noise.encoder_rms_deg', 0.5, 'Tether joint encoder noise, rms', 'deg',
       low=1e-4, high=20.0),
    _p('noise.altimeter_rms_m', 0.1, 'Radar altimeter noise, rms', 'm', low=1e-4, high=10.0),
    _p('noise.magnetometer_rms_ut', 0.4, 'Magnetometer noise per axis, rms', 'uT',
       low=1e-4, high=100.0),
    _p('noise.platform_accel_density_m_s2_rthz', 0.5,
       'While the platform motion is unknown: density of the anchor acceleration the filter '
       "cannot see, added to the velocity process noise (0 = the paper's plain zero vS)",
       'm/s^2/sqrt(Hz)', low=0.0, high=100.0),
    # Bias random walks (paper eqs. 36-38).
    _p('noise.accel_bias_walk_m_s2_rts', 1.0e-4,
       'Accelerometer bias random walk', 'm/s^2/sqrt(s)', low=0.0, high=1.0),
    _p('noise.gyro_bias_walk_deg_s_rts', 1.0e-3,
       'Gyroscope bias random walk', 'deg/s/sqrt(s)', low=0.0, high=10.0),
    _p('noise.mag_bias_walk_ut_rts', 1.0e-3,
       'Magnetometer bias random walk', 'uT/sqrt(s)', low=0.0, high=10.0),
    # The noise measured from the streams (tethered_ukf/noise_estimation.py).
    _p('noise.adaptive', False,
       "The filter takes each IMU axis's and aiding sensor's noise std measured from its own "
       'samples (second differences over the last noise.adaptive_window_samples), clamped '
       'to [noise.adaptive_min_ratio, noise.adaptive_max_ratio] times the noise.* setting; '
       'false: the noise.* settings', read_only=True),
    _p('noise.adaptive_window_samples', 1000,
       'Samples of each sensor a measured noise std is taken over (the newest)',
       low=20, high=100000, read_only=True),
    _p('noise.adaptive_min_samples', 100,
       'Samples of a sensor needed before its measured noise replaces the noise.* setting',
       low=10, high=100000, read_only=True),
    _p('noise.adaptive_min_ratio', 0.1,
       'Smallest measured noise std the filter takes, times the noise.* setting',
       low=1e-3, high=1.0, read_only=True),
    _p('noise.adaptive_max_ratio', 30.0,
       'Largest measured noise std the filter takes, times the noise.* setting (rotor '
       'vibration reads as 10-30x a data sheet; an aiding sensor measured beyond '
       'integrity.vibration_warn_ratio times its setting is reported WARN)',
       low=1.0, high=1000.0, read_only=True),
    *GEOMETRY_PARAMS,
    # SR-UKF scaling (DESIGN §5).
    _p('ukf.alpha', 1.0,
       'Sigma-point spread; 1 keeps every weight >= 0 for L = 40 (see srukf docs)',
       low=1e-4, high=1.0, read_only=True),
    _p('ukf.beta', 2.0, 'Prior-distribution parameter (2 is optimal for Gaussians)',
       low=0.0, high=10.0, read_only=True),
    _p('ukf.kappa', 0.0, 'Secondary scaling parameter', low=-30.0, high=100.0,
       read_only=True),
    _p('ukf.kernel', 'auto',
       'SR-UKF step and published covariances: numba (the compiled kernel, numpy when '
       'numba is missing or fails), '
       'numpy (never loads numba), or auto (numba when importable); the environment '
       'variable TETHERED_UKF_KERNEL overrides it (tethered_ukf/srukf_kernel.py)',
       choices=('auto', 'numpy', 'numba'), read_only=True),
    # Fault handling (README "Faults"): innovation gates, lock-out resets, IMU and bias
    # plausibility, the integrity monitor.
    *(_p(f'gating.{sensor}_nis_gate', 25.0,
         f'A {sensor} measurement whose normalised innovation squared exceeds this is not '
         'fused (counted, reported); 0 turns the gate off', 'chi^2', low=0.0, high=1e6)
      for sensor in ('encoders', 'altimeter', 'magnetometer')),
    *(_p(f'gating.{sensor}_reset_after_s', after,
         f'When every {sensor} measurement is gated out for this long, the states it '
         'observes are reset to it (never locked out)', 's', low=0.05, high=600.0)
      for sensor, after in (('encoders', 5.0), ('altimeter', 5.0), ('magnetometer', 10.0))),
    _p('imu.max_angular_accel_rad_s2', 300.0,
       'A gyro sample implying a larger angular acceleration than this from the previous '
       'one is implausible: held (the recent plausible samples averaged instead), counted',
       'rad/s^2', low=1.0, high=1e6),
    _p('imu.max_accel_step_m_s2', 30.0,
       'An accelerometer sample differing from the previous one by more than this is '
       'implausible: held, counted', 'm/s^2', low=0.1, high=1e4),
    _p('imu.implausible_confirm', 5,
       'Consecutive implausible IMU samples that agree with each other are a real change: '
       'accepted from then on', low=1, high=1000),
    _p('imu.held_gyro_std_rad_s', 0.01,
       'Noise of a held gyro sample (one standing in for an implausible or non-finite '
       'sample): what the rate may have changed unseen, per sample', 'rad/s', low=1e-6,
       high=100.0),
    _p('imu.held_accel_std_m_s2', 0.1,
       'Noise of a held accelerometer sample, per sample', 'm/s^2', low=1e-6, high=1000.0),
    _p('imu.held_angular_accel_rad_s2', 0.05,
       "Least angular acceleration a held gyro value drifts by: the vehicle's own, measured "
       'over the last 2 s, where larger (a calm hover: 0.08 rms, in hard_gusts 0.17-0.19); '
       'the attitude drifts by half of it times the hold squared', 'rad/s^2', low=0.0,
       high=1e4),
    _p('imu.held_jerk_m_s3', 0.1,
       'Least jerk a held accelerometer value drifts by: the measured one where larger (a '
       'calm hover: 0.02 rms, in hard_gusts 0.64-0.71)', 'm/s^3', low=0.0, high=1e5),
    _p('limits.accel_bias_m_s2', 0.5, 'Largest accelerometer bias estimate (each axis)',
       'm/s^2', low=1e-4, high=50.0),
    _p('limits.gyro_bias_deg_s', 5.0, 'Largest gyroscope bias estimate (each axis)', 'deg/s',
       low=1e-4, high=500.0),
    _p('limits.mag_bias_ut', 20.0, 'Largest magnetometer bias estimate (each axis)', 'uT',
       low=1e-3, high=500.0),
    _p('integrity.window_s', 1.0,
       'The integrity monitor judges each sensor over its innovations of this long', 's',
       low=0.05, high=60.0, read_only=True),
    _p('integrity.nis_warn', 3.0,
       "WARN while a sensor's mean NIS per degree of freedom over the window exceeds this",
       low=1.0, high=1e6),
    _p('integrity.vibration_warn_ratio', 3.0,
       'WARN while the IMU noise measured from consecutive samples (rotor vibration) '
       'exceeds this many times the configured noise.*: the estimate is overconfident; '
       '0: off', low=0.0, high=1e4),
    _p('integrity.nis_error', 10.0,
       "ERROR while a sensor's mean NIS per degree of freedom over the window exceeds this",
       low=1.0, high=1e6),
    *(_p(f'integrity.{sensor}_stale_s', stale,
         f'WARN while no {sensor} measurement was fused for this long', 's', low=0.01,
         high=600.0)
      for sensor, stale in (('encoders', 0.5), ('altimeter', 1.0), ('magnetometer', 1.0))),
    *(_p(f'stuck.{sensor}_s', stuck,
         f'A {sensor} value repeated bit for bit for this long is a stuck sensor: refused '
         'until it changes (counted, WARN); 0 turns the check off', 's', low=0.0,
         high=600.0)
      for sensor, stuck in (('encoders', 0.25), ('altimeter', 0.0), ('magnetometer', 1.0))),
    # Initial standard deviations of the state: the velocity's and the biases' at a start
    # (the rest is the initialisation map's, tethered_ukf/initialisation.py), all of a
    # set_state, the yaw's without the magnetometer and q3's without the altimeter.
    _p('initial.tether_angle_deg', 2.0, 'Initial sigma of q1, q2', 'deg', low=1e-3, high=90.0),
    _p('initial.tether_length_m', 0.5, 'Initial sigma of q3', 'm', low=1e-4, high=100.0),
    _p('initial.velocity_m_s', 0.5, 'Initial sigma of each velocity component', 'm/s',
       low=1e-4, high=100.0),
    _p('initial.attitude_deg', 5.0, 'Initial sigma of each quaternion component, as an '
       'angle', 'deg', low=1e-3, high=90.0),
    _p('initial.accel_bias_m_s2', 0.1, 'Initial sigma of each accelerometer bias', 'm/s^2',
       low=1e-6, high=10.0),
    _p('initial.gyro_bias_deg_s', 0.2, 'Initial sigma of each gyroscope bias', 'deg/s',
       low=1e-6, high=100.0),
    _p('initial.mag_bias_ut', 1.0, 'Initial sigma of each magnetometer bias', 'uT',
       low=1e-6, high=100.0),
    # The start's tilt rests on the accelerometer's mean over this window (each sample
    # turned into the last one's axes by the gyro), its scatter checked against the noise.
    _p('initial.accel_window_s', 0.5,
       'A cold start averages this long of accelerometer samples at rate_hz (it waits '
       'for them): their noise and rotor vibration average down; 0 takes one sample (a '
       'change applies from the next reset)', 's', low=0.0,
       high=10.0),
    _p('initial.acceleration_m_s2', 0.2,
       "Sigma of each component of the vehicle's own mean acceleration over the start's "
       'window, which the accelerometer cannot tell from a tilt (a gusty hover: about '
       '0.15-0.2; a calm one: 0.01)', 'm/s^2', low=0.0, high=20.0),
    # A window whose IMU reads only its noise is a vehicle at rest (tethered_ukf/stillness.py)
    _p('initial.rest_variance_ratio', 2.0,
       "A cold start's window is at rest when the gyro's and the accelerometer's scatter are "
       'within this variance ratio of their noise.* settings and the mean rate within 3 '
       'sigma of the gyro bias; it then takes initial.rest_velocity_m_s and '
       'initial.rest_acceleration_m_s2; 0: never', low=0.0, high=100.0),
    _p('initial.rest_velocity_m_s', 0.5,
       'Sigma of each velocity component of a start at rest. The IMU cannot see a uniform '
       'motion (a winch reeling in at a constant rate), so by default as in flight; 0.02 '
       'where every start the IMU finds still is a vehicle at rest on its anchor (on the '
       'deck, the winch stopped)', 'm/s', low=1e-4, high=100.0),
    _p('initial.replay_window', True,
       "A cold start's first state is made at its window's first IMU sample and the filter "
       "run through the window's samples to its last, where the first estimate comes out: "
       'the encoders of that half second tell the velocity the IMU cannot '
       '(tethered_ukf/start_window.py); false: the state is made at the last sample of the '
       'latest aiding samples, the rest of the window unused'),
    _p('initial.rest_acceleration_m_s2', 0.01,
       "Sigma of each component of the vehicle's mean acceleration over a start's window "
       'at rest', 'm/s^2', low=0.0, high=20.0),
    *WMM_PARAMS,
)

#: ``controller_node``'s parameters (README "Parameters").
CONTROLLER_PARAMS: tuple[ParamSpec, ...] = (
    _p('tether_joint_names', ['tether_q1', 'tether_q2', 'tether_q3'],
       'JointState names of q1, q2 (rad) and q3 (m) in the tethered_ukf/tether estimates: '
       "the estimator's encoder_joint_names and tether_length_joint_name; three distinct "
       'names', length=3, read_only=True),
)


def check_controller_parameters(values: Mapping[str, Any], where: str = '') -> None:
    """
    Check what :func:`validate_value` cannot see alone in ``controller_node``'s parameters.

    Raises
    ------
    ConfigError
        ``tether_joint_names`` names one joint twice.

    """
    names = list(values['tether_joint_names'])
    if len(set(names)) != len(names):
        prefix = f'{where}: ' if where else ''
        raise ConfigError(f"{prefix}parameter 'tether_joint_names' = {names!r} names a "
                          'joint twice; q1, q2 and q3 need three distinct names')
