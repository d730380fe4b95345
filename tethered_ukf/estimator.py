"""
The estimator: sensor samples in, SR-UKF steps on a delayed fusion horizon, estimates out.

This is the one object that the live node (``estimator_node``) and the offline replay
(``tethered-ukf replay``) both drive, through :mod:`tethered_ukf.scheduling`, so the two
give the same estimates. It imports no rclpy.

Timing (the project's timing contract, README "Timing"). Samples are pushed with
:meth:`Estimator.add` as they arrive, in any order within the fusion lag;
:meth:`Estimator.tick` runs after each IMU sample. The filter runs on the fusion horizon
(:mod:`tethered_ukf.horizon`), ``timing.fusion_lag_s`` behind the newest IMU sample: one
SR-UKF time update per IMU interval, over the real stamp difference (never a nominal
0.01 s), and the aiding samples stamped inside the interval fused at their own stamps
(:mod:`tethered_ukf.fusion`, exact to first order; a sensor never waits for another, and
a missing sensor blocks none). Each tick then publishes the horizon's estimate carried
forward to the newest IMU sample by the output predictor (:mod:`tethered_ukf.outputs`),
stamped with that sample: the latency of the IMU, the data of every sensor.

Platform motion (paper §V): ``known`` feeds the platform velocity vS (eq. 46) and
attitude qS (eq. 50) of the latest platform odometry stamped no later than the interval;
``unknown`` uses zeros and the identity; ``auto`` is known while that odometry is no older
than ``platform_timeout_s`` and unknown otherwise, and reports each switch as an event.
While the motion is unknown the filter's velocity is in effect relative to an anchor it
believes still, so the anchor's acceleration is an unmodelled input to it: the velocity
process noise then also carries ``noise.platform_accel_density_m_s2_rthz`` (added in
quadrature to the accelerometer's). This departs from the paper, which only zeroes vS;
with it at 0 the filter is the paper's, and the platform moves of experiment 1 are then
explained by tilting the attitude estimate: on the current code it diverges (seed 1, no
gates: roll RMS 8.9 deg, q3 5.1 m; README "Results").

Unit quaternion. The model propagates each sigma point's quaternion by a rotation of the
4-vector and reads only its direction (see :mod:`tethered_ukf.model`). After every step
the mean quaternion is renormalised; the covariance is left as it is. Its component
along the quaternion itself (the norm direction) is unobservable and undriven, so it
keeps the variance it started with and no correlation with the rest of the state: an
inert regulariser that keeps ``S`` non-singular without biasing any estimate. Projecting
it out instead would make ``S`` singular. ``test_estimator`` checks with NEES that this
keeps the filter consistent.

Initialisation: at the horizon, from the first measurements, with the covariance of the
initialisation map; after a backward jump of the stamps, from the pre-jump state when the
first samples confirm it (:mod:`tethered_ukf.initialisation`).

Robustness: a sample that is non-finite, outside the sensor's range, a duplicate, late
(older than the horizon), stamped implausibly far ahead of the IMU, or an IMU sample out
of order, is rejected and counted per reason (:attr:`Estimator.rejected`), never raised
to the caller. A filter failure (lost positive definiteness, non-finite state) or a
confirmed jump of the IMU stamps (an outage longer than ``max_imu_gap_s``, a bag loop, a
restarted simulator) reinitialises the filter; each reset is counted and reported as an
event, so the estimate is never lost silently.

The estimator runs the steps; their parts live in modules of their own:
:mod:`tethered_ukf.settings` (:class:`EstimatorSettings`, :class:`FaultSettings`,
re-exported here), :mod:`tethered_ukf.validation` (the raw-sample checks),
:mod:`tethered_ukf.plausibility` (held IMU samples, stuck sensors),
:mod:`tethered_ukf.noise` (each step's ``Sv`` and ``Sn``), :mod:`tethered_ukf.gating`
(innovation gates, lock-out resets, bias limits), :mod:`tethered_ukf.initialisation`,
:mod:`tethered_ukf.horizon`, :mod:`tethered_ukf.fusion`, :mod:`tethered_ukf.integrity`
and :mod:`tethered_ukf.outputs` (README "Timing", "Faults", "The filter").
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
import math
import time
from typing import Any

import numpy as np

from . import fusion
from . import gating
from . import initialisation as init
from . import model
from . import noise
from . import quaternion as quat
from . import srukf_kernel
from . import validation
from .fusion import MEASUREMENT_ROWS
from .gating import InnovationGates
from .horizon import FusionHorizon, Interval, TimeJump
from .integrity import IntegrityMonitor
from .noise_estimation import NoiseEstimates
from .outputs import describe, Estimate, OutputPredictor
from .plausibility import ImuPlausibility, MotionLevel, StandIn, stuck_value, StuckSensor
from .samples import (AltimeterSample, EncoderSample, ImuSample, MagnetometerSample,
                      PlatformSample, Sample)
from .settings import AIDING, EstimatorSettings, FaultSettings
from .srukf import SquareRootUKF
from .start_window import StartWindow
from .vibration_monitor import VibrationMonitor

# EstimatorSettings and FaultSettings (tethered_ukf.settings) are re-exported: the callers'
# and the docs' name for them.
__all__ = ['Estimate', 'Estimator', 'EstimatorSettings', 'Event', 'FaultSettings',
           'MEASUREMENT_ROWS']


@dataclass(frozen=True)
class Event:
    """Something a user should hear about: a reset, a mode switch (level: info/warn/error)."""

    stamp_s: float
    level: str
    message: str


#: A start whose accelerometer scatters more than this variance ratio to its configured
#: noise (3x its std; calm samples stay below about 1.5) is reported (initialisation notes).
START_SCATTER_WARN = 9.0
#: The platform velocity and attitude while the motion is unknown. Never written, but left
#: writable: the compiled step (tethered_ukf.srukf_kernel) is typed for writable arrays and
#: declines read-only ones to the numpy path.
_NO_PLATFORM_VELOCITY = np.zeros(3)
_NO_PLATFORM_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


class Estimator:
    """
    Multi-rate SR-UKF estimator of the tethered helicopter (paper §IV, eq. 53).

    Parameters
    ----------
    settings
        The configuration; :meth:`EstimatorSettings.load` reads it from a file.

    Attributes
    ----------
    accepted, rejected
        Counters of samples: ``accepted[sensor]`` and ``rejected[(sensor, reason)]``.
    counts
        Other counters: ``steps``, ``split_steps``, ``time_updates_only``,
        ``ticks_without_imu``, ``resets``, ``time_jumps``, ...

    """

    SENSORS = ('imu', 'encoders', 'magnetometer', 'altimeter', 'platform')

    def __init__(self, settings: EstimatorSettings, kernel_wait_s: float | None = None) -> None:
        self.settings = settings
        self._model = model.TetheredHelicopterModel(settings.model)
        # The compiled step (ukf.kernel, tethered_ukf.srukf_kernel), loading in the
        # background. Offline (kernel_wait_s None) it is awaited, so a run takes one path
        # from its first estimate; the node waits at most kernel_wait_s and otherwise
        # starts on numpy and switches when it is ready (equal estimates to rounding).
        self.kernel = srukf_kernel.kernel_for(settings.kernel)
        if self.kernel is not None:
            self.kernel.wait(kernel_wait_s)
        self.accepted: Counter[str] = Counter()
        self.rejected: Counter[tuple[str, str]] = Counter()
        self.counts: Counter[str] = Counter()
        self._events: deque[Event] = deque(maxlen=100)
        self._latest: dict[str, Any] = dict.fromkeys(self.SENSORS)
        self._last_estimate: Estimate | None = None
        self._platform_known: bool | None = None
        self._platform_sample: PlatformSample | None = None
        # The latest released sample of each aiding sensor: what (re)initialises the filter.
        self._recent: dict[str, Sample] = {}
        self._last_output_imu: ImuSample | None = None
        self.horizon = FusionHorizon(settings.fusion_lag_s, settings.stamp_offsets_s,
                                     settings.max_imu_gap_s, settings.max_stamp_lead_s)
        self._output = OutputPredictor(self._propagate_mean, self._follow_compiled,
                                       self._kernel_ready)
        f = settings.faults
        self.integrity = IntegrityMonitor(f.window_s, f.nis_warn, f.nis_error,
                                          _stale_s(settings))
        self._gates = InnovationGates(self.integrity, self.rejected)
        # Across resets: the vibration is the airframe's, not the filter's.
        self._imu_monitors(settings)
        # its noise and motion level: _imu_noise_to_monitors, below
        self._imu_check = ImuPlausibility(
            f.max_angular_accel_rad_s2, f.max_accel_step_m_s2, f.implausible_confirm,
            StandIn(0.0, 0.0, None, f.held_angular_accel_rad_s2, f.held_jerk_m_s3))
        # Across resets (a stuck sensor must not initialise the filter), not time jumps.
        self._stuck = {sensor: StuckSensor(f.stuck_s[sensor]) for sensor in AIDING}
        # The noise the filter runs on (noise.adaptive: measured from the streams, kept
        # across resets: it is the sensors', not the filter's).
        self._noise_estimates = (NoiseEstimates.from_settings(settings)
                                 if settings.adaptive_noise else None)
        self._noise = settings
        self._imu_noise_to_monitors()
        self.reset('start')

    # -- configuration ------------------------------------------------------------------
    def set_noise(self, settings: EstimatorSettings) -> None:
        """
        Adopt the run-time changeable settings of ``settings`` (a node's parameter change).

        The state is kept. The noise, the gates, their reset times and the bias limits are
        read at each step; the IMU plausibility bounds, the integrity thresholds, the stale
        times and the stuck-sensor times are handed to the monitors that hold them; the
        motion level and the vibration monitor, which measure the IMU against its noise,
        start again when that noise changed. Read-only parameters (``config.py``: the
        horizon's lag and gap, the integrity window, the model, ...) never change here.
        """
        old, self.settings = self.settings, settings
        f = settings.faults
        check = self._imu_check
        check.max_angular_accel_rad_s2 = float(f.max_angular_accel_rad_s2)
        check.max_accel_step_m_s2 = float(f.max_accel_step_m_s2)
        check.confirm = int(f.implausible_confirm)
        stand_in = check.stand_in
        stand_in.angular_accel_floor_rad_s2 = float(f.held_angular_accel_rad_s2)
        stand_in.jerk_floor_m_s3 = float(f.held_jerk_m_s3)
        self.integrity.nis_warn, self.integrity.nis_error = float(f.nis_warn), float(f.nis_error)
        self.integrity.stale_s = _stale_s(settings)
        for sensor, stuck in self._stuck.items():
            stuck.stuck_s = float(f.stuck_s[sensor])
        if (_imu_noise(settings), f.vibration_warn_ratio) != (_imu_noise(old),
                                                              old.faults.vibration_warn_ratio):
            self._imu_monitors(settings)
        self._noise = settings
        if self._noise_estimates is not None:
            self._noise_estimates.retune(settings)
            self._noise = self._noise_estimates.settings_for(settings)
        self._imu_noise_to_monitors()
        if self._ukf is not None:
            self._ukf.Sv = noise.process_noise(self._noise, self._sv_known)
            self._ukf.Sn = noise.measurement_noise(self._noise)

    @property
    def noise_settings(self) -> EstimatorSettings:
        """Return the settings whose ``noise`` the filter runs on (measured: noise.adaptive)."""
        return self._noise

    def measured_noise(self) -> dict[str, list[float] | None] | None:
        """Return the noise measured from the streams (noise.adaptive), or None when off."""
        estimates = self._noise_estimates
        return None if estimates is None else estimates.report()

    def _imu_monitors(self, settings: EstimatorSettings) -> None:
        """Make the motion level and the vibration monitor for the IMU noise of ``settings``."""
        gyro_std, accel_std = _imu_noise(settings)
        self.motion = MotionLevel(gyro_std, accel_std)
        self.vibration = VibrationMonitor(accel_std, gyro_std, settings.rate_hz,
                                          settings.faults.window_s,
                                          settings.faults.vibration_warn_ratio)

    def _imu_noise_to_monitors(self) -> None:
        """
        Give the stand-in of held samples and the motion level the IMU noise the filter runs on.

        Per axis, measured where noise.adaptive is on: the stand-in's window and error and
        the motion level's noise share are the sensor's own. The vibration monitor keeps
        the configured noise: it reports the IMU's scatter against the settings. The
        stand-in reads the motion level (a new one when the configured noise changed).
        """
        gyro, accel = _imu_noise_per_axis(self._noise)
        stand_in = self._imu_check.stand_in
        stand_in.gyro_std_rad_s, stand_in.accel_std_m_s2 = gyro, accel
        stand_in.motion = self.motion
        self.motion.set_noise(gyro, accel)

    def _use_process_noise(self, platform_known: bool) -> None:
        """Switch Sv when the platform motion becomes known or unknown."""
        if platform_known != self._sv_known:
            self._ukf.Sv = noise.process_noise(self._noise, platform_known)
            self._sv_known = platform_known

    def reset(self, reason: str = 'requested') -> None:
        """Drop the filter; it reinitialises from the next measurements at the horizon."""
        self._ukf: SquareRootUKF | None = None
        self._sv_known = True
        self._filter_imu: ImuSample | None = None
        self._initialised_s: float | None = None
        self._window = StartWindow(self.settings.start_window_samples)
        self._output.clear()
        self._last_estimate = None
        self._gates.clear()
        self._carried_biases: tuple[np.ndarray, np.ndarray] | None = None
        self._given_state: tuple[np.ndarray, np.ndarray] | None = None
        self._warm: init.WarmStart | None = None
        self._warm_refused: str | None = None
        self.integrity.clear()
        if reason != 'start':
            self.counts['resets'] += 1
            stamp = self._latest['imu'].stamp_s if self._latest['imu'] is not None else 0.0
            self._event(stamp, 'warn', f'filter reset ({reason}); reinitialising from the '
                                       'next measurements')

    @property
    def initialised(self) -> bool:
        """Whether the filter is running (False until the first measurements arrived)."""
        return self._ukf is not None

    @property
    def last_estimate(self) -> Estimate | None:
        """Return the latest estimate, or None before the first one (or after a reset)."""
        return self._last_estimate

    def pop_events(self) -> list[Event]:
        """Return and forget the events since the last call (resets, mode switches)."""
        events = list(self._events)
        self._events.clear()
        return events

    def latest_stamp(self, sensor: str) -> float | None:
        """Stamp of the latest accepted sample of ``sensor``, or None."""
        sample = self._latest[sensor]
        return None if sample is None else sample.stamp_s

    def _event(self, stamp_s: float, level: str, message: str) -> None:
        self._events.append(Event(stamp_s, level, message))

    def set_state(self, tether: Any, quaternion_wxyz: Any) -> None:
        """
        Reinitialise from a given tether state and attitude (robot_localization's set_pose).

        The filter resets and initialises at the next IMU sample at the horizon from these
        instead of the encoders, magnetometer and altimeter (which it then fuses as usual),
        with the ``initial.*`` standard deviations; the bias estimates, if the filter
        ran, are carried over. Another reset before that drops the given state.

        Parameters
        ----------
        tether
            ``[q1, q2]`` rad and ``q3`` m.
        quaternion_wxyz
            Attitude, body to ENU, scalar first (normalised here).

        Raises
        ------
        ValueError
            A non-finite value, ``|q1|`` or ``|q2|`` of 90 deg or more, ``q3 <= 0``, or a
            zero quaternion, with the reason.

        """
        p = np.asarray(tether, dtype=float)
        q = np.asarray(quaternion_wxyz, dtype=float)
        if p.shape != (3,) or q.shape != (4,):
            raise ValueError('the state is q1, q2, q3 and a quaternion w, x, y, z')
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
            raise ValueError('the state is not finite')
        if max(abs(p[0]), abs(p[1])) >= math.pi / 2 or p[2] <= 0.0:
            raise ValueError('q1 and q2 must be within +-90 deg and q3 above 0 m')
        if float(np.linalg.norm(q)) < 1e-9:
            raise ValueError('the quaternion is zero')
        carried = self._bias_estimate()
        stamp = self._latest['imu'].stamp_s if self._latest['imu'] is not None else 0.0
        self.reset('state set')
        self._carried_biases = carried
        self._given_state = (p, quat.normalise(q))
        self._event(stamp, 'info', f'state set: q1 {math.degrees(p[0]):.2f} deg, q2 '
                                   f'{math.degrees(p[1]):.2f} deg, q3 {p[2]:.2f} m; '
                                   'initialising from it at the next IMU sample')

    def note(self, stamp_s: float, level: str, message: str) -> None:
        """Add an event of the caller's (``info``, ``warn``, ``error``): a finding outside."""
        self._event(stamp_s, level, message)

    def reject(self, sensor: str, reason: str) -> None:
        """Count a rejected sample of ``sensor`` (callers that cannot convert a message)."""
        self.rejected[(sensor, reason)] += 1

    # -- input ----------------------------------------------------------------------------
    def add(self, sample: Sample) -> bool:
        """
        Accept a sensor sample into the horizon's buffers, or reject and count it.

        Never raises on bad data: a non-finite value, a stamp that is duplicate, late or
        implausible, or a value outside the sensor's plausible range is counted in
        :attr:`rejected`. Returns whether the sample was accepted.
        """
        if isinstance(sample, ImuSample):
            sensor, reason = 'imu', validation.check_imu(sample)
        elif isinstance(sample, EncoderSample):
            sensor, reason = 'encoders', validation.check_encoders(sample)
        elif isinstance(sample, MagnetometerSample):
            sensor, reason = 'magnetometer', validation.check_field(sample)
        elif isinstance(sample, AltimeterSample):
            sensor, reason = 'altimeter', validation.check_range(sample)
        elif isinstance(sample, PlatformSample):
            sensor, reason = 'platform', validation.check_platform(sample)
            if reason is None:
                q = np.array(sample.quat, dtype=float)
                _normalise_attitude(q, slice(0, 4))
                sample = PlatformSample(sample.stamp_s,
                                        np.asarray(sample.velocity_enu_m_s, dtype=float), q)
        else:
            raise TypeError(f'not a sensor sample: {type(sample).__name__}')
        if sensor in self.settings.switched_off:
            self.counts[f'{sensor}_switched_off'] += 1
            return False
        if reason is None and not math.isfinite(sample.stamp_s):
            reason = 'non-finite stamp'
        plausible = None
        stand_in = False
        if sensor == 'imu' and reason == 'non-finite' and math.isfinite(sample.stamp_s):
            held = self._imu_check.hold(sample, self.settings.max_imu_gap_s)
            if held is not None:
                # its values rejected, the last plausible ones stand in at its stamp
                sample, reason, plausible, stand_in = held, None, False, True
        if reason is None:
            if sensor == 'imu':
                # A held sample is not judged again, nor is one the horizon refuses or
                # takes as a jump's candidate (judged against the stream, a late sample
                # read as thousands of rad/s^2 and was held, a +1000 s glitch became the
                # reference the next samples were held against; a confirmed jump resets
                # the check).
                if plausible is None and self.horizon.continues_imu(sample.stamp_s):
                    sample, plausible = self._imu_check.check(sample)
                    if not plausible:
                        self.counts['imu_samples_held'] += 1
                        self.integrity.hold('implausible IMU sample held', sample.stamp_s)
                result = self.horizon.push_imu(sample)
                if isinstance(result, TimeJump):
                    self._time_jump(result)
                    result = None
                reason = result
            else:
                reason = self.horizon.push(sensor, sample)
        if reason is not None:
            self.rejected[(sensor, reason)] += 1
            return False
        self._latest[sensor] = sample
        if stand_in:
            # one message, one count: its values rejected, a stand-in in the stream
            self.rejected[(sensor, 'non-finite (held)')] += 1
            self.counts['imu_samples_held'] += 1
            self.integrity.hold('non-finite IMU samples held', sample.stamp_s)
            return True
        self.accepted[sensor] += 1
        if plausible:
            self.vibration.add(sample)
            self.motion.add(sample)
        return True

    def _time_jump(self, jump: TimeJump) -> None:
        self.counts['time_jumps'] += 1
        direction = 'forward' if jump.jump_s > 0 else 'back'
        newest = self._latest['imu']
        self._latest = dict.fromkeys(self.SENSORS)
        self._latest['imu'] = jump.samples[-1]
        self._recent = {}
        self._platform_sample = None
        self._imu_check.reset()
        for check in self._stuck.values():
            check.reset()
        self._last_output_imu = None
        # An outage or a new time base says nothing against the sensor biases: carry them
        # (and their covariance) into the next initialisation, whose tilt and yaw they
        # correct, instead of learning them again (0.7 deg of yaw for 28 s and more).
        carried = self._bias_estimate()
        ukf, old = self._ukf, self._filter_imu
        self.reset(f'IMU stamps jumped {direction} by {abs(jump.jump_s):.3f} s')
        self._carried_biases = carried
        s = self.settings
        needed = [x for x in AIDING if x not in s.switched_off]
        if ukf is not None and newest is not None and jump.jump_s < 0.0:
            # The clock went back, the vehicle perhaps not: the pre-jump filter is a
            # candidate prior over the real gap (the lag not yet fused plus one IMU period
            # when the stream went on, at most the largest gap that is not a jump).
            gap = min(newest.stamp_s - old.stamp_s + 1.0 / s.rate_hz, s.max_imu_gap_s)
            self._warm = init.WarmStart(ukf, gap, self._model, s.faults.nis_gate, needed)

    # -- platform motion ------------------------------------------------------------------
    def _platform(self, stamp_s: float) -> tuple[np.ndarray, np.ndarray, bool]:
        mode = self.settings.platform_motion
        sample = self._platform_sample
        known = sample is not None and (
            mode == 'known'
            or (mode == 'auto' and stamp_s - sample.stamp_s <= self.settings.platform_timeout_s))
        if mode == 'auto' and known != self._platform_known:
            if self._platform_known is not None or known:
                self._event(stamp_s, 'info', 'platform motion is now '
                            + ('known (platform odometry arriving)' if known else
                               'unknown (no recent platform odometry)'))
        if mode == 'known' and sample is None:
            self.counts['known_mode_without_platform'] += 1
        self._platform_known = known
        return self._platform_inputs(known)

    def _platform_inputs(self, known: bool) -> tuple[np.ndarray, np.ndarray, bool]:
        """Return vS, qS of the latest platform sample when known, else zeros, identity."""
        if known and self._platform_sample is not None:
            return self._platform_sample.velocity_enu_m_s, self._platform_sample.quat, True
        # constants (never written): the models only read them, and the measurement inputs built
        # on the same quaternion object are reused (fusion.measurement_parts)
        return _NO_PLATFORM_VELOCITY, _NO_PLATFORM_QUAT, False

    # -- the filter -----------------------------------------------------------------------
    def tick(self) -> Estimate | None:
        """
        Advance the horizon and return the estimate at the newest IMU sample, or None.

        Runs every IMU interval the horizon has reached (initialising the filter from
        the first measurements there), then carries the horizon's estimate forward to the
        newest IMU sample. Returns None when no IMU sample arrived since the last tick or
        the filter is not initialised yet.
        """
        newest = self.horizon.newest_imu
        if newest is None or newest is self._last_output_imu:
            self.counts['ticks_without_imu'] += 1
            return None
        started = time.perf_counter()
        self._last_output_imu = newest
        fused: dict[str, float] = {}
        innovation = None
        for interval in self.horizon.due():
            result = self._run_interval(interval)
            if result is not None:
                nis, innovation = result
                fused.update(nis)
        if self._ukf is None:
            return None
        ukf = self._ukf
        initialising = newest.stamp_s - self._initialised_s < self.settings.initialising_s
        health = self.integrity.health(self._filter_imu.stamp_s, initialising,
                                       self.vibration.reason())
        x_out = self._output.follow(ukf.x, self._filter_imu, self.horizon.pending_imu())
        s = self.settings
        gyro_rms = self._noise.gyro_noise_rms_rad_s
        if newest.held:
            gyro_rms = self._held_rate_rms(newest, gyro_rms)
        estimate = describe(
            x_out, ukf.x, ukf.S, newest, s.model.com_above_joint_m, gyro_rms,
            platform_known=bool(self._platform_known), sensors=tuple(fused),
            innovation=innovation, nis=fused, step_time_s=time.perf_counter() - started,
            fusion_stamp_s=self._filter_imu.stamp_s, initialising=initialising,
            health=health.level, health_reasons=health.reasons, kernel=self.kernel)
        self._last_estimate = estimate
        return estimate

    def _held_rate_rms(self, imu: ImuSample, measured_rms_rad_s: float) -> float:
        """
        Return the noise (rad/s) of a held sample's rate as published: not a measurement.

        The stand-in's own error (``held_gyro_error_rad_s``), the configured unseen change
        (``imu.held_gyro_std_rad_s``) and the vehicle's angular acceleration (at least
        ``imu.held_angular_accel_rad_s2``) over the hold, as the filter integrates it
        (:func:`tethered_ukf.noise.held_process_noise`). With the measured gyro's noise
        alone, 0.5 s of NaN samples in gusts (config/hard_gusts.yaml) published a rate
        0.15 rad/s off with 0.0009 rad/s of sigma.
        """
        f = self.settings.faults
        since = imu.held_since_s
        held_s = 0.0 if since is None else max(imu.stamp_s - since, 0.0)
        angular = max(f.held_angular_accel_rad_s2, self.motion.angular_accel_rad_s2)
        own = imu.held_gyro_error_rad_s
        return math.hypot(measured_rms_rad_s, f.held_gyro_std_rad_s, angular * held_s,
                          0.0 if own is None else float(np.max(own)))

    def _kernel_ready(self) -> bool:
        return self.kernel is not None and self.kernel.ready

    def _follow_compiled(self, rows: np.ndarray, n: int, old: int, shift: np.ndarray,
                         turn: tuple[float, ...], x_horizon: np.ndarray, rebuild: bool,
                         steps: list) -> tuple | None:
        """Run the output predictor's follow compiled (Kernel.follow); None: numpy runs."""
        # called only when _kernel_ready says the kernel is loaded
        v_platform, _, _ = self._platform_inputs(bool(self._platform_known))
        return self.kernel.follow(self._model.params, rows, n, old, shift, turn, x_horizon,
                                  rebuild, steps, v_platform)

    def _propagate_mean(self, x: np.ndarray, previous: ImuSample, imu: ImuSample) -> np.ndarray:
        """One noise-free process step of the mean (the output predictor's)."""
        # the platform motion of the horizon's last step, without the mode bookkeeping
        v_platform, q_platform, _ = self._platform_inputs(bool(self._platform_known))
        if self.kernel is not None:
            # compiled (outputs_numba.propagate_mean: f_mean and the renormalisation below,
            # to rounding); None while it is not loaded or when it declines
            out = self.kernel.propagate_mean(self._model.params, x, imu.accel_m_s2,
                                             imu.gyro_rad_s, previous.gyro_rad_s, v_platform,
                                             imu.stamp_s - previous.stamp_s)
            if out is not None:
                return out
        # the samples were validated on arrival: no second validation on the hot path
        u = model.ProcessInput.trusted(accel_m_s2=imu.accel_m_s2, gyro_rad_s=imu.gyro_rad_s,
                                       gyro_prev_rad_s=previous.gyro_rad_s,
                                       dt_s=imu.stamp_s - previous.stamp_s,
                                       platform_velocity_enu_m_s=v_platform,
                                       platform_quat=q_platform)
        out = self._model.f_mean(x, u)
        _normalise_attitude(out)
        return out

    def _run_interval(self, interval: Interval) -> tuple[dict[str, float], Any] | None:
        """Run one IMU interval; return its NIS per fused sensor and innovation, if any."""
        aiding = []
        for sensor, sample in interval.measurements:
            if sensor == 'platform':
                self._platform_sample = sample
            elif not self._is_stuck(sensor, sample):
                aiding.append((sensor, sample))
        imu = interval.imu
        for sensor, sample in aiding:
            self._recent[sensor] = sample
        if self._ukf is None:
            self._initialise(imu, aiding)
            return None
        result = self._step(imu, aiding)
        if self._ukf is not None:
            self.counts['steps'] += 1
        return result

    def _step(self, imu: ImuSample, aiding: list[tuple[str, Sample]]
              ) -> tuple[dict[str, float], Any] | None:
        """Step the filter from its last IMU sample to ``imu``, fusing ``aiding``."""
        previous = self._filter_imu
        dt = imu.stamp_s - previous.stamp_s
        v_platform, q_platform, known = self._platform(imu.stamp_s)
        self._use_process_noise(known)
        angular_accel = (np.asarray(imu.gyro_rad_s) - np.asarray(previous.gyro_rad_s)) / dt
        nis: dict[str, float] = {}
        innovation = None
        start = previous.stamp_s
        steps = fusion.batches(start, imu.stamp_s, aiding)
        if len(steps) > 1:
            self.counts['split_steps'] += len(steps) - 1
        ukf, s, n = self._ukf, self.settings, self._noise
        own_sv = None if imu.held else noise.message_process_noise(n, imu, known)
        if imu.held:
            since, motion = imu.held_since_s, self.motion
            ukf.Sv = noise.held_process_noise(
                n, self._sv_known, dt, 0.0 if since is None else imu.stamp_s - since,
                motion.angular_accel_rad_s2, motion.jerk_m_s3, imu.held_gyro_error_rad_s,
                imu.held_accel_error_m_s2)
        elif own_sv is not None:
            ukf.Sv = own_sv
        try:
            for batch in steps:
                if batch.end_s - start < fusion.MIN_STEP_S:
                    for sensor, _ in batch.samples:
                        self.rejected[(sensor, 'superseded (same instant)')] += 1
                    continue
                own_sn = noise.message_measurement_noise(n, batch)
                if own_sn is not None:
                    ukf.Sn = own_sn
                process = model.ProcessInput.trusted(
                    accel_m_s2=imu.accel_m_s2, gyro_rad_s=imu.gyro_rad_s,
                    gyro_prev_rad_s=previous.gyro_rad_s, dt_s=batch.end_s - start,
                    platform_velocity_enu_m_s=v_platform, platform_quat=q_platform,
                    angular_accel_rad_s2=angular_accel)
                parts = fusion.measurement_parts(batch, start, q_platform)
                if self._gates.step(ukf, self._model, process, parts, batch,
                                    s.faults.nis_gate, nis):
                    innovation = ukf.innovation.copy()
                else:
                    self.counts['time_updates_only'] += 1
                if own_sn is not None:
                    ukf.Sn = noise.measurement_noise(n)
                x = ukf.x.copy()
                _normalise_attitude(x)
                if gating.limit_biases(x, s.faults.bias_limits):
                    self.counts['bias_limited'] += 1
                    self.integrity.hold('a bias estimate is at its limit', imu.stamp_s)
                ukf.x = x
                if not finite_state(x, ukf.S):
                    raise ValueError('non-finite state')
                start = batch.end_s
        except (np.linalg.LinAlgError, ValueError) as exc:
            self.counts['filter_failures'] += 1
            self.reset(f'filter failure: {exc}')
            return None
        if imu.held or own_sv is not None:
            ukf.Sv = noise.process_noise(n, self._sv_known)
        self._filter_imu = imu
        estimates = self._noise_estimates
        if estimates is not None and estimates.take(imu, aiding):
            # a gate rejection: the innovations hold more than the sensor's own noise
            distrusted = [x for x in AIDING if self.integrity.gated(x) and estimates.distrust(x)]
            self._take_measured_noise(imu.stamp_s, distrusted, 'rejected by its innovation gate')
            for sensor, ratio in estimates.louder_than(s.faults.vibration_warn_ratio):
                self.integrity.hold(f'{sensor} noise measured {ratio:.1f}x its noise.* setting '
                                    '(the filter takes the measured noise)', imu.stamp_s)
        for sensor in self._gates.locked_out(imu.stamp_s, s.faults.reset_after_s):
            self._reset_observed(sensor, imu)
        return nis, innovation

    def _reset_observed(self, sensor: str, imu: ImuSample) -> None:
        """Reset the states ``sensor`` observes to its gated-out sample (gating.reset_observed)."""
        sample = self._gates.release(sensor)
        _, q_platform, _ = self._platform_inputs(bool(self._platform_known))
        if not gating.reset_observed(self._ukf, sensor, sample, imu.accel_m_s2, q_platform,
                                     self.settings):
            return
        self.counts[f'{sensor}_resets'] += 1
        message = f'{sensor} gated out for too long: the states it observes reset to it'
        estimates = self._noise_estimates
        if estimates is not None and estimates.distrust(sensor):
            self._take_measured_noise(imu.stamp_s, [sensor], 'gated out')
        self.integrity.hold(message, imu.stamp_s)
        self._event(imu.stamp_s, 'warn', message)

    def _take_measured_noise(self, stamp_s: float, distrusted: list[str], why: str) -> None:
        """
        Run the filter on the noise measured at the last update (noise.adaptive).

        ``distrusted``: the aiding sensors just made raise-only (NoiseEstimates.distrust),
        each reported with ``why``.
        """
        self._noise = self._noise_estimates.settings_for(self.settings)
        self._ukf.Sv = noise.process_noise(self._noise, self._sv_known)
        self._ukf.Sn = noise.measurement_noise(self._noise)
        self._imu_noise_to_monitors()
        for sensor in distrusted:
            self.counts['noise_distrusted'] += 1
            self._event(stamp_s, 'warn', f'{sensor} {why}: its measured noise, below its '
                        'noise.* setting, no longer lowers it (the setting covers model errors '
                        'the sensor does not show)')

    def _is_stuck(self, sensor: str, sample: Sample) -> bool:
        """
        Judge a released sample in stamp order: True to refuse it (:class:`StuckSensor`).

        A noisy sensor's repeated reading is refused and counted; a stuck one reported too.
        """
        check = self._stuck[sensor]
        if check.judge(sample.stamp_s, stuck_value(sensor, sample)) is None:
            if check.repeated:      # the old reading again: no new measurement
                self.rejected[(sensor, 'repeated')] += 1
                return True
            return False
        self.rejected[(sensor, 'stuck')] += 1
        self.integrity.hold(f'{sensor} stuck: the same value for {check.stuck_s:g} s or more, '
                            'refused until it changes', sample.stamp_s)
        return True

    def _bias_estimate(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Return the running filter's biases and their covariance, or None."""
        if self._ukf is None:
            return None
        rows = slice(model.BA.start, model.BM.stop)
        return self._ukf.x[rows].copy(), self._ukf.P[rows, rows].copy()

    def _initialise(self, imu: ImuSample, aiding: list) -> None:
        given, s = self._given_state, self.settings
        # a held sample (a jump's first ones) is not a measurement
        self._window.add(None if imu.held else imu, self._platform_sample, aiding)
        window = self._window.imu
        if self._warm is not None and not self._warm_step(imu, aiding):
            return
        needed = () if given is not None else [x for x in AIDING if x not in s.switched_off]
        if s.platform_motion == 'known' and self._platform_sample is None \
                or any(x not in self._recent for x in needed) \
                or given is None and not self._cold_start_ready(imu, window, needed) \
                or not window:
            self.counts['ticks_waiting_for_sensors'] += 1
            return
        v_platform, q_platform, known = self._platform(imu.stamp_s)
        recent, latest_platform = self._recent, self._platform_sample
        # the first state at the window's first sample, of the samples nearest to it: each
        # within 2.5 of its sensor's periods (start_window.PERIOD_MARGIN; else of the
        # window's latest samples, as without the run)
        nearest = self._window.first_samples(needed) if given is None else {}
        replay = given is None and s.replay_window and len(window) > 1 and all(
            x in nearest for x in needed)
        fields: list[Sample] = []
        if replay:
            recent = {**self._recent, **nearest}
            self._platform_sample = self._window.first_platform() or latest_platform
            v_platform, q_platform, _ = self._platform_inputs(known)
            if 'magnetometer' in nearest:
                # the heading of the window's every field sample (gyro-turned), not one
                fields = self._window.within('magnetometer')
                if nearest['magnetometer'].stamp_s < window[0].stamp_s:
                    fields.insert(0, nearest['magnetometer'])
        try:
            # on the noise the filter runs on (noise.adaptive: measured, kept across the
            # reset), not the configured: else a sensor noisier than its setting starts
            # overconfident after every reset
            x0, S0, scatter, rest = init.cold_start(self._noise, window, recent, given,
                                                    self._carried_biases, v_platform,
                                                    q_platform, imu, at_first=replay,
                                                    fields=fields)
        except (ValueError, np.linalg.LinAlgError) as exc:
            self._platform_sample = latest_platform
            self.counts['initialisation_failures'] += 1
            self._event(imu.stamp_s, 'warn', f'cannot initialise yet: {exc}')
            return
        how = 'from the state set' if rest is None else (
            f'(cold start, {len(window)} accelerometer samples averaged; {rest.describe()}') + (
            '' if self._warm_refused is None else
            f': the pre-jump state was refused, {self._warm_refused}') + ')'
        if rest is not None and rest.at_rest:
            self.counts['starts_at_rest'] += 1
        self._sv_known = known
        if scatter > START_SCATTER_WARN:
            self.counts['start_accel_scatter_high'] += 1
            self._event(imu.stamp_s, 'warn',
                        f'the accelerometer scattered {math.sqrt(scatter):.1f}x its configured '
                        f'noise over the {len(window)} samples of the start (vibration or '
                        'motion): the start takes the scatter; check noise.accel_density_ug_rthz'
                        ' and the IMU mounting dampers')
        ukf = SquareRootUKF(x0, S0, noise.process_noise(self._noise, known),
                            noise.measurement_noise(self._noise),
                            s.alpha, s.beta, s.kappa)
        if replay:
            ukf = self._run_window(ukf, [*recent.values(), *fields], latest_platform)
            if ukf is None:         # the run failed: the filter was reset, and says why
                return
            how = how[:-1] + (f'; heading of {len(fields)} field samples' if len(fields) > 1
                              else '') + f'; run through its {len(window)} samples)'
        self._given_state = None
        if self._carried_biases is not None:
            self._carried_biases = None
            self.counts['biases_carried'] += 1
        self._start(ukf, imu, how)

    def _run_window(self, ukf: SquareRootUKF, used: list[Sample],
                    latest_platform: PlatformSample | None) -> SquareRootUKF | None:
        """
        Run ``ukf``, made at the window's first IMU sample, through the window to its last.

        Every sample of the window but those ``used`` by the first state is fused, each
        interval with the platform sample that was current at it (module
        :mod:`tethered_ukf.start_window`). Returns the filter at the window's last sample,
        or None when a step failed (the filter is then reset).
        """
        self._ukf, self._filter_imu = ukf, self._window.imu[0]
        ukf.kernel = self.kernel
        # intervals before the first platform sample take the window's earliest one
        earliest = self._window.first_platform() or latest_platform
        try:
            for step in self._window.steps(used):
                self._platform_sample = step.platform or earliest
                self._step(step.imu, step.aiding)
                if self._ukf is None:
                    return None
        finally:
            self._platform_sample = latest_platform
        self.counts['start_window_steps'] += len(self._window) - 1
        ukf, self._ukf = self._ukf, None
        return ukf

    def _cold_start_ready(self, imu: ImuSample, window: deque[ImuSample],
                          needed: list[str]) -> bool:
        """
        Whether a cold start may be made at ``imu`` (initialisation notes).

        Its window full; ``imu`` a real sample, the window's last (a held one's axes are
        not the window's); and each aiding sample it is made of no older than ``imu`` by
        more than that sensor's stale time, ``integrity.<sensor>_stale_s`` (a dead
        magnetometer's last sample is not a heading after a reset).
        """
        if imu.held or len(window) < window.maxlen:
            return False
        limit = imu.stamp_s
        stale = self.settings.faults.stale_s
        return all(self._recent[x].stamp_s >= limit - stale.get(x, 0.0) for x in needed)

    def _start(self, ukf: SquareRootUKF, imu: ImuSample, how: str) -> None:
        """Run ``ukf`` from ``imu`` on, flagged as initialising, and say how it started."""
        self._ukf, self._filter_imu, self._initialised_s = ukf, imu, imu.stamp_s
        ukf.kernel = self.kernel
        self._warm = None
        self.integrity.start(imu.stamp_s)
        self.counts['initialisations'] += 1
        x = ukf.x
        self._event(imu.stamp_s, 'info',
                    f'initialised {how}: q1 {math.degrees(x[0]):.2f} deg, q2 '
                    f'{math.degrees(x[1]):.2f} deg, q3 {x[2]:.2f} m, yaw '
                    f'{math.degrees(quat.euler_from_quaternion(x[model.Q])[2]):.1f} deg')

    def _warm_step(self, imu: ImuSample, aiding: list) -> bool:
        """Advance the warm start's candidate; return whether to go on to a cold start."""
        v_platform, q_platform, known = self._platform(imu.stamp_s)
        agreed = self._warm.step(imu, aiding, v_platform, q_platform)
        if agreed is None:
            self.counts['ticks_waiting_for_sensors'] += 1
            return False
        if not agreed:
            self._warm_refused = self._warm.refused
            self._warm = None
            return True
        ukf = self._warm.ukf
        ukf.Sv = noise.process_noise(self._noise, known)
        self._sv_known = known
        self._carried_biases = None
        self.counts['warm_starts'] += 1
        self._start(ukf, imu, '(warm start from the pre-jump state, which the first '
                    f'samples confirm: {self._warm.describe()})')
        return False


def _stale_s(settings: EstimatorSettings) -> dict[str, float]:
    """Return the integrity monitor's stale time (s) of each aiding sensor switched on."""
    return {s: t for s, t in settings.faults.stale_s.items() if s not in settings.switched_off}


def _imu_noise(settings: EstimatorSettings) -> tuple[float, float]:
    """Return the IMU's per-sample noise: gyroscope (rad/s) and accelerometer (m/s^2)."""
    return (float(settings.gyro_noise_rms_rad_s),
            float(init.StartNoise.from_settings(settings).accel_m_s2[0]))


def _imu_noise_per_axis(settings: EstimatorSettings) -> tuple[np.ndarray, np.ndarray]:
    """Return the IMU's per-sample noise per axis: gyroscope (rad/s), accelerometer (m/s^2)."""
    # the process noise is a density, per-sample std x sqrt(dt) (tethered_ukf.model)
    std = np.asarray(settings.process_noise_std, dtype=float)
    root_rate = math.sqrt(settings.rate_hz)
    return std[model.NG] * root_rate, std[model.NA] * root_rate


def finite_state(x: np.ndarray, S: np.ndarray) -> bool:
    """Whether a state ``x`` and its factor ``S`` are finite (``x`` tested in floats)."""
    # x's 19 values as floats: numpy's isfinite and all cost 3 us on them, every step
    return all(map(math.isfinite, x.tolist())) and bool(np.isfinite(S).all())


def _normalise_attitude(x: np.ndarray, rows: slice = model.Q) -> None:
    """Scale the quaternion ``x[rows]`` (a state's) to unit norm in place (quat.normalise)."""
    # in floats: once or twice a tick, where quat.normalise's numpy calls cost 10 us; the
    # sum in the order of numpy's dot product of a (4,) (two lanes: 0 + 2, then 1 + 3), so
    # that the result is quat.normalise's to the bit and the filter's path the same
    qw, qx, qy, qz = x[rows].tolist()
    n = math.sqrt((qw * qw + qy * qy) + (qx * qx + qz * qz))
    if not (math.isfinite(n) and n > 0.0):
        raise ValueError('cannot normalise a zero or non-finite quaternion')
    # the quotients in floats, the same IEEE divisions as numpy's in-place /= (1 us less)
    x[rows] = (qw / n, qx / n, qy / n, qz / n)
