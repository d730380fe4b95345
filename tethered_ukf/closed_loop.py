"""
Experiment 2 offline: simulator, estimator and tether controller in one process, closed loop.

:func:`run_closed_loop` runs the simulator (:class:`tethered_ukf.sim.simulator.Simulation`)
one output tick (10 ms) at a time. Each tick's sensor messages are the ones a bag or
``sim_node`` carries (:class:`tethered_ukf.sim.topics.SimTopics`, in delivery order), and
they reach the estimator exactly as in a replay: converted by
:func:`tethered_ukf.conversions.sample_from_record` and given to the same
:class:`~tethered_ukf.estimator.Estimator` by :func:`tethered_ukf.scheduling.feed`. The
platform odometry is not fed (platform motion unknown, the paper's experiment 2), and
the truth topics never reach the estimator.

Causality. The controller runs at the start of every tick (100 Hz) and flies on the
estimator's latest estimate at that instant: the one stamped with the IMU sample of the
tick before, since a tick's samples exist only once the tick has been simulated. The
estimate is itself the fusion horizon's state carried forward to that IMU sample by the
output predictor (:mod:`tethered_ukf.outputs`), so the controller sees data 10 ms old
(a flight computer reading its IMU and then commanding would see about 1 ms); an estimate
stamped after the instant would raise. Before the first estimate, and after a filter
reset, the controller holds the trim command (:meth:`TetherController.hold_input`); those
steps are counted (``counts['held_steps']``).

Replaying a live loop's delays. Live, ``sim_node`` flies on the newest command that has
arrived, which a loaded machine delivers later than the offline rule, and it records what
each controller step flew on (``topics.command_flown``). Given that record
(``command_stamps_ns``), the offline loop flies every step on the estimate of the same
stamp (or holds trim where the live step did): the same flight with the live run's own
delays, which a test can compare with the live run whatever the load.

On truth feedback the same tether controller flies on the true tether angles, length,
attitude and anchor-relative velocity, while the estimator runs on the same sensors beside
it: the difference between the two runs of a seed is the cost of flying on the estimate.
The run is deterministic per seed: the simulator's random streams follow the seed and the
estimator has none.

The tether's verticality is judged on the truth (:func:`verticality`).
"""

from __future__ import annotations

import bisect
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
import math
import time
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from . import bag
from .conversions import INPUT_TYPES, sample_from_record
from .estimator import Estimate, Estimator, EstimatorSettings, Event
from .evaluation import EstimateSeries, TruthSeries
from .replay import ReplayResult
from .scheduling import feed
from .sim.controller import ControllerInput
from .sim.scenario import Scenario
from .sim.simulator import Batch, Simulation
from .sim.tether import tether_geometry
from .sim.topics import SimTopics
from .tether_control import inclination_rad, TetherController, TetherState

__all__ = ['ClosedLoopResult', 'FEEDBACKS', 'STABLE_MAX_INCLINATION_DEG',
           'STABLE_MAX_LENGTH_ERROR_M', 'run_closed_loop', 'verticality']

#: What the controller can fly on.
FEEDBACKS = ('estimate', 'truth')
#: A run is stable when its true tether stays within these bounds (and finite).
STABLE_MAX_INCLINATION_DEG = 30.0
STABLE_MAX_LENGTH_ERROR_M = 5.0
_FED = ('imu', 'encoders', 'magnetometer', 'altimeter')


