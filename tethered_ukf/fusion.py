"""
Aiding measurements fused at their own stamps: batches, rows and the interpolating ``h``.

Each IMU interval ``(t_{k-1}, t_k]`` that the fusion horizon releases holds the aiding
samples stamped inside it (:class:`tethered_ukf.horizon.Interval`). They are fused in
*batches* that hold at most one sample of each sensor (the augmented state has one set of
measurement-noise columns per sensor): usually the whole interval is one batch and costs
one SR-UKF step; a sensor that repeats inside the interval (a faster sensor, jitter)
splits the interval at the repeated sample's stamp, at the price of one more prediction.

Own stamps, exact to first order. One prediction over a (sub-)interval ``[t0, t1]`` maps
the prior sigma points ``X0`` at ``t0`` to ``X1`` at ``t1``. A sample stamped ``t`` inside
it is predicted from the points ``X0 + (t - t0) / (t1 - t0) (X1 - X0)``: the state
interpolated to its stamp, point by point, so its cross covariance with the state at
``t1`` is the right one to first order in the step (the trajectory over 10 ms is a
straight line to far better than the sensors' noise). A sample stamped at ``t1`` uses
``X1`` itself, which is the paper's synchronous step (eq. 53) exactly; no sensor waits for
another.

Magnetometer direction (eqs. 51-52). The measurement is the unit vector of the field; a
unit vector has two degrees of freedom, so its 3x3 predicted covariance is singular along
the vector itself, and the unscented mean of unit vectors is shorter than one by about
``|nm|^2 / |B|^2``. Fed as three components, that spurious radial innovation (~5e-5,
every 10 Hz step) passes through a near-singular ``Sy`` into yaw and the magnetometer
bias, which a static hover cannot tell apart: with ideal sensors the yaw drifted by
0.15 deg in 20 s, and by 0.8 deg with a 40 times quieter magnetometer. The fusion
therefore measures the direction in the plane orthogonal to the measured unit vector
``m``: ``y = T m = 0`` and ``h = T (B_H / |B_H|)``, with ``T`` (2x3) an orthonormal basis
of that plane fixed for the step. This is eq. 52's measurement, with its null direction
removed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from . import model
from .samples import AltimeterSample, EncoderSample, MagnetometerSample, Sample
from .srukf import Prediction

__all__ = ['AIDING_SENSORS', 'Batch', 'MEASUREMENT_ROWS', 'MIN_STEP_S', 'MeasurementPart',
           'batches', 'measurement_parts', 'stacked_h', 'stacked_y', 'tangent_basis']

#: The aiding sensors, in the order of their rows in a stacked measurement.
AIDING_SENSORS = ('encoders', 'altimeter', 'magnetometer')
#: Rows of each sensor in the measurement vector (the magnetometer in its tangent plane),
#: which are also the degrees of freedom of its NIS.
MEASUREMENT_ROWS = {'encoders': 2, 'altimeter': 1, 'magnetometer': 2}
#: A sub-step shorter than this cannot be predicted over (samples of one instant), s.
MIN_STEP_S = 1e-6


def tangent_basis(field: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal basis of the plane orthogonal to ``field``."""
    # in floats: once per magnetometer sample, where np.cross costs 15 us a call
    f0, f1, f2 = (float(c) for c in field)
    n = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    m0, m1, m2 = f0 / n, f1 / n, f2 / n
    # e1 = m x e_k with e_k the axis of m's smallest component (first of equals)
    a = (abs(m0), abs(m1), abs(m2))
    k = a.index(min(a))
    e = ((0.0, m2, -m1), (-m2, 0.0, m0), (m1, -m0, 0.0))[k]
    ne = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    e0, e1, e2 = e[0] / ne, e[1] / ne, e[2] / ne
    return np.array(((e0, e1, e2),
                     (m1 * e2 - m2 * e1, m2 * e0 - m0 * e2, m0 * e1 - m1 * e0)))


@dataclass(frozen=True)
class Batch:
    """Aiding samples fused by one SR-UKF step that ends at ``end_s``."""

    end_s: float
    samples: tuple[tuple[str, Sample], ...]


def batches(start_s: float, end_s: float,
            samples: Sequence[tuple[str, Sample]]) -> list[Batch]:
    """
    Split the interval ``(start_s, end_s]`` into steps with at most one sample per sensor.

    ``samples`` are sorted by stamp. A sub-interval ends at the stamp of the last sample
    before a repeated sensor; the last one ends at ``end_s``. An interval without aiding
    samples is one step without a measurement.
    """
    if len({sensor for sensor, _ in samples}) == len(samples):
        return [Batch(end_s, tuple(samples))]          # the usual case: one step
    groups: list[list[tuple[str, Sample]]] = [[]]
    for sensor, sample in samples:
        if any(s == sensor for s, _ in groups[-1]):
            groups.append([])
        groups[-1].append((sensor, sample))
    out = [Batch(max(s.stamp_s for _, s in group), tuple(group)) for group in groups[:-1]]
    out.append(Batch(end_s, tuple(groups[-1])))
    return out


