"""
The bound of a restart: how fast any estimator could recover after the filter is reset.

An IMU outage longer than ``max_imu_gap_s`` resets the filter (README "Faults"): no
estimator can know how the vehicle turned while no gyro sample came, so what it knew of
the attitude, the velocity and the tether is gone, and only the sensor biases carry over
(the estimator carries its bias estimates and their covariance into the new start). How
soon after the outage can an estimate be back at the accuracy of a run without it?

:func:`restart_bound` answers with the posterior Cramér-Rao bound
(:mod:`tethered_ukf.bound`) twice along the same true trajectory: once for the whole run
(no outage), once for a run that starts at the outage's end from the filter's own start
(the first samples there, :func:`tethered_ukf.initialisation.initial_state`'s map) with
the biases the bound of the first run had reached just before (their covariance, which is
what a reset carries) and the velocity to the filter's start sigma. The second is a lower
bound of any restarted estimator's error; :func:`bound_recovery_s` is the time until its
variances, over 1 s, are within ``factor²`` of the first's: the fault suite's recovery
(:func:`tethered_ukf.fault_scores.recovery_time_s`, 2x in RMS, every variable at once) on
the bounds instead of one seed's errors. What it leaves out makes it optimistic: the
outage's own 2 s (the bound of the restart knows nothing of them, nor does the filter),
the start's window (the filter waits 0.5 s for it; the bound starts at once), and the
vehicle's acceleration over it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .bound import Bound, pcrb, Trajectory
from .fault_scores import recovery_time_s

__all__ = ['bound_recovery_s', 'restart_bound', 'trajectory_from']


def trajectory_from(t: Trajectory, start: int) -> Trajectory:
    """Return the run ``t`` from step ``start`` on (its per-step arrays sliced)."""
    steps = len(t.time_s)
    values = {}
    for f in dataclasses.fields(t):
        value = getattr(t, f.name)
        per_step = isinstance(value, np.ndarray) and value.ndim >= 1 and len(value) == steps
        values[f.name] = value[start:] if per_step else value
    return Trajectory(**values)


def restart_bound(t: Trajectory, restart_s: float, velocity_std_m_s: float
                  ) -> tuple[Bound, Bound]:
    """
    Return the bound of the whole run and that of a restart at ``restart_s`` (module notes).

    Parameters
    ----------
    t
        The run (:func:`tethered_ukf.bound.trajectory_from_bag`).
    restart_s
        The restart's instant, s after the run's first IMU stamp (the outage's end).
    velocity_std_m_s
        The restart's velocity sigma per axis (the filter's ``initial.velocity_m_s``, or
        ``initial.rest_velocity_m_s`` for a start at rest).

    Returns
    -------
    (Bound, Bound)
        The whole run's, and the restart's from its first step (``time_s`` says when).

    """
    full = pcrb(t, keep_bias_covariance=True)
    start = int(np.searchsorted(t.time_s - t.time_s[0], restart_s - 1e-9))
    if not 0 < start < len(t.time_s) - 1:
        raise ValueError(f'restart at {restart_s} s: not inside the run '
                         f'(0-{t.time_s[-1] - t.time_s[0]:.2f} s)')
    carried = full.bias_covariance[start - 1]
    restart = pcrb(trajectory_from(t, start), bias_covariance=carried,
                   velocity_std_m_s=velocity_std_m_s)
    return full, restart


def bound_recovery_s(full: Bound, restart: Bound, factor: float = 2.0,
                     sustain_s: float = 1.0) -> float | None:
    """
    Return the time from the restart until its bound is within ``factor`` of the run's.

    Within ``factor`` in root mean square over ``sustain_s``, every variable at once, as
    the fault suite's recovery; None when it never is before the run ends.
    """
    start = int(np.searchsorted(full.time_s, restart.time_s[0] - 1e-9))
    rest = full.filtering[start:start + len(restart.time_s)]
    # the roots of the variances as "errors": their sums of squares are the variances' sums
    return recovery_time_s(restart.time_s, np.sqrt(restart.filtering), np.sqrt(rest),
                           float(restart.time_s[0]), factor, sustain_s)