def verticality(time_s: np.ndarray, inclination: np.ndarray, length_m: np.ndarray,
                target_length_m: float, move_times_s: Sequence[float],
                threshold_deg: float = 1.0) -> dict[str, Any]:
    """
    Judge how well the tether was kept vertical.

    Parameters
    ----------
    time_s
        (n,) simulation times, s, increasing.
    inclination
        (n,) true tether angle from the inertial vertical, rad.
    length_m
        (n,) true tether length, m.
    target_length_m
        The length held, m.
    move_times_s
        Start of each platform move, s.
    threshold_deg
        The inclination that counts as vertical, deg.

    Returns
    -------
    dict
        ``rms_inclination_deg``, ``max_inclination_deg`` and when (``max_at_s``);
        ``settle_s``: per move, the time from the move's start until the inclination is
        under ``threshold_deg`` for good (until the next move or the end), 0.0 if it never
        went above, None if it is still above at the next move or the end;
        ``rms_length_error_m``, ``max_length_error_m``; ``stable``: finite, inclination
        under :data:`STABLE_MAX_INCLINATION_DEG`, length error under
        :data:`STABLE_MAX_LENGTH_ERROR_M`.

    """
    t = np.asarray(time_s, dtype=float)
    deg = np.degrees(np.asarray(inclination, dtype=float))
    length_error = np.asarray(length_m, dtype=float) - float(target_length_m)
    finite = bool(np.all(np.isfinite(deg)) and np.all(np.isfinite(length_error)))
    # Moves after the data (a shortened run) are not judged.
    starts = sorted(float(m) for m in move_times_s if len(t) and m <= t[-1])
    settle: list[float | None] = []
    for k, start in enumerate(starts):
        end = starts[k + 1] if k + 1 < len(starts) else math.inf
        window = np.flatnonzero((t >= start) & (t < end))
        above = np.flatnonzero(~(deg[window] < threshold_deg))   # NaN counts as above
        if not len(above):
            settle.append(0.0)
        elif above[-1] == len(window) - 1:
            settle.append(None)
        else:
            settle.append(float(t[window[above[-1] + 1]] - start))
    worst = int(np.nanargmax(deg)) if np.any(np.isfinite(deg)) else 0
    max_deg = float(np.nanmax(deg)) if np.any(np.isfinite(deg)) else math.nan
    max_length = float(np.nanmax(np.abs(length_error))) if finite else math.nan
    return {
        'rms_inclination_deg': float(np.sqrt(np.mean(deg ** 2))),
        'max_inclination_deg': max_deg,
        'max_at_s': float(t[worst]) if len(t) else math.nan,
        'threshold_deg': float(threshold_deg),
        'move_times_s': starts,
        'settle_s': settle,
        'rms_length_error_m': float(np.sqrt(np.mean(length_error ** 2))),
        'max_length_error_m': max_length,
        'stable': finite and max_deg < STABLE_MAX_INCLINATION_DEG
        and max_length < STABLE_MAX_LENGTH_ERROR_M,
    }


@dataclass
class ClosedLoopResult:
    """
    One closed-loop run.

    Attributes
    ----------
    feedback
        ``estimate`` or ``truth``: what the controller flew on.
    series
        The estimator's estimates (full covariances kept).
    truth
        The truth at the 100 Hz instants, for the scores.
    time_s, inclination_rad, length_m
        (n,) the true tether's angle from the vertical and its length at every tick.
    verticality
        :func:`verticality` of the run.
    feedback_age_s
        (m,) per controller step flown on an estimate: the controller's time minus the
        estimate's stamp, s (never negative).
    accepted, rejected, counts, events
        The estimator's counters and events; ``counts['held_steps']`` the controller
        steps that held the trim command for want of an estimate.
    wall_s, data_s
        Wall time of the run and the data time it covered, s.
    estimates
        The :class:`~tethered_ukf.estimator.Estimate` objects, when kept.

    """

    feedback: str
    series: EstimateSeries
    truth: TruthSeries
    time_s: np.ndarray
    inclination_rad: np.ndarray
    length_m: np.ndarray
    verticality: dict[str, Any]
    feedback_age_s: np.ndarray
    accepted: Mapping[str, int]
    rejected: Mapping[tuple[str, str], int]
    counts: Mapping[str, int]
    events: list[Event] = field(default_factory=list)
    wall_s: float = 0.0
    data_s: float = 0.0
    estimates: list[Estimate] | None = field(default=None, repr=False)

    @property
    def speed(self) -> float:
        """Return the data seconds run per wall-clock second."""
        return self.data_s / self.wall_s if self.wall_s > 0 else math.inf

    def as_replay_result(self) -> ReplayResult:
        """Return the estimates and truth as a :class:`ReplayResult` (scores, figures)."""
        return ReplayResult(estimates=None, truth=self.truth, accepted=dict(self.accepted),
                            rejected=dict(self.rejected), counts=dict(self.counts),
                            events=list(self.events), platform_motion='unknown',
                            wall_s=self.wall_s, data_s=self.data_s, series=self.series)


