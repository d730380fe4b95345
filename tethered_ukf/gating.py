"""
Innovation gates, the lock-out resets they lead to, and the bias limits.

The fault handling of the measurement update (README "Faults", parameters ``gating.*``
and ``limits.*``), kept apart from the filter's control flow as PX4's EKF2 keeps its
control, fusion and reset logic in separate files:

* :class:`InnovationGates`: a filter step through the gates (:meth:`InnovationGates.step`:
  the time update, the gates, the update with the sensors kept; with the compiled kernel
  one call when nothing is gated); each aiding sensor's NIS is judged against its chi^2 gate
  (``gating.<sensor>_nis_gate``, 0: off) in its own rows of the stacked measurement
  prediction; a gated sensor is counted (``innovation gate``), reported to the integrity
  monitor (:mod:`tethered_ukf.integrity`) and left out of the update. The gates remember
  since when, and with which sample, each sensor has been gated out;
* :func:`reset_observed`: a sensor gated out for longer than
  ``gating.<sensor>_reset_after_s`` resets the states it observes to its latest sample
  (encoders: q1, q2; altimeter: q3; magnetometer: yaw and the magnetometer bias), so no
  gate locks the filter out for good;
* :func:`limit_biases`: the bias estimates held within ``limits.*``.

:class:`tethered_ukf.estimator.Estimator` calls these in each step and does the counting
of resets and the events. Imports no rclpy.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping
from typing import Any

import numpy as np

from . import fusion
from . import model
from . import quaternion as quat
from .fusion import MEASUREMENT_ROWS
from .initialisation import attitude_from_gravity_and_field, tether_length_from_altimeter
from .integrity import IntegrityMonitor
from .samples import Sample
from .settings import EstimatorSettings
from .srukf import SquareRootUKF

__all__ = ['InnovationGates', 'limit_biases', 'reset_observed']


class InnovationGates:
    """
    The aiding sensors' innovation gates and how long each has been gated out.

    Parameters
    ----------
    integrity
        The monitor every judged NIS is reported to.
    rejected
        The estimator's rejection counter (``rejected[(sensor, reason)]``), counted into.

    """

    def __init__(self, integrity: IntegrityMonitor, rejected: Counter[tuple[str, str]]) -> None:
        self._integrity = integrity
        self._rejected = rejected
        # sensor -> stamp (s) of its first gated sample since it was last fused, and its
        # latest gated sample: what a lock-out resets the states it observes to
        self._since: dict[str, float] = {}
        self._sample: dict[str, Sample] = {}
        # the parts' (sensor, gate) pairs -> their row ends and gates (gated_step's inputs)
        self._layouts: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def clear(self) -> None:
        """Forget the lock-outs (a filter reset)."""
        self._since = {}
        self._sample = {}

    def step(self, ukf: SquareRootUKF, tethered: model.TetheredHelicopterModel, u: Any,
             parts: list, batch: fusion.Batch, nis_gate: Mapping[str, float],
             nis: dict[str, float]) -> bool:
        """
        Step ``ukf`` over ``batch`` through the gates; return whether a measurement was fused.

        The time update with the process input ``u``, each part of ``parts`` judged as
        :meth:`gate` judges it, and the update with the parts kept (or the time update
        alone). With the compiled kernel the whole step is one call when no part is gated
        (``Kernel.gated_step``), the same arithmetic as the phases one by one.
        """
        kernel = ukf.kernel
        prediction = None
        if parts and kernel is not None:
            done = kernel.gated_step(ukf, tethered, u, parts, fusion.stacked_y(parts),
                                     *self._rows_and_gates(parts, nis_gate))
            if done is not None:
                values, prediction = done
                parts = self._judge(parts, values.tolist(), batch, nis_gate, nis)
                if prediction is None:               # fused and committed: nothing gated
                    return True
                mp = _predicted(ukf, tethered, prediction, parts)
        if prediction is None:
            prediction = ukf.predict(tethered.f, u)
            mp, parts = (self.gate(ukf, tethered, prediction, parts, batch, nis_gate, nis)
                         if parts else (None, []))
        if mp is None:
            ukf.commit(prediction)
            return False
        ukf.update(mp, fusion.stacked_y(parts))
        return True

    def gate(self, ukf: SquareRootUKF, tethered: model.TetheredHelicopterModel,
             prediction: Any, parts: list, batch: fusion.Batch,
             nis_gate: Mapping[str, float], nis: dict[str, float]) -> tuple[Any, list]:
        """
        Predict ``parts``, drop those beyond their innovation gate; return what to fuse.

        Each sensor's NIS is judged in its own rows of the stacked prediction; a gated
        sensor is counted, reported to the integrity monitor and left out (the prediction
        is made again without it). The NIS of each fused sensor is written to ``nis``.
        Returns ``(prediction, parts)`` or ``(None, [])``.
        """
        mp = ukf.predict_measurement(prediction, fusion.stacked_h(tethered, prediction,
                                                                  parts))
        y = fusion.stacked_y(parts)
        values, row = [], 0
        for part in parts:
            size = MEASUREMENT_ROWS[part.sensor]
            values.append(mp.nis(y, slice(row, row + size)))
            row += size
        kept = self._judge(parts, values, batch, nis_gate, nis)
        if len(kept) == len(parts):
            return mp, parts
        return _predicted(ukf, tethered, prediction, kept), kept

    def _judge(self, parts: list, values: list[float], batch: fusion.Batch,
               nis_gate: Mapping[str, float], nis: dict[str, float]) -> list:
        """Judge each part's NIS ``values`` against its gate; count, report; return the kept."""
        samples = dict(batch.samples)        # one sample per sensor in a batch
        kept = []
        for part, value in zip(parts, values):
            sample = samples[part.sensor]
            stamp = sample.stamp_s
            gate = nis_gate[part.sensor]
            fused = not (gate > 0.0 and value > gate)
            self._integrity.predicted(part.sensor, stamp, value / MEASUREMENT_ROWS[part.sensor],
                                      fused)
            if fused:
                nis[part.sensor] = value
                kept.append(part)
                self._since.pop(part.sensor, None)
            else:
                self._rejected[(part.sensor, 'innovation gate')] += 1
                self._since.setdefault(part.sensor, stamp)
                self._sample[part.sensor] = sample
        return kept

    def _rows_and_gates(self, parts: list, nis_gate: Mapping[str, float]
                        ) -> tuple[np.ndarray, np.ndarray]:
        """Return the parts' last rows (exclusive) in the stacked measurement and their gates."""
        key = tuple((part.sensor, nis_gate[part.sensor]) for part in parts)
        cached = self._layouts.get(key)
        if cached is None:
            sizes = [MEASUREMENT_ROWS[sensor] for sensor, _ in key]
            cached = self._layouts[key] = (np.cumsum(sizes, dtype=np.int64),
                                           np.array([float(gate) for _, gate in key]))
        return cached

    def locked_out(self, stamp_s: float, reset_after_s: Mapping[str, float]) -> list[str]:
        """Return the sensors gated out for longer than their ``reset_after_s`` at ``stamp_s``."""
        return [sensor for sensor, since in self._since.items()
                if stamp_s - since > reset_after_s[sensor]]

    def release(self, sensor: str) -> Sample:
        """Return the latest gated sample of ``sensor`` and end its lock-out."""
        sample = self._sample.pop(sensor)
        self._since.pop(sensor, None)
        return sample


