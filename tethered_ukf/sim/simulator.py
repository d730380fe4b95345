"""
The simulation loop: truth dynamics, hover controller and sensors, in batches.

:class:`Simulation` integrates the helicopter with RK4 at the physics rate, runs the
controller at its rate (zero-order hold), records the true state at every output tick
and, per batch of ticks, samples the sensors vectorised. Every output rate divides the
physics rate, so every stream's samples fall on physics steps, and streams that share a
rate share their stamps: with the defaults truth, IMU, encoders and platform odometry are
all at the same 100 Hz instants, and the 10 Hz sensors at every tenth of them.

Stamps are integer nanoseconds ``epoch + k * tick`` (simulation time, starting at the
configured epoch, not at 0, so that they are valid ROS times).

A sensor with ``timing.<sensor>.*`` parameters (:mod:`tethered_ukf.sim.timing`) is sampled
at its own instants instead: phase-shifted and jittered off the grid, each value is the
truth at its stamp - the physics state there is one RK4 sub-step from the physics step
before it, with the command held over that step, as the trajectory itself is integrated -
and each sample carries its delivery time (stamp plus delay) and may be dropped. Truth
stays on the grid.

Random streams are spawned from the seed in a fixed order (sensor errors, wind, then one
per sensor), so a seed always gives the same run whatever the batch size, and adding a
stream later does not change the others.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np

from tethered_ukf.sim import sensors
from tethered_ukf.sim.controller import ControllerInput, ControllerParams, HoverController
from tethered_ukf.sim.parameters import TIMED_SENSORS
from tethered_ukf.sim.physics import (HelicopterDynamics, POS, QUAT, RATES, STATE_SIZE, THRUST,
                                      VehicleParams, VEL)
from tethered_ukf.sim.platform_motion import PlatformState
from tethered_ukf.sim.scenario import Scenario
from tethered_ukf.sim.tether import tether_geometry, TetherGeometry
from tethered_ukf.sim.timing import Samples, Schedule, SensorTiming
from tethered_ukf.sim.trim import solve_trim, Trim
from tethered_ukf.sim.vibration import PlatformOdometryNoise, VibrationParams, VibrationSource
from tethered_ukf.sim.wind import Wind

__all__ = ['Batch', 'Readings', 'Simulation', 'SimulationError', 'STREAMS']

#: Output streams, in the order their messages are emitted at a shared stamp.
STREAMS = ('imu', 'encoders', 'magnetometer', 'altimeter', 'platform', 'truth', 'biases')
_RATE_PARAM = {'imu': 'rates.imu_hz', 'encoders': 'rates.encoders_hz',
               'magnetometer': 'rates.magnetometer_hz', 'altimeter': 'rates.altimeter_hz',
               'platform': 'rates.platform_hz', 'truth': 'rates.truth_hz',
               'biases': 'rates.biases_hz'}
# SeedSequence children, by purpose; append new purposes at the end.
_RNG_ORDER = ('errors', 'wind', 'accelerometer', 'gyroscope', 'encoders', 'magnetometer',
              'altimeter', 'timing', 'vibration', 'platform')


class SimulationError(RuntimeError):
    """A simulation that cannot run as configured."""


@dataclass(frozen=True)
class Readings:
    """
    One stream's samples in a batch: ``rows`` index the batch's ticks.

    ``rows`` is the tick at or before each sample (the sample's own tick unless its timing
    moves it off the grid). ``values`` holds the readings, one row per sample (IMU:
    ``[gyro(3), accel(3)]``; encoders: ``[q1, q2]`` rad; magnetometer: field T; altimeter:
    range m; platform: ``[position(3), quaternion(4), velocity(3), angular velocity(3)]``,
    world ENU); empty for truth and biases. ``stamp_ns`` is each sample's header stamp
    (the instant it was taken) and ``delivery_ns`` when it is logged or published. Dropped
    samples are not in it.
    """

    rows: np.ndarray
    values: np.ndarray
    stamp_ns: np.ndarray
    delivery_ns: np.ndarray


@dataclass(frozen=True)
class Batch:
    """
    Consecutive output ticks: the true state at each and the sensor readings.

    Arrays have one row per tick. ``state`` is the physics state (see
    :mod:`tethered_ukf.sim.physics`) and ``state_rate`` its time derivative, so
    ``state_rate[:, 3:6]`` is the inertial acceleration and ``state_rate[:, 10:13]`` the
    body angular acceleration. ``command`` is the saturated actuator command
    ``[thrust, tx, ty, tz]`` held from each tick.
    """

    tick: np.ndarray
    time_s: np.ndarray
    stamp_ns: np.ndarray
    state: np.ndarray
    state_rate: np.ndarray
    command: np.ndarray
    platform: PlatformState
    tether: TetherGeometry
    wind_m_s: np.ndarray
    readings: Mapping[str, Readings]

    @property
    def position_m(self) -> np.ndarray:
        """HO, world ENU, m."""
        return self.state[:, POS]

    @property
    def velocity_m_s(self) -> np.ndarray:
        """Inertial velocity of HO, world ENU, m/s."""
        return self.state[:, VEL]

    @property
    def quaternion(self) -> np.ndarray:
        """Attitude ``[w, x, y, z]``, body to world."""
        return self.state[:, QUAT]

    @property
    def rates_rad_s(self) -> np.ndarray:
        """Body angular velocity, rad/s."""
        return self.state[:, RATES]

    @property
    def acceleration_m_s2(self) -> np.ndarray:
        """Inertial acceleration of HO, world ENU, m/s²."""
        return self.state_rate[:, VEL]

    @property
    def angular_acceleration_rad_s2(self) -> np.ndarray:
        """Body angular acceleration, rad/s²."""
        return self.state_rate[:, RATES]


Feedback = Callable[[float, list], ControllerInput]


class Simulation:
    """
    A configured run: vehicle, scenario, seed and sensors.

    Parameters
    ----------
    params
        Validated simulator parameters (:func:`~tethered_ukf.sim.parameters.load_sim_parameters`).
    scenario
        The scenario.
    seed
        Overrides ``params['seed']``.
    ideal_sensors
        Overrides ``params['ideal_sensors']``.
    feedback
        ``feedback(t_s, state) -> ControllerInput`` replaces the truth feedback (the
        closed loop with an estimator); needed when the scenario asks for estimate feedback.
        An input with ``position_reference_m`` also sets the position reference.

    Raises
    ------
    SimulationError
        Estimate feedback asked for without a feedback function, or rates that do not fit.

    """

    def __init__(self, params: Mapping[str, Any], scenario: Scenario, *,
                 seed: int | None = None, ideal_sensors: bool | None = None,
                 feedback: Feedback | None = None) -> None:
        self.params = dict(params)
        self.scenario = scenario
        self.seed = int(params['seed'] if seed is None else seed)
        self.ideal_sensors = bool(params['ideal_sensors'] if ideal_sensors is None
                                  else ideal_sensors)
        if scenario.feedback == 'estimate' and feedback is None:
            raise SimulationError(
                f'scenario {scenario.name!r} closes the loop on the estimate '
                '(feedback: estimate), which needs the estimator in the loop; run it on '
                'truth feedback instead (feedback: truth)')
        self._feedback = feedback
        self.vehicle = VehicleParams.from_parameters(params)
        self.controller_params = ControllerParams.from_parameters(params)
        self.geometry = sensors.SensorGeometry.from_parameters(params)
        self.nominal_noise = sensors.NominalNoise.from_parameters(params)
        rngs = self._rngs()
        self.errors = (sensors.SensorErrors.ideal() if self.ideal_sensors else
                       sensors.SensorErrors.draw(self.nominal_noise, rngs['errors'],
                                                 params['noise.random_std'],
                                                 params['noise.bias_bound_sigmas']))
        self.earth_field_T = sensors.earth_field(params)
        # Both off by default; on, each draws from its own stream (none of the others moves).
        self.vibration = VibrationParams.from_parameters(params)
        self.platform_noise = PlatformOdometryNoise.from_parameters(params)
        self.wind = Wind(scenario.wind_mean_m_s, scenario.wind_gust_std_m_s,
                         scenario.wind_time_constant_s, rngs['wind'])
        self.dynamics = HelicopterDynamics(self.vehicle, scenario.platform, self.wind)

        self.physics_rate_hz = int(params['physics_rate_hz'])
        self.rates_hz = {s: int(params[_RATE_PARAM[s]]) for s in STREAMS}
        self.tick_rate_hz = math.lcm(*self.rates_hz.values())
        if self.physics_rate_hz % self.tick_rate_hz:
            raise SimulationError(f'the output rates {self.rates_hz} need a physics rate that '
                                  f'is a multiple of {self.tick_rate_hz} Hz')
        self.steps_per_tick = self.physics_rate_hz // self.tick_rate_hz
        self.controller_every = self.physics_rate_hz // int(params['controller_rate_hz'])
        self.every = {s: self.tick_rate_hz // r for s, r in self.rates_hz.items()}
        self.tick_ns = 1_000_000_000 // self.tick_rate_hz
        self.n_ticks = max(1, math.ceil(scenario.duration_s * self.tick_rate_hz - 1e-9))
        self.epoch_ns = round(params['epoch_s'] * 1e9)
        self.step_ns = 1_000_000_000 // self.physics_rate_hz
        self.end_ns = self.n_ticks * self.tick_ns
        self.timing = {s: SensorTiming.from_parameters(params, s) for s in TIMED_SENSORS}
        #: The sensors sampled on their own schedule (the others sit on the tick grid).
        self.scheduled = tuple(s for s in TIMED_SENSORS if not self.timing[s].exact)

    # -- set-up ----------------------------------------------------------------------

    def _rngs(self) -> dict[str, np.random.Generator]:
        children = np.random.SeedSequence(self.seed).spawn(len(_RNG_ORDER))
        return {name: np.random.default_rng(c) for name, c in zip(_RNG_ORDER, children)}

    def _vibration_source(self, rngs: Mapping[str, np.random.Generator]
                          ) -> VibrationSource | None:
        # the band noise has a state: one source per run, drawing from its own stream
        if not self.vibration.enabled or self.ideal_sensors:
            return None
        return VibrationSource(self.vibration, self.rates_hz['imu'], rngs['vibration'])

    def _schedules(self) -> dict[str, Schedule]:
        # The timing child spawns one sequence per timed sensor, in a fixed order.
        # (a child depends on its index only, not on how many are spawned)
        timing = np.random.SeedSequence(self.seed).spawn(len(_RNG_ORDER))[
            _RNG_ORDER.index('timing')]
        seeds = dict(zip(TIMED_SENSORS, timing.spawn(len(TIMED_SENSORS))))
        return {s: Schedule(self.timing[s], 1_000_000_000 // self.rates_hz[s], self.end_ns,
                            seeds[s]) for s in self.scheduled}

    @property
    def duration_s(self) -> float:
        """Return the simulated time the ticks cover, s (``n_ticks / tick rate``)."""
        return self.n_ticks / self.tick_rate_hz

    def trim(self) -> Trim:
        """
        Return the trim at t=0 (:func:`~tethered_ukf.sim.trim.solve_trim`).

        At rest, the tether vertical at its initial length, at the initial yaw, balanced
        in the air velocity of t=0 (the mean wind plus the gust then): tilted into the
        wind, thrust and torques holding weight, tether and drag. Level in calm air.
        """
        return solve_trim(self.dynamics, self.scenario.tether_length_m,
                          self.scenario.initial_yaw_rad)

    def initial_state(self) -> list[float]:
        """
        Trimmed in the wind of t=0: the physics state of :meth:`trim`.

        In calm air (or without drag) the level hover: thrust ``m g + TC`` balances weight
        and tether, torques zero.

        Returns
        -------
        list
            The physics state.

        """
        return self.trim().state()

    def controller_trim_m_s2(self, trim: Trim) -> np.ndarray:
        """
        Return the acceleration the controller's integrator must hold for ``trim``, m/s².

        The controller asks for ``m (a + g n3)`` plus, with feed-forward, ``TC n3`` (the
        tether starts vertical); the trim's rotor force is ``m g n3 + TC n3 - D``. So
        ``a = -D / m``, plus ``TC n3 / m`` without feed-forward (world ENU).
        """
        v = self.vehicle
        accel = 0.0 - trim.drag_n / v.mass_kg      # not a unary minus: calm air gives +0.0
        if not self.controller_params.tether_feedforward:
            accel = accel + np.array([0.0, 0.0, v.tension_n / v.mass_kg])
        return accel

    def stream_count(self, stream: str) -> int:
        """Count the samples a stream takes over the whole run (dropped ones included)."""
        if stream in self.scheduled:
            period = 1_000_000_000 // self.rates_hz[stream]
            phase = round(self.timing[stream].phase_s * 1e9)
            return len(range(phase, self.end_ns, period))
        return len(range(0, self.n_ticks, self.every[stream]))

    # -- running ---------------------------------------------------------------------

    def _truth_feedback(self, t: float, x: list[float]) -> ControllerInput:
        anchor = np.array(self.scenario.platform.position(t))
        pos = np.array(x[0:3])
        quat = np.array(x[6:10])
        w, qx, qy, qz = quat
        h3 = np.array([2 * (qx * qz + w * qy), 2 * (qy * qz - w * qx),
                       1 - 2 * (qx * qx + qy * qy)])
        joint = pos - self.vehicle.com_above_joint_m * h3
        tether = joint - anchor
        length = np.linalg.norm(tether)
        direction = tether / length if length > 1e-9 else None
        origin = anchor if self.scenario.reference == 'tether_vertical' else np.zeros(3)
        return ControllerInput(pos - origin, np.array(x[3:6]), quat, np.array(x[10:13]),
                               direction)

    def batches(self, ticks_per_batch: int = 100,
                epoch_ns: int | None = None) -> Iterator[Batch]:
        """
        Run the scenario from the start, a batch of output ticks at a time.

        Each call starts afresh from the initial state and the seed, so two calls give
        the same data (``epoch_ns`` shifts the stamps, for a looping node).

        Parameters
        ----------
        ticks_per_batch
            Output ticks per batch (100 = 1 s at the default rates).
        epoch_ns
            Stamp of time 0; None: the configured epoch.

        Yields
        ------
        Batch
            Consecutive batches covering ``n_ticks`` ticks.

        """
        if ticks_per_batch < 1:
            raise ValueError('ticks_per_batch must be at least 1')
        epoch = self.epoch_ns if epoch_ns is None else int(epoch_ns)
        rngs: dict[str, Any] = dict(self._rngs())
        rngs['vibration_source'] = self._vibration_source(rngs)
        schedules = self._schedules()
        physical = [s for s in self.scheduled if s != 'platform']   # platform: analytic
        step_ns = self.step_ns
        dyn = self.dynamics
        controller = HoverController(self.controller_params, self.vehicle,
                                     self.controller_every / self.physics_rate_hz)
        feedback = self._feedback or self._truth_feedback
        x = self.initial_state()
        # start holding the trim: no integrator wind-up against the drag of t=0
        controller.preset(self.controller_trim_m_s2(self.trim()))
        if self.scenario.reference == 'tether_vertical':
            reference = feedback(0.0, x).position_m
        else:
            reference = np.array(x[0:3])
        cmd = dyn.saturate(x[THRUST], x[14:17])
        control = self.controller_params.enabled
        yaw_reference = self.scenario.yaw_reference
        rate = self.physics_rate_hz
        dt = 1.0 / rate
        sub, every_ctrl = self.steps_per_tick, self.controller_every
        step = 0
        for first in range(0, self.n_ticks, ticks_per_batch):
            n = min(ticks_per_batch, self.n_ticks - first)
            states = np.empty((n, STATE_SIZE))
            rates = np.empty((n, STATE_SIZE))
            commands = np.empty((n, 4))
            samples = {s: schedules[s].take_before((first + n) * self.tick_ns)
                       for s in self.scheduled}
            # Every off-grid instant a sensor needs the physics state at, in order.
            need = (np.unique(np.concatenate([samples[s].time_ns for s in physical]))
                    if physical else np.empty(0, np.int64)).tolist()
            at_state = np.empty((len(need), STATE_SIZE))
            at_rate = np.empty((len(need), STATE_SIZE))
            i_need = 0
            for j in range(n):
                for s in range(sub):
                    t = step / rate
                    if control and step % every_ctrl == 0:
                        fed = feedback(t, x)
                        wanted = (reference if fed.position_reference_m is None
                                  else fed.position_reference_m)
                        thrust, torque = controller.update(fed, wanted, yaw_reference(t))
                        cmd = dyn.saturate(thrust, torque)
                    x_next, derivative = dyn.step(t, x, cmd, dt)
                    if s == 0:
                        states[j] = x
                        rates[j] = derivative
                        commands[j] = cmd
                    step_end_ns = (step + 1) * step_ns
                    while i_need < len(need) and need[i_need] < step_end_ns:
                        tau = (need[i_need] - step * step_ns) * 1e-9
                        if tau == 0.0:
                            at_state[i_need], at_rate[i_need] = x, derivative
                        else:
                            # The truth at the instant: the same RK4 over the part-step.
                            x_tau, _ = dyn.step(t, x, cmd, tau)
                            at_state[i_need] = x_tau
                            at_rate[i_need] = dyn.derivative(t + tau, x_tau, cmd)
                        i_need += 1
                    x = x_next
                    step += 1
            yield self._batch(first, states, rates, commands, rngs, epoch,
                              samples, (np.array(need, dtype=np.int64), at_state, at_rate))

    def run(self, ticks_per_batch: int = 500) -> Batch:
        """Run the whole scenario and return it as one batch (tests, analysis)."""
        return concatenate(list(self.batches(ticks_per_batch)))

    def _batch(self, first: int, states: np.ndarray, rates: np.ndarray, commands: np.ndarray,
               rngs: Mapping[str, Any], epoch_ns: int,
               samples: Mapping[str, Samples],
               off_grid: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Batch:
        n = len(states)
        tick = np.arange(first, first + n, dtype=np.int64)
        time_s = tick / self.tick_rate_hz
        stamp_ns = epoch_ns + tick * self.tick_ns
        platform = self.scenario.platform.sample(time_s)
        quat, rates_body = states[:, QUAT], states[:, RATES]
        tether = tether_geometry(states[:, POS], states[:, VEL], quat, rates_body,
                                 platform.position_m, platform.velocity_m_s,
                                 self.vehicle.com_above_joint_m)
        rows = {s: np.flatnonzero(tick % self.every[s] == 0) for s in STREAMS}
        empty = np.empty((0, 0))
        readings = {s: Readings(rows[s], empty, stamp_ns[rows[s]], stamp_ns[rows[s]])
                    for s in ('truth', 'biases')}
        for stream in TIMED_SENSORS:
            if stream in samples:
                readings[stream] = self._scheduled_readings(stream, samples[stream], first,
                                                            rngs, epoch_ns, off_grid)
            else:
                r = rows[stream]
                at = _Instants(states[r], rates[r], _select(platform, r), _select(tether, r),
                               time_s[r])
                readings[stream] = Readings(r, self._read(stream, at, rngs), stamp_ns[r],
                                            stamp_ns[r])
        wind = self.wind.sample(time_s)
        return Batch(tick, time_s, stamp_ns, states, rates, commands, platform, tether, wind,
                     readings)

    def _scheduled_readings(self, stream: str, samples: Samples, first: int,
                            rngs: Mapping[str, Any], epoch_ns: int,
                            off_grid: tuple[np.ndarray, np.ndarray, np.ndarray]) -> Readings:
        t_ns = samples.time_ns
        platform = self.scenario.platform.sample(t_ns * 1e-9)
        if stream == 'platform':
            at = _Instants(None, None, platform, None, t_ns * 1e-9)
        else:
            need, at_state, at_rate = off_grid
            i = np.searchsorted(need, t_ns)
            state = at_state[i]
            tether = tether_geometry(state[:, POS], state[:, VEL], state[:, QUAT],
                                     state[:, RATES], platform.position_m,
                                     platform.velocity_m_s, self.vehicle.com_above_joint_m)
            at = _Instants(state, at_rate[i], platform, tether, t_ns * 1e-9)
        # Every sample draws its noise, dropped or not: drops change no other reading.
        values = self._read(stream, at, rngs)
        kept = samples.kept
        stamp = epoch_ns + t_ns[kept]
        return Readings(t_ns[kept] // self.tick_ns - first, values[kept], stamp,
                        stamp + samples.delay_ns[kept])

    def _read(self, stream: str, at: _Instants, rngs: Mapping[str, Any]) -> np.ndarray:
        g, e, p = self.geometry, self.errors, self.params
        if stream == 'platform':
            pl = at.platform
            quaternion, velocity = pl.quaternion, pl.velocity_m_s
            if self.platform_noise.enabled and not self.ideal_sensors:
                quaternion, velocity = self.platform_noise.apply(quaternion, velocity,
                                                                 rngs['platform'])
            return np.column_stack([pl.position_m, quaternion, velocity,
                                    pl.angular_velocity_rad_s])
        quat = at.state[:, QUAT]
        if stream == 'imu':
            rates_body = at.state[:, RATES]
            force = sensors.specific_force(quat, at.rate[:, VEL], rates_body,
                                           at.rate[:, RATES], g.imu_from_com_m,
                                           g.gravity_m_s2)
            gyro = sensors.gyroscope(rates_body, e, rngs['gyroscope'])
            accel = sensors.accelerometer(force, e, rngs['accelerometer'])
            source = rngs.get('vibration_source')
            if source is not None:
                # rotor vibration, in base_link axes like the other errors
                shake = source.sample(at.time_s)
                gyro, accel = gyro + shake[:, :3], accel + shake[:, 3:]
            return np.column_stack([sensors.to_sensor_axes(gyro, g.imu_rotation),
                                    sensors.to_sensor_axes(accel, g.imu_rotation)])
        if stream == 'encoders':
            return sensors.encoders(at.tether.q1_rad, at.tether.q2_rad, e, rngs['encoders'],
                                    p['sensors.encoder_bits'])
        if stream == 'magnetometer':
            return sensors.to_sensor_axes(
                sensors.magnetometer(quat, self.earth_field_T, e, rngs['magnetometer']),
                g.magnetometer_rotation)
        if stream == 'altimeter':
            true_range = sensors.altimeter_range(at.tether.joint_m, quat,
                                                 at.platform.position_m,
                                                 at.platform.quaternion,
                                                 g.altimeter_from_joint_m)
            return sensors.altimeter(true_range, e, rngs['altimeter'],
                                     p['sensors.altimeter_min_range_m'],
                                     p['sensors.altimeter_max_range_m'])
        raise AssertionError(f'no sensor {stream!r}')  # pragma: no cover


@dataclass(frozen=True)
class _Instants:
    """The truth at a sensor's sampling instants: physics state and derivative, etc."""

    state: np.ndarray | None
    rate: np.ndarray | None
    platform: PlatformState
    tether: TetherGeometry | None
    time_s: np.ndarray | None = None


