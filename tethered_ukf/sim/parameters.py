"""
Parameter schemas of the simulator and of its scenarios.

Two kinds of ROS 2 parameter file configure a simulation:

* ``config/sim.yaml`` (section ``sim_node``): the vehicle, its sensors, the controller,
  rates, frames, topics and run options. :data:`SIM_PARAMS` is its schema; ``sim_node``
  declares its ROS parameters from it, and ``tethered-ukf simulate`` reads the same file.
* a scenario file such as ``config/experiment1.yaml`` (section ``scenario``): what
  happens during the flight - duration, initial tether, platform moves, yaw reference,
  wind. :data:`SCENARIO_PARAMS` is its schema. ROS parameters hold only scalars and flat
  arrays, so the platform steps are parallel arrays (``step_times_s`` and the flattened
  ``step_offsets_m``, three numbers per step); :func:`load_scenario` checks that they agree.

Geometry, noise, frame, topic and WMM parameters carry the estimator's names and defaults
(``tethered_ukf.config.ESTIMATOR_PARAMS``), so that the simulated vehicle is, by default,
the one the filter is configured for.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
import math
import os
from pathlib import Path
from typing import Any

from tethered_ukf.config import (ConfigError, default_config_path, GEOMETRY_PARAMS,
                                 load_parameters, MOUNTING_PARAMS, ParamSpec, WMM_PARAMS)

__all__ = [
    'SCENARIO_NODE',
    'SCENARIO_PARAMS',
    'SIM_NODE',
    'SIM_PARAMS',
    'TIMED_SENSORS',
    'TIMING_SUFFIXES',
    'load_scenario_parameters',
    'load_sim_parameters',
    'resolve_scenario_path',
]

#: Top-level key of the simulator's parameter file (the ROS node name).
SIM_NODE = 'sim_node'
#: Top-level key of a scenario file.
SCENARIO_NODE = 'scenario'


def _p(name: str, default: Any, description: str, unit: str = '', **kw: Any) -> ParamSpec:
    return ParamSpec(name, default, description, unit, **kw)


_RATE = {'low': 1, 'high': 10000, 'read_only': True}

#: Sensors whose sampling and delivery timing can be configured (``timing.<sensor>.*``),
#: by stream name (the same names as ``rates.<sensor>_hz``); truth is always exact.
TIMED_SENSORS = ('imu', 'encoders', 'magnetometer', 'altimeter', 'platform')
#: The timing parameters of each sensor, by suffix (the IMU has no phase: it is the grid).
TIMING_SUFFIXES = ('phase_s', 'jitter_s', 'delay_s', 'delay_jitter_s', 'drop_probability')


def _timing_params(sensor: str) -> tuple[ParamSpec, ...]:
    rate = f'rates.{sensor}_hz'
    prefix = f'timing.{sensor}.'
    specs = [] if sensor == 'imu' else [
        _p(prefix + 'phase_s', 0.0,
           f'Sampling instant after the IMU grid: sample k is taken at k / {rate} + phase '
           '(below one period)', 's', low=0.0, high=1.0, read_only=True)]
    specs += [
        _p(prefix + 'jitter_s', 0.0,
           'Sampling jitter, half-width of a uniform distribution: each sample is taken at '
           'its nominal instant plus U(-jitter, +jitter); the header stamp is that actual '
           'instant and the value the truth there (below half a period)', 's',
           low=0.0, high=0.5, read_only=True),
        _p(prefix + 'delay_s', 0.0,
           'Delivery delay: a sample is logged (bag log time) and published (sim_node) at '
           'its stamp plus this', 's', low=0.0, high=10.0, read_only=True),
        _p(prefix + 'delay_jitter_s', 0.0,
           'Half-width of a uniform variation of the delivery delay (at most delay_s, and '
           'below half a period so that messages arrive in the order they were measured)',
           's', low=0.0, high=10.0, read_only=True),
        _p(prefix + 'drop_probability', 0.0,
           'Probability that a sample is lost (never logged nor published); seeded', '',
           low=0.0, high=0.99, read_only=True),
    ]
    return tuple(specs)


#: The simulator's parameters (``config/sim.yaml``, section ``sim_node``).
SIM_PARAMS: tuple[ParamSpec, ...] = (
    # What to run.
    _p('scenario', 'experiment1',
       'Scenario: a name in the config directory (experiment1 -> config/experiment1.yaml) '
       'or the path of a scenario file', read_only=True),
    _p('seed', 1, 'Seed of every random draw (sensor errors, noise, wind gusts)',
       low=0, high=2**31 - 1, read_only=True),
    _p('ideal_sensors', False, 'Noise-free, bias-free sensors', read_only=True),
    _p('epoch_s', 1000.0,
       'Header stamp of simulation time 0 (a valid, non-zero ROS time)', 's',
       low=0.0, high=2.0e9, read_only=True),
    # Live node only.
    _p('real_time_factor', 1.0,
       'sim_node pace: simulated seconds per wall-clock second; 0 runs as fast as the '
       'node can publish', low=0.0, high=1000.0),
    _p('wait_for_subscribers', 0,
       'sim_node: before starting, wait until the IMU topic has this many subscribers '
       '(0: start at once)', low=0, high=1000, read_only=True),
    _p('loop', False,
       'sim_node: start the scenario again at its end (same seed, stamps keep increasing) '
       'instead of exiting', read_only=True),
    _p('command_timeout_s', 0.1,
       'sim_node in closed loop: when no command has arrived for this long (simulated '
       'time), the hover controller holds trim until commands resume (10 command periods '
       'by default; late commands that keep arriving are flown)', 's', low=0.01, high=60.0,
       read_only=True),
    # Rates: every output rate must divide the physics rate.
    _p('physics_rate_hz', 1000, 'RK4 integration rate of the truth dynamics', 'Hz',
       low=500, high=20000, read_only=True),
    _p('controller_rate_hz', 100,
       'Hover controller rate (zero-order hold between updates)', 'Hz', **_RATE),
    _p('rates.imu_hz', 100, 'IMU sample rate (imu/data)', 'Hz', **_RATE),
    _p('rates.encoders_hz', 100, 'Tether joint encoder rate', 'Hz', **_RATE),
    _p('rates.magnetometer_hz', 10, 'Magnetometer rate', 'Hz', **_RATE),
    _p('rates.altimeter_hz', 10, 'Radar altimeter rate', 'Hz', **_RATE),
    _p('rates.platform_hz', 100, 'Platform odometry rate', 'Hz', **_RATE),
    _p('rates.truth_hz', 100,
       'Truth rate (odometry and tether); with the defaults truth shares the IMU stamps',
       'Hz', **_RATE),
    _p('rates.biases_hz', 1, 'Rate of the (constant) truth sensor-error message', 'Hz',
       **_RATE),
    # Frames (REP-103/105, DESIGN §3).
    _p('frames.world', 'world', 'Inertial frame N (ENU): parent of the platform odometry',
       read_only=True),
    _p('frames.platform', 'platform', 'Platform frame S, origin at the anchor PS',
       read_only=True),
    _p('frames.anchor', 'tether_anchor',
       'Frame of the tether anchor PS, ENU axes: the parent of the truth pose',
       read_only=True),
    _p('frames.base_link', 'base_link',
       'Helicopter body frame (FLU, origin at the centre of mass HO)', read_only=True),
    _p('frames.truth_base_link', 'base_link_truth',
       "The true body frame in the bags' /tf (tether_anchor -> it, from the truth "
       "odometry): not base_link, which the estimator's TF owns", read_only=True),
    _p('frames.imu', 'imu_link', 'IMU frame, at the IMU, axes by mounting.imu_rpy_deg',
       read_only=True),
    _p('frames.magnetometer', 'magnetometer_link',
       'Magnetometer frame, axes by mounting.magnetometer_rpy_deg', read_only=True),
    _p('frames.altimeter', 'altimeter_link', 'Radar altimeter frame, at PA',
       read_only=True),
    _p('frames.encoders', 'base_link', 'Frame id of the tether encoder JointState',
       read_only=True),
    # Topics (DESIGN §6).
    _p('topics.imu', 'imu/data', 'sensor_msgs/Imu, 100 Hz', read_only=True),
    _p('topics.encoders', 'tether/joint_states',
       'sensor_msgs/JointState with the tether joint angles q1, q2', read_only=True),
    _p('topics.magnetometer', 'magnetic_field', 'sensor_msgs/MagneticField (Tesla)',
       read_only=True),
    _p('topics.altimeter', 'altimeter', 'sensor_msgs/Range', read_only=True),
    _p('topics.platform_odom', 'platform/odom',
       'nav_msgs/Odometry: platform pose in the world frame, twist in platform axes',
       read_only=True),
    _p('topics.truth_odom', 'sim/truth/odom',
       'nav_msgs/Odometry: true pose of HO from the anchor PS (ENU axes), twist in '
       'base_link', read_only=True),
    _p('topics.truth_tether', 'sim/truth/tether',
       'sensor_msgs/JointState: true q1, q2 (rad), q3 (m) and their rates', read_only=True),
    _p('topics.truth_biases', 'sim/truth/biases',
       'sensor_msgs/JointState: drawn sensor biases and noise standard deviations, SI',
       read_only=True),
    _p('topics.clock', '/clock', 'rosgraph_msgs/Clock (sim_node only)', read_only=True),
    _p('topics.tether_command', 'tether_controller/command',
       'nav_msgs/Odometry in (sim_node in closed loop, feedback: estimate): the input '
       'of the hover controller, from controller_node', read_only=True),
    _p('topics.command_flown', 'sim/closed_loop/flown',
       'sensor_msgs/TimeReference out (sim_node in closed loop), one per controller step: '
       'header.stamp the step, time_ref the stamp of the command flown (zero when trim was '
       'held), source command, trim or timeout', read_only=True),
    _p('encoder_joint_names', ['tether_q1', 'tether_q2'],
       'JointState names of the two tether joint angles q1, q2', length=2, read_only=True),
    # Vehicle: a small (12-15 kg) helicopter.
    _p('vehicle.mass_kg', 13.0, 'Mass of the helicopter', 'kg', low=0.5, high=500.0,
       read_only=True),
    _p('vehicle.inertia_kg_m2', [0.45, 1.3, 1.1],
       'Principal moments Ixx, Iyy, Izz about HO in H', 'kg m^2', low=1e-4, high=1e4,
       length=3, read_only=True),
    _p('vehicle.inertia_products_kg_m2', [0.0, 0.0, 0.0],
       'Products of inertia Ixy, Ixz, Iyz (tensor off-diagonal entries)', 'kg m^2',
       low=-1e4, high=1e4, length=3, read_only=True),
    _p('vehicle.drag_linear_n_s_m', [0.5, 0.5, 1.0],
       'Linear aerodynamic drag per body axis, on the air-relative velocity', 'N s/m',
       low=0.0, high=1e3, length=3, read_only=True),
    _p('vehicle.drag_quadratic_n_s2_m2', [0.25, 0.35, 0.6],
       'Quadratic aerodynamic drag per body axis', 'N s^2/m^2', low=0.0, high=1e3,
       length=3, read_only=True),
    _p('vehicle.rotational_damping_n_m_s', [0.3, 0.3, 0.1],
       'Aerodynamic damping of the body rates', 'N m s/rad', low=0.0, high=1e3, length=3,
       read_only=True),
    _p('vehicle.thrust_time_constant_s', 0.05, 'First-order lag of the rotor thrust', 's',
       low=1e-3, high=2.0, read_only=True),
    _p('vehicle.torque_time_constant_s', 0.03, 'First-order lag of the body torques', 's',
       low=1e-3, high=2.0, read_only=True),
    _p('vehicle.thrust_max_n', 400.0, 'Largest rotor thrust (the least is 0)', 'N',
       low=1.0, high=1e5, read_only=True),
    _p('vehicle.torque_max_n_m', [20.0, 20.0, 10.0], 'Largest body torque per axis', 'N m',
       low=1e-3, high=1e4, length=3, read_only=True),
    # Geometry: the estimator's names and defaults; g may be 0 here for physics tests.
    *(replace(spec, low=0.0) if spec.name == 'geometry.gravity_m_s2' else spec
      for spec in GEOMETRY_PARAMS),
    # Sensor mounting (off by default: the sensors' axes are base_link's). The IMU and the
    # magnetometer then report their readings in their own axes, as a rotated sensor does.
    *MOUNTING_PARAMS,
    # Tether.
    _p('tether.tension_n', 40.0,
       'TC: constant tension the winch keeps, pulling PH towards PS (0: no tether force)',
       'N', low=0.0, high=1e4, read_only=True),
    # Hover controller (cascaded position -> attitude -> torque, on the true state).
    _p('controller.enabled', True,
       'Run the hover controller; when false the thrust and torques stay at their trim',
       read_only=True),
    _p('controller.position_bandwidth_rad_s', 1.2,
       'Position loop: PID with a triple closed-loop pole at minus this', 'rad/s',
       low=0.01, high=20.0, read_only=True),
    _p('controller.integral_limit_m_s2', 3.0,
       'Bound of the position integrator contribution, per axis', 'm/s^2',
       low=0.0, high=50.0, read_only=True),
    _p('controller.max_tilt_deg', 30.0, 'Largest commanded tilt of h3 from the vertical',
       'deg', low=1.0, high=80.0, read_only=True),
    _p('controller.attitude_bandwidth_rad_s', 10.0,
       'Roll/pitch loop natural frequency', 'rad/s', low=0.1, high=100.0, read_only=True),
    _p('controller.yaw_bandwidth_rad_s', 4.0, 'Yaw loop natural frequency', 'rad/s',
       low=0.1, high=100.0, read_only=True),
    _p('controller.attitude_damping', 0.8, 'Damping ratio of the attitude loops',
       low=0.1, high=5.0, read_only=True),
    _p('controller.tether_feedforward', True,
       'Cancel the tether force and torque, computed from the known tension and the fed '
       'back tether direction', read_only=True),
    # Sensor noise: paper Table I, the estimator's names and defaults.
    _p('noise.accel_density_ug_rthz', 400.0,
       'Accelerometer white-noise density (per-sample std = density * sqrt(imu rate))',
       'ug/sqrt(Hz)', low=0.0, high=1e5, read_only=True),
    _p('noise.gyro_rms_deg_s', 0.05, 'Gyroscope noise, rms per sample', 'deg/s',
       low=0.0, high=100.0, read_only=True),
    _p('noise.encoder_rms_deg', 0.5, 'Tether joint encoder noise, rms', 'deg',
       low=0.0, high=20.0, read_only=True),
    _p('noise.altimeter_rms_m', 0.1, 'Radar altimeter noise, rms', 'm', low=0.0, high=10.0,
       read_only=True),
    _p('noise.magnetometer_rms_ut', 0.4, 'Magnetometer noise per axis, rms', 'uT',
       low=0.0, high=100.0, read_only=True),
    _p('noise.random_std', True,
       'Draw each noise standard deviation uniformly in (0, sigma] as the paper does; '
       'false: use sigma itself', read_only=True),
    _p('noise.bias_bound_sigmas', 2.0,
       'Accelerometer, gyroscope and magnetometer biases are drawn uniformly in '
       '[-k sigma, k sigma] per axis (the paper: 2)', low=0.0, high=100.0, read_only=True),
    # Platform odometry noise (off by default: the odometry is exact).
    _p('noise.platform_velocity_rms_m_s', 0.0,
       'White noise on the platform odometry velocity, per world axis, rms (the message '
       'twist covariance says so)', 'm/s', low=0.0, high=10.0, read_only=True),
    _p('noise.platform_attitude_rms_deg', 0.0,
       'White noise on the platform odometry attitude: a rotation vector per world axis, '
       'rms (the message pose covariance says so)', 'deg', low=0.0, high=20.0,
       read_only=True),
    # Rotor vibration on the IMU (off by default; tethered_ukf/sim/vibration.py).
    _p('vibration.rotor_hz', 27.0,
       'Main-rotor frequency: a sinusoid once per revolution and its harmonic at twice '
       'this, point-sampled at the IMU rate (above half of it they alias)', 'Hz',
       low=0.1, high=1000.0, read_only=True),
    _p('vibration.accel_amplitude_m_s2', [0.0, 0.0, 0.0],
       'Accelerometer vibration amplitude at the rotor frequency, per base_link axis',
       'm/s^2', low=0.0, high=100.0, length=3, read_only=True),
    _p('vibration.gyro_amplitude_deg_s', [0.0, 0.0, 0.0],
       'Gyroscope vibration amplitude at the rotor frequency, per base_link axis', 'deg/s',
       low=0.0, high=100.0, length=3, read_only=True),
    _p('vibration.harmonic_ratio', 0.5,
       'Amplitude of the twice-per-revolution sinusoid over the fundamental', '',
       low=0.0, high=10.0, read_only=True),
    _p('vibration.accel_band_std_m_s2', [0.0, 0.0, 0.0],
       'Accelerometer band noise around the rotor frequency (seeded), std per axis',
       'm/s^2', low=0.0, high=100.0, length=3, read_only=True),
    _p('vibration.gyro_band_std_deg_s', [0.0, 0.0, 0.0],
       'Gyroscope band noise around the rotor frequency (seeded), std per axis', 'deg/s',
       low=0.0, high=100.0, length=3, read_only=True),
    _p('vibration.band_width_hz', 2.0,
       'Width of the band noise resonance around the (aliased) rotor frequency', 'Hz',
       low=0.01, high=100.0, read_only=True),
    # Sensor details.
    _p('sensors.encoder_bits', 0,
       'Quantise the encoder angles to this many bits per turn (12 for the US Digital '
       'MAE3); 0 does not quantise', low=0, high=24, read_only=True),
    _p('sensors.altimeter_min_range_m', 0.2, 'Radar altimeter minimum range', 'm',
       low=0.0, high=1e4, read_only=True),
    _p('sensors.altimeter_max_range_m', 100.0, 'Radar altimeter maximum range', 'm',
       low=0.01, high=1e5, read_only=True),
    _p('sensors.altimeter_field_of_view_rad', 0.35, 'Radar altimeter beam width', 'rad',
       low=0.0, high=3.2, read_only=True),
    # World Magnetic Model: the estimator's names and defaults.
    *WMM_PARAMS,
    # Sensor timing (all off by default: every sample exactly on its rate's grid, logged
    # and published at its stamp).
    *(spec for sensor in TIMED_SENSORS for spec in _timing_params(sensor)),
)

#: A scenario's parameters (section ``scenario`` of ``config/<name>.yaml``). The defaults
#: describe a static 60 s hover.
SCENARIO_PARAMS: tuple[ParamSpec, ...] = (
    _p('description', 'static hover', 'One line saying what the scenario is'),
    _p('duration_s', 60.0, 'Simulated time', 's', low=0.01, high=86400.0),
    _p('feedback', 'truth',
       "Controller feedback: the true state, or the filter's estimate (the closed loop "
       'with the estimator)', choices=('truth', 'estimate')),
    _p('reference', 'hold_position',
       'hold_position: keep HO at its initial inertial position; tether_vertical: keep HO '
       'at its initial position relative to the anchor PS (tether vertical, constant '
       'length) while the platform moves', choices=('hold_position', 'tether_vertical')),
    _p('initial.tether_length_m', 10.0,
       'Initial tether length q3 (the tether starts vertical, the helicopter at rest in '
       'trim for the wind of t=0: level in calm air)', 'm',
       low=0.5, high=1000.0),
    _p('initial.yaw_deg', 0.0, 'Initial yaw of the helicopter (h1 from east)', 'deg',
       low=-180.0, high=180.0),
    _p('yaw_reference.times_s', [],
       'Times at which the yaw reference changes (non-decreasing)', 's', low=0.0),
    _p('yaw_reference.values_deg', [],
       'Yaw reference from each of those times on (one per time)', 'deg',
       low=-180.0, high=180.0),
    _p('yaw_reference.transition_s', 1.0,
       'Each yaw reference change is a quintic blend lasting this long (0: a step)', 's',
       low=0.0, high=600.0),
    _p('platform.initial_position_m', [0.0, 0.0, 0.0],
       'Initial anchor PS in the world frame (ENU)', 'm', low=-1e6, high=1e6, length=3),
    _p('platform.heading_deg', 0.0, 'Platform heading (s1 from east, about n3)', 'deg',
       low=-180.0, high=180.0),
    _p('platform.step_times_s', [], 'Start time of each platform move (non-decreasing)',
       's', low=0.0),
    _p('platform.step_offsets_m', [],
       'Displacement of each move in world ENU axes, three numbers per move, flattened '
       '([dx1, dy1, dz1, dx2, ...])', 'm', low=-1e5, high=1e5),
    _p('platform.step_duration_s', 2.0,
       'Each move is a quintic (zero velocity and acceleration at both ends) lasting this '
       'long', 's', low=0.01, high=600.0),
    _p('platform.roll_amplitude_deg', 0.0, 'Sinusoidal platform roll (ship deck)', 'deg',
       low=0.0, high=45.0),
    _p('platform.roll_period_s', 8.0, 'Period of the platform roll', 's', low=0.1,
       high=1e4),
    _p('platform.pitch_amplitude_deg', 0.0, 'Sinusoidal platform pitch', 'deg', low=0.0,
       high=45.0),
    _p('platform.pitch_period_s', 6.0, 'Period of the platform pitch', 's', low=0.1,
       high=1e4),
    _p('platform.heave_amplitude_m', 0.0, 'Sinusoidal vertical motion of the platform', 'm',
       low=0.0, high=100.0),
    _p('platform.heave_period_s', 10.0, 'Period of the heave', 's', low=0.1, high=1e4),
    _p('wind.mean_m_s', [0.0, 0.0, 0.0], 'Constant wind (air velocity, world ENU)', 'm/s',
       low=-100.0, high=100.0, length=3),
    _p('wind.gust_std_m_s', [0.0, 0.0, 0.0],
       'Standard deviation of the gusts per world axis (seeded, a sum of sinusoids with a '
       'first-order spectrum)', 'm/s', low=0.0, high=50.0, length=3),
    _p('wind.gust_time_constant_s', 3.0, 'Correlation time of the gusts', 's',
       low=0.05, high=1e4),
)


def resolve_scenario_path(scenario: str | os.PathLike) -> Path:
    """
    Find a scenario file from a name or a path.

    Parameters
    ----------
    scenario
        ``experiment1`` (a file ``experiment1.yaml`` of the config directory) or the path of
        a scenario file.

    Returns
    -------
    Path
        The scenario file, which exists.

    Raises
    ------
    ConfigError
        Neither a shipped scenario nor an existing file.

    """
    text = os.fspath(scenario)
    path = Path(text)
    if path.is_file():
        return path
    looks_like_name = (os.sep not in text and '/' not in text and not text.endswith('.yaml'))
    if looks_like_name:
        shipped = default_config_path(text + '.yaml')
        if _is_scenario_file(shipped):
            return shipped
    # config/ also holds simulator and estimator parameter files: not scenarios.
    available = sorted(p.stem for p in default_config_path('x').parent.glob('*.yaml')
                       if _is_scenario_file(p))
    raise ConfigError(f'no scenario {text!r}: not a file, nor one of the shipped scenarios '
                      f'({", ".join(available) or "none"})')


def _is_scenario_file(path: Path) -> bool:
    """Whether ``path`` is a YAML file with a top-level ``scenario`` section."""
    import yaml

    if not path.is_file():
        return False
    try:
        document = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError):
        return False
    return isinstance(document, dict) and 'scenario' in document


def load_sim_parameters(path: str | os.PathLike | None = None,
                        overrides: Mapping[str, Any] | None = None,
                        overrides_where: str | None = None) -> dict[str, Any]:
    """
    Read and check the simulator parameters.

    Parameters
    ----------
    path
        A parameter file with a ``sim_node`` section; None reads the shipped
        ``config/sim.yaml`` when it exists, else uses the built-in defaults.
    overrides
        Dotted name -> value, applied last (``--set``).
    overrides_where
        Where the overrides came from (``--set``), named in error messages.

    Returns
    -------
    dict
        Every name of :data:`SIM_PARAMS` mapped to its validated value.

    Raises
    ------
    ConfigError
        A bad file or value, or rates that do not fit the physics rate.

    """
    if path is None:
        shipped = default_config_path('sim.yaml')
        path = shipped if shipped.is_file() else None
    values = load_parameters(SIM_PARAMS, path, SIM_NODE, overrides, overrides_where)
    where = str(path) if path is not None else 'built-in defaults'
    if overrides and overrides_where:
        where += f' with {overrides_where}'
    check_sim_parameters(values, where)
    return values


def check_sim_parameters(values: Mapping[str, Any], where: str) -> None:
    """
    Check the relations between simulator parameters that one spec cannot express.

    Parameters
    ----------
    values
        Validated values of :data:`SIM_PARAMS`.
    where
        What to name in error messages (a file).

    Raises
    ------
    ConfigError
        A rate that does not divide the physics rate, a tick that is not a whole number
        of nanoseconds, an inertia that is not positive definite, inverted ranges, or a
        sensor timing that does not fit the sensor's period.

    """
    physics = values['physics_rate_hz']
    if 1_000_000_000 % physics:
        raise ConfigError(f'{where}: physics_rate_hz = {physics} must divide 1e9 so that '
                          'every step is a whole number of nanoseconds')
    for name in ('controller_rate_hz',) + tuple(n for n in values if n.startswith('rates.')):
        if physics % values[name]:
            raise ConfigError(f'{where}: {name} = {values[name]} Hz must divide '
                              f'physics_rate_hz = {physics} Hz')
    ixx, iyy, izz = values['vehicle.inertia_kg_m2']
    ixy, ixz, iyz = values['vehicle.inertia_products_kg_m2']
    minors = (ixx, ixx * iyy - ixy ** 2,
              ixx * (iyy * izz - iyz ** 2) - ixy * (ixy * izz - iyz * ixz)
              + ixz * (ixy * iyz - iyy * ixz))
    if min(minors) <= 0.0:
        raise ConfigError(f'{where}: the inertia tensor from vehicle.inertia_kg_m2 and '
                          'vehicle.inertia_products_kg_m2 is not positive definite')
    if values['sensors.altimeter_min_range_m'] >= values['sensors.altimeter_max_range_m']:
        raise ConfigError(f'{where}: sensors.altimeter_min_range_m must be below '
                          'sensors.altimeter_max_range_m')
    for sensor in TIMED_SENSORS:
        _check_timing(values, where, sensor)


def _check_timing(values: Mapping[str, Any], where: str, sensor: str) -> None:
    period = 1.0 / values[f'rates.{sensor}_hz']
    prefix = f'{where}: timing.{sensor}.'
    phase = values.get(f'timing.{sensor}.phase_s', 0.0)
    jitter = values[f'timing.{sensor}.jitter_s']
    delay = values[f'timing.{sensor}.delay_s']
    delay_jitter = values[f'timing.{sensor}.delay_jitter_s']
    if phase >= period:
        raise ConfigError(f"{prefix}phase_s = {phase:g} s must be below the sensor's period "
                          f'{period:g} s (rates.{sensor}_hz)')
    # Within half a period each sensor's samples keep their order, in stamp and in delivery.
    if jitter >= 0.5 * period:
        raise ConfigError(f"{prefix}jitter_s = {jitter:g} s must be below half the sensor's "
                          f'period ({0.5 * period:g} s)')
    if delay_jitter >= 0.5 * period:
        raise ConfigError(f'{prefix}delay_jitter_s = {delay_jitter:g} s must be below half '
                          f"the sensor's period ({0.5 * period:g} s)")
    if delay_jitter > delay:
        raise ConfigError(f'{prefix}delay_jitter_s = {delay_jitter:g} s must not exceed '
                          f'delay_s = {delay:g} s: a sample cannot arrive before it is taken')


def load_scenario_parameters(scenario: str | os.PathLike,
                             overrides: Mapping[str, Any] | None = None,
                             overrides_where: str | None = None) -> dict[str, Any]:
    """
    Read and check a scenario file.

    Parameters
    ----------
    scenario
        A shipped scenario name (``experiment1``) or a path (see
        :func:`resolve_scenario_path`).
    overrides
        Dotted name -> value, applied after the file.
    overrides_where
        Where the overrides came from (command-line options), named in error messages.

    Returns
    -------
    dict
        Every name of :data:`SCENARIO_PARAMS` mapped to its validated value, plus
        ``name`` (the file's stem) and ``path``.

    Raises
    ------
    ConfigError
        No such scenario, a bad value, or parallel arrays that disagree.

    """
    path = resolve_scenario_path(scenario)
    values = load_parameters(SCENARIO_PARAMS, path, SCENARIO_NODE, overrides, overrides_where)
    _check_schedule(values, path, 'platform.step_times_s', 'platform.step_offsets_m', 3)
    _check_schedule(values, path, 'yaw_reference.times_s', 'yaw_reference.values_deg', 1)
    values['name'] = path.stem
    values['path'] = str(path)
    return values


def _check_schedule(values: Mapping[str, Any], path: Path, times_name: str,
                    values_name: str, per_time: int) -> None:
    times = values[times_name]
    entries = values[values_name]
    if len(entries) != per_time * len(times):
        what = f'{per_time} numbers per time' if per_time > 1 else 'one per time'
        raise ConfigError(f'{path}: {values_name} has {len(entries)} numbers but '
                          f'{times_name} has {len(times)} times ({what} expected: '
                          f'{per_time * len(times)})')
    if any(b < a for a, b in zip(times, times[1:])):
        raise ConfigError(f'{path}: {times_name} = {times} must be non-decreasing')
    if any(not math.isfinite(t) for t in times):
        raise ConfigError(f'{path}: {times_name} must be finite')