class _Truth:
    """The truth of the ticks as they are simulated, kept as arrays at the end."""

    def __init__(self, biases: np.ndarray) -> None:
        self.biases = biases
        self.parts: dict[str, list[np.ndarray]] = {k: [] for k in (
            'stamp_ns', 'time_s', 'tether', 'quaternion', 'velocity', 'inclination')}

    def add(self, b: Batch) -> None:
        rows = b.readings['truth'].rows
        t = b.tether
        p = self.parts
        p['stamp_ns'].append(b.stamp_ns[rows])
        p['time_s'].append(b.time_s[rows])
        p['tether'].append(np.column_stack([t.q1_rad, t.q2_rad, t.q3_m])[rows])
        p['quaternion'].append(b.quaternion[rows])
        p['velocity'].append(b.velocity_m_s[rows])
        p['inclination'].append(inclination_rad(t.joint_m - b.platform.position_m)[rows])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate(v) for k, v in self.parts.items()}


def run_closed_loop(sim_params: Mapping[str, Any], scenario: Scenario,
                    settings: EstimatorSettings, *, seed: int | None = None,
                    feedback: str = 'estimate', ideal_sensors: bool | None = None,
                    keep_estimates: bool = False,
                    command_stamps_ns: Mapping[int, int] | None = None) -> ClosedLoopResult:
    """
    Fly a tether-vertical scenario on the estimate (or the truth), the estimator in the loop.

    Parameters
    ----------
    sim_params
        Validated simulator parameters.
    scenario
        A scenario with ``reference: tether_vertical`` (experiment 2).
    settings
        The estimator's configuration; its ``platform_motion`` should be ``unknown``, as
        in the paper (``known`` and ``auto`` are also fed the platform odometry).
    seed, ideal_sensors
        Override the simulator parameters' ``seed`` and ``ideal_sensors``.
    feedback
        ``estimate`` or ``truth`` (see the module notes).
    keep_estimates
        Also keep the :class:`~tethered_ukf.estimator.Estimate` objects (several kB each).
    command_stamps_ns
        Estimate feedback only: per controller step (its stamp, ns), the stamp of the
        estimate to fly on (ns), 0 to hold trim, as a live run's record gives them (module
        notes). An estimate this run did not make is replaced by its newest one before
        that stamp (``counts['schedule_substituted']``); a step not in the mapping flies
        on the newest estimate (``counts['schedule_missing']``).

    Returns
    -------
    ClosedLoopResult
        Estimates, truth and the tether's verticality.

    Raises
    ------
    ValueError
        An unknown feedback, a scenario whose reference is not the vertical tether, or
        ``command_stamps_ns`` with truth feedback.
    RuntimeError
        The run produced no estimate, or the controller was handed one from its future.

    """
    if feedback not in FEEDBACKS:
        raise ValueError(f'feedback must be one of {", ".join(FEEDBACKS)}, got {feedback!r}')
    if scenario.reference != 'tether_vertical':
        raise ValueError(f'scenario {scenario.name!r} has reference {scenario.reference!r}; '
                         'the tether controller holds the tether vertical (reference: '
                         'tether_vertical)')
    if command_stamps_ns is not None and feedback != 'estimate':
        raise ValueError('command_stamps_ns replays the commands of estimate feedback')
    with threadpool_limits(limits=1):       # small matrices: BLAS threads only cost
        result = _run(sim_params, scenario, settings, seed, feedback, ideal_sensors,
                      command_stamps_ns)
    if not keep_estimates:
        result.estimates = None
    return result


