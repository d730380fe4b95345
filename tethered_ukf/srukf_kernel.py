"""
The optional compiled kernel of the SR-UKF step: selection, loading and the fallback.

:class:`~tethered_ukf.srukf.SquareRootUKF` has one dispatch point: when its ``kernel``
attribute is set, ``predict``, ``predict_measurement`` and ``update`` first offer the work
to it, and run their numpy code when it declines (returns None). A :class:`Kernel` serves
the tethered model only (``TetheredHelicopterModel.f`` and ``.h``, and the fusion's stacked
``h`` of :func:`tethered_ukf.fusion.stacked_h`); it declines any other ``f`` or ``h``,
any step while it is not loaded yet, and any step whose compiled result says "failed" (a
non-finite ``f``, an impossible downdate, ...), which the numpy path then repeats and
reports with its own error. The estimator's step through its innovation gates
(:meth:`tethered_ukf.gating.InnovationGates.step`) first offers the three phases and the
gates' NIS as one call (:meth:`Kernel.gated_step`): in the live node the Python between
the phases, cold after each 10 ms pause, cost more than the phases themselves. The same
kernel computes an estimate's published covariances
(:meth:`Kernel.published_covariances`: the unscented transform of
:mod:`tethered_ukf.outputs`), the output predictor's per-tick arithmetic
(:meth:`Kernel.follow`) and its step of the mean (:meth:`Kernel.propagate_mean`, after a
decline of ``follow``), declined the same way. The compiled code
(:mod:`tethered_ukf.srukf_numba`, :mod:`tethered_ukf.outputs_numba`) agrees with the numpy
path to rounding (``test/test_srukf_kernel.py``: 1e-10 per step and on the shipped bag;
``test/test_outputs_kernel.py``: 1e-10 per transform), so which path ran is invisible in
the estimates beyond that.

Selection, the ``ukf.kernel`` parameter (``auto``, ``numpy``, ``numba``), overridden by the
environment variable ``TETHERED_UKF_KERNEL`` when it is set: ``numpy`` never loads numba;
``auto`` and ``numba`` load it when it is importable, and fall back to numpy with one
logged line when it is not or when its compile fails (``numba`` logs it as a warning,
``auto`` as information); never a crash.

Loading never blocks the import of the estimator. :func:`kernel_for` starts it in a
background thread, once per process (numba's import 0.4 s; the compile about 6 s the
first time on a machine, then read from numba's cache, stored beside the module or, when
that is read-only, in ``NUMBA_CACHE_DIR`` or the user's cache directory: about 0.4 s).
An offline estimator waits for it before its first step (the same path from the first
estimate to the last, so two runs give the same bits); the node waits at most a bound
and otherwise starts on numpy and switches when the kernel is ready.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import logging
import os
import threading
import time
from typing import Any

import numpy as np

from . import model
from .outputs import _GAMMA as _OUTPUT_GAMMA, _OUTPUT_WC, _OUTPUT_WM
from .srukf import MeasurementPrediction, Prediction, SquareRootUKF

__all__ = ['ENVIRONMENT', 'Kernel', 'MODES', 'describe', 'kernel_for', 'mode_from_environment']

MODES = ('auto', 'numpy', 'numba')
#: Environment variable that overrides the ``ukf.kernel`` parameter.
ENVIRONMENT = 'TETHERED_UKF_KERNEL'

_log = logging.getLogger(__name__)
#: srukf_numba.measure's part kinds and their rows (the magnetometer's without a basis).
_KINDS = {'encoders': 0.0, 'altimeter': 1.0, 'magnetometer': 2.0}
_ROWS = {0.0: 2, 1.0: 1, 2.0: 3}
#: The tangent basis argument of a measurement without one (unread).
_NO_BASIS = np.zeros((2, 3))


def mode_from_environment(mode: str) -> str:
    """Return ``mode`` or the value of ``TETHERED_UKF_KERNEL``; a bad value is an error."""
    value = os.environ.get(ENVIRONMENT) or mode
    if value not in MODES:
        source = ENVIRONMENT if os.environ.get(ENVIRONMENT) else 'ukf.kernel'
        raise ValueError(f'{source} must be one of {", ".join(MODES)}, got {value!r}')
    return value


class Kernel:
    """
    The compiled step, loaded in a background thread (:func:`kernel_for` makes one).

    Attributes
    ----------
    ready
        The compiled code is loaded: the methods serve the tethered model.
    failed
        Why it could not be loaded (then it never serves), or None.
    load_s
        Seconds the load took (import and compile, or read from the cache), once done.
    served, declined
        Phases (predict, predict_measurement, update, or the three in one
        :meth:`gated_step`) and published covariances the compiled code did, and those
        it left to the numpy path although it was loaded (another model, a failed
        result).

    """

    def __init__(self) -> None:
        self.ready = False
        self.failed: str | None = None
        self.load_s: float | None = None
        self.served = 0
        self.declined = 0
        self._code: Any = None
        self._outputs: Any = None
        self._done = threading.Event()
        self._prm: dict[int, tuple[model.ModelParameters, np.ndarray]] = {}
        self._thread = threading.Thread(target=self._load, name='tethered-ukf-kernel',
                                        daemon=True)
        self._thread.start()

    def _load(self) -> None:
        start = time.perf_counter()
        try:
            from . import outputs_numba, srukf_numba
        except Exception as exc:  # noqa: B902 - any failure of an optional compile: numpy
            self.failed = f'{type(exc).__name__}: {exc}'.splitlines()[0][:300]
            # WARNING in both modes: nothing configures this logger, and Python prints
            # nothing below WARNING; a user who installed numba must hear it is unused
            _log.warning('tethered_ukf: the numba kernel is unavailable (%s); the SR-UKF '
                         'runs its numpy path', self.failed)
        else:
            self._code = srukf_numba
            self._outputs = outputs_numba
            self.ready = True
        finally:
            self.load_s = time.perf_counter() - start
            self._done.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait for the load to end (at most ``timeout_s``); return :attr:`ready`."""
        self._done.wait(timeout_s)
        return self.ready

    def _call(self, run: Callable[[], tuple],
              errors: tuple[type[Exception], ...] = (TypeError,)) -> tuple | None:
        """
        Call ``run`` (a compiled call and its arguments); return its results, or None.

        The results less the compiled code's trailing status. None, counted as declined,
        for inputs of a type or shape it refuses (``errors``, raised building the arguments
        or by the compiled signature) and for a nonzero status (a failed result, which the
        numpy path then repeats and reports); counted as served otherwise.
        """
        try:
            *results, status = run()
        except errors:               # an input of another type or shape: numpy does it
            status = -1
        if status != 0:
            self.declined += 1
            return None
        self.served += 1
        return tuple(results)

    # -- inputs -----------------------------------------------------------------------
    def _parameters(self, params: model.ModelParameters) -> np.ndarray:
        cached = self._prm.get(id(params))
        if cached is not None and cached[0] is params:
            return cached[1]
        prm = np.concatenate(([params.com_above_joint_m], params.imu_from_com_m,
                              params.altimeter_from_joint_m, [params.gravity_m_s2],
                              params.earth_field_enu_T))
        self._prm[id(params)] = (params, prm)
        return prm

    @staticmethod
    def _parts(h: Any, u: Any, prediction: Prediction
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
        """
        Return ``(spec, platform_quat, basis, ny)`` for an ``h`` the kernel knows, or None.

        ``spec`` holds ``(kind, fraction, has_basis)`` per part (srukf_numba.measure).
        """
        parts = getattr(h, 'parts', None)
        if parts is not None:        # fusion.stacked_h
            if getattr(h, 'prediction', None) is not prediction:
                return None
            return Kernel._spec(parts)
        if getattr(h, '__func__', None) is model.TetheredHelicopterModel.h:
            mu = getattr(u, 'measurement', u)
            quat, basis = mu.platform_quat, _NO_BASIS
            spec, ny = [], 0
            for kind, present in ((0.0, mu.encoders), (1.0, mu.altimeter),
                                  (2.0, mu.magnetometer)):
                if present:
                    spec += (kind, 1.0, 0.0)
                    ny += _ROWS[kind]
        else:
            return None
        return np.array(spec), quat, basis, ny

    @staticmethod
    def _spec(parts: Sequence[Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
        """``(spec, platform_quat, basis, ny)`` of the fusion's measurement parts, or None."""
        if not parts:
            return None
        quat = parts[0].inputs.platform_quat
        spec, ny, basis = [], 0, _NO_BASIS
        for p in parts:
            if p.inputs.platform_quat is not quat:
                return None
            kind = _KINDS[p.sensor]
            if p.basis is not None:
                if kind != 2.0 or basis is not _NO_BASIS:
                    return None
                basis = p.basis
            spec += (kind, p.fraction, 0.0 if p.basis is None else 1.0)
            ny += _ROWS[kind] if p.basis is None else 2
        return np.array(spec), quat, basis, ny

    def _predict_args(self, ukf: SquareRootUKF, tethered: model.TetheredHelicopterModel,
                      u: Any) -> tuple:
        """Return srukf_numba.predict's arguments: the filter's, the model's and ``u``'s."""
        pu = getattr(u, 'process', u)
        wdot = pu.angular_accel_rad_s2
        return (ukf.x, ukf.S, ukf._chi, ukf.gamma, ukf.Wm, ukf.Wc, ukf._sqrt_wc,
                self._parameters(tethered.params), pu.accel_m_s2, pu.gyro_rad_s,
                pu.gyro_prev_rad_s if wdot is None else wdot, wdot is None,
                pu.platform_velocity_enu_m_s, float(pu.dt_s))

    # -- the three phases (None / False: the numpy path runs) ---------------------------
    def predict(self, ukf: SquareRootUKF, f: Any, u: Any) -> Prediction | None:
        """Time update of the tethered model (eqs. 14-18), or None for another ``f``."""
        if not self.ready:
            return None
        tethered = getattr(f, '__self__', None)
        if getattr(f, '__func__', None) is not model.TetheredHelicopterModel.f:
            self.declined += 1
            return None
        done = self._call(lambda: self._code.predict(*self._predict_args(ukf, tethered, u)))
        if done is None:
            return None
        prior, X, dX, x, S, noise = done
        return _record(Prediction, prior=prior, points=X, deviations=dX, x=x, S=S, noise=noise)

    def predict_measurement(self, ukf: SquareRootUKF, prediction: Prediction, h: Any,
                            u: Any) -> MeasurementPrediction | None:
        """Eqs. 19-23 of the tethered model's ``h`` or the fusion's stacked one, or None."""
        if not self.ready:
            return None
        tethered = getattr(h, 'tethered', None) or getattr(h, '__self__', None)
        spec = (self._parts(h, u, prediction)
                if isinstance(tethered, model.TetheredHelicopterModel) else None)
        if spec is None:
            self.declined += 1
            return None
        parts, quat, basis, ny = spec
        done = self._call(lambda: self._code.measure(
            prediction.points, prediction.prior, prediction.noise, prediction.deviations,
            parts, quat, basis, ny, ukf.Wm, ukf.Wc, ukf._sqrt_wc,
            self._parameters(tethered.params)))
        if done is None:
            return None
        y, Sy, Pxy = done
        mp = _record(MeasurementPrediction, prediction=prediction, y=y, Sy=Sy, Pxy=Pxy)
        # marks it as this kernel's (not a field: dataclasses.replace makes an unmarked one)
        mp.__dict__['_kernel'] = self
        return mp

    def update(self, ukf: SquareRootUKF, mp: MeasurementPrediction, y: np.ndarray) -> bool:
        """Eqs. 24-27 and commit, as ``SquareRootUKF.update``, of a measurement it predicted."""
        if not self.ready:
            return False
        if mp.__dict__.get('_kernel') is not self:
            # another model's measurement (or one the numpy path predicted): numpy commits it
            self.declined += 1
            return False
        if type(y) is not np.ndarray or y.ndim != 1:
            y = np.asarray(y, dtype=float).reshape(-1)
        if y.shape != mp.y.shape:
            self.declined += 1
            return False             # the numpy path raises its error
        pred = mp.prediction
        done = self._call(lambda: self._code.update(pred.x, pred.S, mp.Pxy, mp.Sy, mp.y, y))
        if done is None:
            return False
        x, S, innovation, white = done
        _commit(ukf, x, S, innovation, mp.Sy, mp.y, white)
        return True

    def gated_step(self, ukf: SquareRootUKF, tethered: model.TetheredHelicopterModel,
                   u: Any, parts: Sequence[Any], y: np.ndarray, ends: np.ndarray,
                   gates: np.ndarray) -> tuple[np.ndarray, Prediction | None] | None:
        """
        Step ``tethered`` through its innovation gates in one compiled call.

        The time update (eqs. 14-18), the fusion's stacked ``parts`` predicted (eqs.
        19-23), each part's NIS (its rows ending at ``ends``, judged against ``gates``, 0
        off) and, when no part is beyond its gate, the update and commit of :meth:`update`
        (eqs. 24-27): the same compiled phases as :meth:`predict`,
        :meth:`predict_measurement` and :meth:`update` one after the other.

        Returns ``(nis, prediction)``: ``prediction`` None when the measurement was fused
        and committed, otherwise the time update, uncommitted, for the caller to fuse the
        parts it keeps. None (declined: the phases run one by one) while the code is not
        loaded, for parts it does not know, for ``ends`` and ``gates`` that are not one per
        part ending at the stacked rows' count, and for a failed result.
        """
        if not self.ready:
            return None
        spec = self._spec(parts)
        if spec is None:
            self.declined += 1
            return None
        kinds, quat, basis, ny = spec
        if not (len(ends) == len(gates) == len(parts) and ends[-1] == ny):
            # rows that are not the parts' own: the compiled loop does not check its bounds
            self.declined += 1
            return None
        done = self._call(lambda: self._code.gated_step(
            *self._predict_args(ukf, tethered, u), kinds, quat, basis, ny, y, ends, gates))
        if done is None:
            return None
        prior, X, dX, x_pred, S_pred, noise, y_pred, Sy, _, nis, updated, x, S, innovation, \
            white = done
        if updated:
            _commit(ukf, x, S, innovation, Sy, y_pred, white)
            return nis, None
        return nis, _record(Prediction, prior=prior, points=X, deviations=dX, x=x_pred,
                            S=S_pred, noise=noise)

    # -- the output predictor's step (None: the numpy path runs) -----------------------
    def propagate_mean(self, params: model.ModelParameters, x: np.ndarray,
                       accel_m_s2: np.ndarray, gyro_rad_s: np.ndarray,
                       gyro_prev_rad_s: np.ndarray, platform_velocity_enu_m_s: np.ndarray,
                       dt_s: float) -> np.ndarray | None:
        """
        Return one noise-free process step of ``x`` with its quaternion renormalised, or None.

        ``TetheredHelicopterModel.f_mean`` and the estimator's renormalisation, compiled
        (tethered_ukf.outputs_numba.propagate_mean, equal to rounding); None while the code
        is not loaded, for inputs of another type or shape and for a failed result (a zero
        quaternion, a non-finite state), which the numpy path then repeats and reports.
        """
        if not self.ready:
            return None
        done = self._call(lambda: self._outputs.propagate_mean(
            x, self._parameters(params), accel_m_s2, gyro_rad_s, gyro_prev_rad_s,
            platform_velocity_enu_m_s, dt_s))
        return None if done is None else done[0]

    def follow(self, params: model.ModelParameters, rows: np.ndarray, n: int, old: int,
               shift: np.ndarray, turn: tuple[float, ...], x_horizon: np.ndarray,
               rebuild: bool, steps: list, platform_velocity_enu_m_s: np.ndarray
               ) -> tuple[np.ndarray, int, np.ndarray, np.ndarray, np.ndarray] | None:
        """
        Return the output predictor's chain after one ``follow``, or None (declined).

        The arithmetic of :meth:`tethered_ukf.outputs.OutputPredictor.follow` compiled
        (tethered_ukf.outputs_numba.follow): ``rows`` the chain's ``n`` stored columns,
        ``old`` of them dropped, the horizon's correction (or with ``rebuild`` a new chain
        from ``x_horizon``), and one step of the mean per ``(previous, imu)`` pair of
        ``steps``. Returns ``(rows, n, shift, turn, x_out)``; None while the code is not
        loaded, for inputs of another type or shape, and for a failed step (the numpy
        path then repeats it and reports).
        """
        if not self.ready:
            return None
        k = len(steps)
        try:
            if k == 1:
                # one new sample (every tick but late ones): its arrays as (1, 3) views
                previous, imu = steps[0]
                accel = np.asarray(imu.accel_m_s2, dtype=float).reshape(1, 3)
                gyro = np.asarray(imu.gyro_rad_s, dtype=float).reshape(1, 3)
                gyro_prev = np.asarray(previous.gyro_rad_s, dtype=float).reshape(1, 3)
                dt = np.array((imu.stamp_s - previous.stamp_s,))
            else:
                accel = np.array([imu.accel_m_s2 for _, imu in steps],
                                 dtype=float).reshape(k, 3)
                gyro = np.array([imu.gyro_rad_s for _, imu in steps], dtype=float).reshape(k, 3)
                gyro_prev = np.array([p.gyro_rad_s for p, _ in steps],
                                     dtype=float).reshape(k, 3)
                dt = np.array([imu.stamp_s - p.stamp_s for p, imu in steps], dtype=float)
        except (TypeError, ValueError):   # samples of another type or shape: numpy does it
            self.declined += 1
            return None
        return self._call(lambda: self._outputs.follow(
            rows, n, old, shift, np.array(turn, dtype=float), x_horizon, rebuild, accel, gyro,
            gyro_prev, dt, platform_velocity_enu_m_s, self._parameters(params)),
            (TypeError, ValueError))

    # -- the published covariances (None: the numpy path runs) -------------------------
    def published_covariances(self, x_horizon: np.ndarray, S: np.ndarray,
                              com_above_joint_m: float, gyro_noise_rms_rad_s: float
                              ) -> tuple[np.ndarray, np.ndarray] | None:
        """
        Return the pose and twist covariances of :mod:`tethered_ukf.outputs`, or None.

        The unscented transform of that module's notes (tethered_ukf.outputs_numba); None
        while the code is not loaded, for another shape and for a failed result (a zero
        quaternion, non-finite covariances), which the numpy path then repeats.
        """
        if not self.ready:
            return None
        if x_horizon.shape != (model.NX,) or S.shape != (model.NX, model.NX):
            self.declined += 1       # the compiled loops assume these sizes
            return None
        return self._call(lambda: self._outputs.published_covariances(
            x_horizon, S, float(com_above_joint_m), float(gyro_noise_rms_rad_s),
            _OUTPUT_GAMMA, _OUTPUT_WM, _OUTPUT_WC))


def _commit(ukf: SquareRootUKF, x: np.ndarray, S: np.ndarray, innovation: np.ndarray,
            Sy: np.ndarray, y_pred: np.ndarray, white: np.ndarray) -> None:
    """Commit a measurement update as ``SquareRootUKF.update`` does (``white = Sy^-1 e``)."""
    ukf._x, ukf._S = x, S
    ukf.innovation, ukf.Sy, ukf.y_predicted = innovation, Sy, y_pred
    ukf._white, ukf._white_of = white, innovation


def _record(cls: type, **fields: Any) -> Any:
    """
    Return a frozen dataclass ``cls(**fields)`` without its ``__init__``.

    The fields are the compiled code's fresh arrays, of the right types by construction;
    the frozen ``__init__`` (one ``object.__setattr__`` a field) cost 1.4 us of a 30 us step.
    """
    record = object.__new__(cls)
    record.__dict__.update(fields)
    return record


#: The process's one kernel, made when a mode first asks for it.
_KERNEL: Kernel | None = None
_LOCK = threading.Lock()


def kernel_for(mode: str) -> Kernel | None:
    """
    Return the process's kernel for ``mode`` (``ukf.kernel``), or None for ``numpy``.

    The environment variable ``TETHERED_UKF_KERNEL`` overrides ``mode``. The first call
    starts the load in a background thread; every later one returns the same kernel.
    """
    mode = mode_from_environment(mode)
    if mode == 'numpy':
        return None
    global _KERNEL
    with _LOCK:
        if _KERNEL is None:
            _KERNEL = Kernel()          # auto and numba load the same code, warn alike
    return _KERNEL


def describe(kernel: Kernel | None) -> str:
    """Return which path the SR-UKF step takes, in words (a node's start-up line)."""
    if kernel is None:
        return 'numpy (ukf.kernel numpy)'
    if kernel.ready:
        return f'numba kernel (loaded in {kernel.load_s:.2f} s)'
    if kernel.failed is not None:
        return f'numpy (the numba kernel is unavailable: {kernel.failed})'
    return ("numpy until the numba kernel is loaded (in the background: numba's cache, "
            'or a compile on its first use on this machine)')