@dataclass(frozen=True)
class MeasurementPart:
    """One sensor's rows of a stacked measurement."""

    sensor: str
    fraction: float
    inputs: model.MeasurementInput
    y: np.ndarray
    basis: np.ndarray | None = None


def measurement_parts(batch: Batch, start_s: float,
                      platform_quat: np.ndarray) -> list[MeasurementPart]:
    """
    Return each sample's rows, in :data:`AIDING_SENSORS` order, with its time fraction.

    ``platform_quat`` must be a unit quaternion (the estimator's, normalised on arrival):
    it is not validated again on every step.
    """
    span = batch.end_s - start_s
    if _INPUTS[0] is not platform_quat:
        _INPUTS[:] = [platform_quat, [None, None, None]]
    inputs = _INPUTS[1]
    parts = {}
    for sensor, s in batch.samples:
        fraction = min(max((s.stamp_s - start_s) / span, 0.0), 1.0)
        if isinstance(s, EncoderSample):
            part = MeasurementPart(sensor, fraction,
                                   inputs[0] or _input(inputs, 0, platform_quat),
                                   np.array([s.q1_rad, s.q2_rad]))
        elif isinstance(s, AltimeterSample):
            part = MeasurementPart(sensor, fraction,
                                   inputs[1] or _input(inputs, 1, platform_quat),
                                   np.array([s.range_m]))
        elif isinstance(s, MagnetometerSample):
            part = MeasurementPart(sensor, fraction,
                                   inputs[2] or _input(inputs, 2, platform_quat),
                                   np.zeros(2), tangent_basis(s.field_T))
        else:
            raise TypeError(f'not an aiding sample: {type(s).__name__}')
        parts[sensor] = part
    if len(parts) == 1:
        return list(parts.values())
    return [parts[s] for s in AIDING_SENSORS if s in parts]


#: The measurement inputs of the latest platform quaternion object: (quaternion, the
#: encoder, altimeter and magnetometer inputs, each made when first needed).
_INPUTS: list = [None, [None, None, None]]


def _input(inputs: list, kind: int, platform_quat: np.ndarray) -> model.MeasurementInput:
    """Make the encoder (0), altimeter (1) or magnetometer (2) input; keep it in ``inputs``."""
    # Made once per platform quaternion object (the same from step to step: the identity
    # while the motion is unknown, the latest platform sample's while it is known), and
    # only for the sensors a step has (a new platform sample every step while the motion
    # is known: one input a step, not three); h only reads them.
    made = model.MeasurementInput.trusted(encoders=kind == 0, altimeter=kind == 1,
                                          magnetometer=kind == 2,
                                          platform_quat=platform_quat)
    # in the list of platform_quat's inputs (another thread may have replaced _INPUTS since)
    inputs[kind] = made
    return made


def stacked_y(parts: Sequence[MeasurementPart]) -> np.ndarray:
    """Return the parts' measurements stacked in their order (the rows of :func:`stacked_h`)."""
    # one part (most steps): its rows as they are, no concatenation
    return parts[0].y if len(parts) == 1 else np.concatenate([p.y for p in parts])


def stacked_h(tethered: model.TetheredHelicopterModel, prediction: Prediction,
              parts: Sequence[MeasurementPart]):
    """
    Return ``h(X, N, u)`` of the stacked rows of ``parts``, each at its own stamp.

    Each part's rows are predicted on the sigma points interpolated to its stamp
    (module notes); the magnetometer's in its tangent plane.
    """
    prior = prediction.prior

    if len(parts) == 1:
        (part,) = parts

        def h(X: np.ndarray, N: np.ndarray, u: object) -> np.ndarray:
            # one sensor (most steps): its rows as they are, without a stacking copy
            Xm = X if part.fraction == 1.0 else prior + part.fraction * (X - prior)
            Y = tethered.h(Xm, N, part.inputs)
            return Y if part.basis is None else part.basis @ Y
    else:
        def h(X: np.ndarray, N: np.ndarray, u: object) -> np.ndarray:
            rows = []
            for part in parts:
                Xm = X if part.fraction == 1.0 else prior + part.fraction * (X - prior)
                Y = tethered.h(Xm, N, part.inputs)
                rows.append(Y if part.basis is None else part.basis @ Y)
            return np.vstack(rows)
    # what the compiled kernel reads to compute the same rows (tethered_ukf.srukf_kernel)
    h.tethered, h.prediction, h.parts = tethered, prediction, parts
    return h