def _run(sim_params: Mapping[str, Any], scenario: Scenario, settings: EstimatorSettings,
         seed: int | None, feedback: str, ideal_sensors: bool | None,
         schedule: Mapping[int, int] | None = None) -> ClosedLoopResult:
    est = Estimator(settings)
    controller = TetherController(scenario.tether_length_m)
    counts: Counter[str] = Counter()
    ages: list[float] = []
    platform = scenario.platform
    sim: Simulation

    def on_estimate(t: float, x: list) -> ControllerInput:
        e = est.last_estimate if schedule is None else scheduled(t)
        if e is None:
            counts['held_steps'] += 1
            return controller.hold_input(scenario.yaw_reference(t))
        age = t - (e.stamp_ns - sim.epoch_ns) * 1e-9
        if age < -1e-9:
            raise RuntimeError(f'the controller at {t:.3f} s was handed an estimate stamped '
                               f'{-age:.3f} s later')
        ages.append(age)
        return controller.controller_input(TetherState.from_estimate(e))

    def scheduled(t: float) -> Estimate | None:
        wanted = schedule.get(sim.epoch_ns + round(t * 1e9))
        if wanted is None:
            counts['schedule_missing'] += 1
            return est.last_estimate
        if wanted == 0:
            return None
        k = bisect.bisect_right(stamps, wanted) - 1
        if k < 0:
            counts['schedule_substituted'] += 1
            return None
        if stamps[k] != wanted:
            counts['schedule_substituted'] += 1
        return estimates[k]

    def on_truth(t: float, x: list) -> ControllerInput:
        s = np.asarray(x, dtype=float)[None, :]
        anchor = platform.sample([t])
        g = tether_geometry(s[:, 0:3], s[:, 3:6], s[:, 6:10], s[:, 10:13], anchor.position_m,
                            anchor.velocity_m_s, sim.vehicle.com_above_joint_m)
        return controller.controller_input(TetherState(
            float(g.q1_rad[0]), float(g.q2_rad[0]), float(g.q3_m[0]), s[0, 6:10],
            s[0, 3:6] - anchor.velocity_m_s[0], s[0, 10:13]))

    sim = Simulation(sim_params, scenario, seed=seed, ideal_sensors=ideal_sensors,
                     feedback=on_estimate if feedback == 'estimate' else on_truth)
    topics = SimTopics(sim)
    fed = _FED if settings.platform_motion == 'unknown' else _FED + ('platform',)
    sensor_of = {spec.topic: spec.stream for spec in topics.specs if spec.stream in fed}
    joint_names = settings.parameters['encoder_joint_names']
    named = dict(sim.errors.named())
    truth = _Truth(np.array([named[f'{kind}_bias_{axis}'] for kind in ('accel', 'gyro', 'mag')
                             for axis in 'xyz']))
    estimates: list[Estimate] = []
    stamps: list[int] = []              # the estimates' stamps, ns, increasing
    events: list[Event] = []

    def simulated() -> Iterator[Batch]:
        # One tick per batch: the estimator has the tick's samples before the next one.
        for b in sim.batches(ticks_per_batch=1):
            truth.add(b)
            yield b

    started = time.perf_counter()
    for _, _, topic, msg in topics.delivered(simulated()):
        sensor = sensor_of.get(topic)
        if sensor is None:
            continue
        try:
            sample = sample_from_record(sensor, bag.record_from_message(msg, INPUT_TYPES[sensor]),
                                        joint_names)
        except bag.RecordError as exc:
            est.reject(sensor, exc.reason)
            continue
        e = feed(est, sensor, sample)
        events.extend(est.pop_events())
        if e is not None:
            estimates.append(e)
            stamps.append(e.stamp_ns)
    wall = time.perf_counter() - started
    if not estimates:
        raise RuntimeError(f'seed {sim.seed}: the estimator produced no estimate')

    a = truth.arrays()
    n = len(a['stamp_ns'])
    truth_series = TruthSeries(stamp_s=a['stamp_ns'] * 1e-9, tether=a['tether'],
                               quaternion=a['quaternion'], velocity_enu_m_s=a['velocity'],
                               biases=np.broadcast_to(truth.biases, (n, len(truth.biases))))
    series = EstimateSeries.from_estimates(estimates)
    judged = verticality(a['time_s'], a['inclination'], a['tether'][:, 2],
                         scenario.tether_length_m, platform.step_times_s.tolist())
    all_counts = dict(est.counts)
    all_counts.update(counts)
    all_counts['held_steps'] = counts['held_steps']
    return ClosedLoopResult(
        feedback=feedback, series=series, truth=truth_series, time_s=a['time_s'],
        inclination_rad=a['inclination'], length_m=a['tether'][:, 2], verticality=judged,
        feedback_age_s=np.array(ages), accepted=dict(est.accepted),
        rejected=dict(est.rejected), counts=all_counts, events=events, wall_s=wall,
        data_s=float(series.stamp_s[-1] - series.stamp_s[0]), estimates=estimates)