def _predicted(ukf: SquareRootUKF, tethered: model.TetheredHelicopterModel,
               prediction: Any, parts: list) -> Any:
    """Return the measurement prediction of ``parts`` (the ones kept), or None if none are."""
    if not parts:
        return None
    return ukf.predict_measurement(prediction, fusion.stacked_h(tethered, prediction, parts))


def limit_biases(x: np.ndarray, limits: np.ndarray) -> bool:
    """
    Hold the bias estimates of the state ``x`` within ``limits``, in place.

    ``limits`` (9,) are the accelerometer (m/s^2), gyroscope (rad/s) and magnetometer (T)
    biases' largest magnitudes (``FaultSettings.bias_limits``). Returns whether a bias was
    beyond them (the caller counts and reports it).
    """
    biases = x[model.BA.start:model.BM.stop]
    # the test in floats (every step: numpy's abs, compare and any cost 5 us on 9 values),
    # the same comparisons (a NaN is beyond no limit, as there); the clip, rare, in numpy
    for value, limit in zip(biases.tolist(), limits.tolist()):
        if abs(value) > limit:
            break
    else:
        return False
    x[model.BA.start:model.BM.stop] = np.clip(biases, -limits, limits)
    return True


def reset_observed(ukf: SquareRootUKF, sensor: str, sample: Sample, accel_m_s2: Any,
                   q_platform: np.ndarray, settings: EstimatorSettings) -> bool:
    """
    Reset the states ``sensor`` observes to its latest (gated-out) measurement.

    Encoders: q1, q2. Altimeter: q3 (eqs. 49-50 inverted, with the platform attitude
    ``q_platform``). Magnetometer: yaw (the attitude from the IMU sample's ``accel_m_s2``
    and the field) and the magnetometer bias; the tilt is kept, and so is its covariance:
    only the yaw direction of the quaternion's covariance is replaced (the initial attitude
    sigma, as a start without a field gets it). Resetting the whole quaternion block let
    the next samples of a wrong Earth field (``wmm.*`` of another place) pull the tilt by
    4 deg while the status said OK. The correlations of the reset states with the others
    are dropped; the reset block gets its initial covariance (``settings.initial_std``).
    ``ukf`` is changed in place; returns False, and leaves it unchanged, when the sample
    cannot be inverted.
    """
    s = settings
    x = ukf.x.copy()
    P = ukf.P
    if sensor == 'encoders':
        rows = np.r_[model.P][:2]
        x[rows] = [sample.q1_rad, sample.q2_rad]
    elif sensor == 'altimeter':
        rows = np.array([2])
        try:
            x[2] = tether_length_from_altimeter(sample.range_m, x[0], x[1], x[model.Q],
                                                q_platform, s.model)
        except ValueError:
            return False
    else:
        rows = np.r_[model.BM]
        try:
            q = attitude_from_gravity_and_field(accel_m_s2, sample.field_T,
                                                s.model.earth_field_enu_T)
        except ValueError:
            return False
        before = x[model.Q].copy()
        roll, pitch, _ = quat.euler_from_quaternion(before)
        x[model.Q] = quat.quaternion_from_euler(roll, pitch,
                                                quat.euler_from_quaternion(q)[2])
        x[model.BM] = 0.0
        # The new attitude is r (x) q, r a turn about the vertical: the error dq turns with
        # it (r (x) dq). A rotation dpsi about the vertical moves q by 0.5 [0, 0, 0, dpsi]
        # (x) q: that direction is taken out of the quaternion's covariance and its
        # correlations, the tilt's kept.
        r = quat.multiply(x[model.Q], quat.conjugate(before))
        turn = np.column_stack([quat.multiply(r, e) for e in np.eye(4)])
        u = 0.5 * quat.multiply(np.array([0.0, 0.0, 0.0, 1.0]), x[model.Q])
        unit = u / np.linalg.norm(u)
        T = np.eye(model.NX)
        T[model.Q, model.Q] = (np.eye(4) - np.outer(unit, unit)) @ turn
        P = T @ P @ T.T
        P[model.Q, model.Q] += (2.0 * s.initial_std[model.Q][0]) ** 2 * np.outer(u, u)
    P[rows, :] = 0.0
    P[:, rows] = 0.0
    P[rows, rows] = s.initial_std[rows] ** 2
    ukf.x = x
    ukf.S = np.linalg.cholesky(0.5 * (P + P.T))
    return True