def _select(arrays: Any, rows: np.ndarray) -> Any:
    """Select rows of a dataclass of arrays (:class:`PlatformState`, :class:`TetherGeometry`)."""
    cls = type(arrays)
    return cls(*(getattr(arrays, f)[rows] for f in cls.__dataclass_fields__))


def concatenate(batches: list[Batch]) -> Batch:
    """
    Join consecutive batches into one.

    Parameters
    ----------
    batches
        Batches in order.

    Returns
    -------
    Batch
        One batch; readings' rows are re-indexed.

    """
    if len(batches) == 1:
        return batches[0]
    offsets = np.cumsum([0] + [len(b.tick) for b in batches[:-1]])

    def cat(get: Callable[[Any], np.ndarray]) -> np.ndarray:
        return np.concatenate([get(b) for b in batches])

    def dataclass_cat(items: list[Any]) -> Any:
        cls = type(items[0])
        return cls(*(np.concatenate([getattr(i, f) for i in items])
                     for f in cls.__dataclass_fields__))

    readings = {}
    for s in batches[0].readings:
        rows = np.concatenate([b.readings[s].rows + o for b, o in zip(batches, offsets)])
        values = [b.readings[s].values for b in batches]
        readings[s] = Readings(rows, np.concatenate(values) if values[0].size else values[0],
                               cat(lambda b: b.readings[s].stamp_ns),
                               cat(lambda b: b.readings[s].delivery_ns))
    return Batch(cat(lambda b: b.tick), cat(lambda b: b.time_s), cat(lambda b: b.stamp_ns),
                 cat(lambda b: b.state), cat(lambda b: b.state_rate),
                 cat(lambda b: b.command), dataclass_cat([b.platform for b in batches]),
                 dataclass_cat([b.tether for b in batches]), cat(lambda b: b.wind_m_s),
                 readings)
