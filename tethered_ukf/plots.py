"""
Figures: the paper's Figs. 3, 4 and 7, and what any replay, with or without truth, shows.

Experiment figures (:func:`experiment_figures`, a bag with the simulator's truth): each
variable has a panel with the truth (dashed black) and the estimates with the platform
motion known (thin blue, drawn on top) and unknown (wide orange, under it), and a panel
with each estimate's signed error inside its own ±3σ envelope (the filter's standard
deviations, shaded). The platform moves are marked by letters explained in the legend.

Replay figures (:func:`replay_figures`, any bag): the estimates with their ±3σ bands
(tether angles and length, attitude, velocity, biases; the truth dashed when the bag has
it), and the NIS of each sensor over time against its χ² bounds with the estimates'
health levels, the events and the rejections. Written as PNG with matplotlib's Agg
backend, so no display is needed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
import os
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
# chi² quantiles from scipy.special: scipy.stats costs a replay 0.8 s of imports
from scipy.special import chdtri

from . import model
from . import quaternion as quat
from .evaluation import EstimateSeries, pair_by_stamp, SENSORS
from .fusion import MEASUREMENT_ROWS
from .integrity import LEVELS
from .replay import ReplayResult
from .report import plural

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402,I100  the backend must be chosen first

__all__ = ['EXPERIMENT1_MARKERS', 'experiment_figures', 'replay_figures', 'scenario_markers']

_STYLE = {'known': {'color': 'tab:blue', 'linestyle': '-', 'linewidth': 0.9, 'zorder': 3,
                    'label': 'estimate, platform motion known'},
          'unknown': {'color': 'tab:orange', 'linestyle': '-', 'linewidth': 2.2, 'alpha': 0.75,
                      'zorder': 2, 'label': 'estimate, platform motion unknown'},
          'auto': {'color': 'tab:green', 'linestyle': '-', 'linewidth': 0.9, 'zorder': 3,
                   'label': 'estimate, platform motion auto'}}
_DEG = 180.0 / math.pi

#: A platform move: its start from the beginning of the run (s) and what it is.
Marker = tuple[float, str]

#: The moves of experiment 1 (config/experiment1.yaml).
EXPERIMENT1_MARKERS: tuple[Marker, ...] = (
    (5.0, 'platform 2 m east, helicopter yaw to +10°'),
    (15.0, 'platform 2 m north, helicopter yaw to -10°'),
    (25.0, 'platform 2 m up'))

_TETHER_LABELS = ('$q_1$ [°]', '$q_2$ [°]', '$q_3$ [m]')
_ATTITUDE_LABELS = ('roll [°]', 'pitch [°]', 'yaw [°]')


def scenario_markers(values: Mapping[str, Any]) -> tuple[Marker, ...]:
    """
    Return the platform moves and yaw changes of a scenario, in words.

    Parameters
    ----------
    values
        A scenario's parameters
        (:func:`tethered_ukf.sim.parameters.load_scenario_parameters`).

    Returns
    -------
    tuple of (float, str)
        One marker per distinct start time, s from the start of the run.

    """
    words: dict[float, list[str]] = {}
    offsets = values.get('platform.step_offsets_m', [])
    for k, t in enumerate(values.get('platform.step_times_s', [])):
        d = offsets[3 * k:3 * k + 3]
        parts = [f'{abs(v):g} m {name[v < 0]}' for v, name in
                 zip(d, (('east', 'west'), ('north', 'south'), ('up', 'down'))) if v]
        words.setdefault(float(t), []).append('platform ' + (', '.join(parts) or 'move'))
    yaw = values.get('yaw_reference.values_deg', [])
    for t, v in zip(values.get('yaw_reference.times_s', []), yaw):
        words.setdefault(float(t), []).append(f'helicopter yaw to {v:+g}°')
    return tuple((t, ', '.join(w)) for t, w in sorted(words.items()))


def _mark(axes: Sequence[plt.Axes], markers: Sequence[Marker], legend_ax: plt.Axes) -> None:
    """Draw the markers as labelled vertical lines, explained in ``legend_ax``'s legend."""
    for k, (t, text) in enumerate(markers):
        letter = chr(ord('a') + k)
        for ax in axes:
            ax.axvline(t, color='0.45', linewidth=0.7, linestyle='-.', zorder=1)
            ax.annotate(letter, (t, 0.97), xycoords=('data', 'axes fraction'), ha='left',
                        va='top', fontsize=8, color='0.25', xytext=(2, 0),
                        textcoords='offset points')
        # An invisible line carries the explanation into the legend.
        legend_ax.plot([], [], color='0.45', linewidth=0.7, linestyle='-.',
                       label=f'{letter}: {text} (at {t:g} s)')


def _errors(result: ReplayResult, t0: float, which: str) -> tuple[np.ndarray, ...]:
    """Return time, estimate, truth, signed error and sigma (display units) of a group."""
    s, truth = result.series, result.truth
    i, j = pair_by_stamp(s.stamp_s, truth.stamp_s)
    if which == 'tether':
        scale = np.array([_DEG, _DEG, 1.0])
        est = s.state[i][:, model.P] * scale
        ref = truth.tether[j] * scale
        err = est - ref
        sigma = np.sqrt(s.variance[i][:, model.P]) * scale
    else:
        est = s.euler_rad[i] * _DEG
        ref = quat.euler_from_quaternion(truth.quaternion[j].T).T * _DEG
        err = (est - ref + 180.0) % 360.0 - 180.0
        sigma = (s.euler_std_rad[i] * _DEG if s.euler_std_rad is not None
                 else np.full_like(est, np.nan))
    return s.stamp_s[i] - t0, est, ref, err, sigma


def _figure(results: Mapping[str, ReplayResult], which: str, markers: Sequence[Marker],
            title: str) -> plt.Figure:
    labels = _TETHER_LABELS if which == 'tether' else _ATTITUDE_LABELS
    fig, axes = plt.subplots(6, 1, figsize=(8.5, 14), sharex=True,
                             gridspec_kw={'height_ratios': [2, 1.3] * 3})
    t0 = min(r.truth.stamp_s[0] for r in results.values())
    # Unknown first, so that the known estimate is drawn over it.
    order = sorted(results, key=lambda m: m != 'unknown')
    truth_drawn = False
    for mode in order:
        t, est, ref, err, sigma = _errors(results[mode], t0, which)
        style = _STYLE[mode]
        for k in range(3):
            top, bottom = axes[2 * k], axes[2 * k + 1]
            if not truth_drawn:
                top.plot(t, ref[:, k], 'k--', linewidth=1.1, label='truth', zorder=4)
            top.plot(t, est[:, k], **style)
            bottom.fill_between(t, -3 * sigma[:, k], 3 * sigma[:, k], color=style['color'],
                                alpha=0.18, linewidth=0, zorder=1,
                                label=f'±3σ, platform motion {mode}')
            bottom.plot(t, err[:, k], **{**style, 'label': f'error, platform motion {mode}',
                                         'linewidth': min(style['linewidth'], 1.6)})
        truth_drawn = True
    for k in range(3):
        axes[2 * k].set_ylabel(labels[k])
        name, unit = labels[k].split(' [')
        axes[2 * k + 1].set_ylabel(f'{name} error [{unit}')
        axes[2 * k + 1].axhline(0.0, color='k', linewidth=0.5)
        # the envelope of the first seconds (initial sigma) would flatten the rest
        _limit_to_settled(axes[2 * k + 1], results, which, k, t0)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    _mark(axes, markers, axes[0])
    axes[0].legend(loc='upper left', fontsize=7, framealpha=0.9)
    axes[1].legend(loc='lower left', fontsize=7, ncol=2, framealpha=0.9)
    axes[0].set_title(title)
    axes[-1].set_xlabel('t [s]')
    fig.tight_layout()
    return fig


def _limit_to_settled(ax: plt.Axes, results: Mapping[str, ReplayResult], which: str, k: int,
                      t0: float) -> None:
    """Scale an error panel to its errors and envelopes after the first 3 s."""
    extent = 0.0
    for result in results.values():
        t, _, _, err, sigma = _errors(result, t0, which)
        late = t > t[0] + 3.0
        if late.any():
            values = np.concatenate((np.abs(err[late, k]), 3 * sigma[late, k]))
            values = values[np.isfinite(values)]
            if len(values):
                extent = max(extent, float(values.max()))
    if extent > 0:
        ax.set_ylim(-1.15 * extent, 1.15 * extent)


def _tet_figure(results: Mapping[str, ReplayResult]) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for mode, result in results.items():
        s = result.series
        t = s.stamp_s - s.stamp_s[0]
        ms = s.step_time_s * 1e3
        full = s.fused_rows('magnetometer') | s.fused_rows('altimeter')
        color = _STYLE.get(mode, _STYLE['auto'])['color']
        ax.plot(t[~full], ms[~full], '.', markersize=1.5, color=color,
                label=f'platform motion {mode}: 100 Hz steps, mean {ms[~full].mean():.2f} ms')
        if full.any():
            ax.plot(t[full], ms[full], 'x', markersize=3, color='k' if mode == 'known' else '0.4',
                    label=f'platform motion {mode}: 10 Hz steps, mean {ms[full].mean():.2f} ms')
    ax.axhline(3.5, color='tab:red', linewidth=0.8, label='paper: 3.5 ms (100 Hz)')
    ax.axhline(4.2, color='tab:brown', linewidth=0.8, label='paper: 4.2 ms (10 Hz)')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('task execution time [ms]')
    ax.set_ylim(0, max(5.0, float(np.percentile(np.concatenate(
        [r.series.step_time_s for r in results.values()]) * 1e3, 99.9)) * 1.2))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title('Filter task execution time per step (one BLAS thread)')
    fig.tight_layout()
    return fig


def experiment_figures(results: Mapping[str, ReplayResult], out_dir: str | os.PathLike,
                       markers: Sequence[Marker] = EXPERIMENT1_MARKERS,
                       prefix: str = '') -> list[Path]:
    """
    Write Figs. 3, 4 and 7 for replays of one bag in one or more platform modes.

    Parameters
    ----------
    results
        Platform mode -> replay. Figs. 3 and 4 need the bag's truth; without it only
        Fig. 7 is written.
    out_dir
        Directory for the PNG files (created).
    markers
        The platform moves: start from the beginning of the run (s) and words.
    prefix
        Prepended to the file names.

    Returns
    -------
    list of Path
        The files written.

    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with_truth = {m: r for m, r in results.items() if r.truth is not None and r.series}
    figures = []
    if with_truth:
        figures += [('fig3_tether.png', _figure(
                        with_truth, 'tether', markers,
                        'Tether angles $q_1$, $q_2$ and length $q_3$: estimates and errors')),
                    ('fig4_attitude.png', _figure(
                        with_truth, 'attitude', markers,
                        'Roll, pitch and yaw (eqs. 54-56): estimates and errors'))]
    timed = {m: r for m, r in results.items() if r.series}
    if timed:
        figures.append(('fig7_tet.png', _tet_figure(timed)))
    return _save(figures, out, prefix)


def _save(figures: Sequence[tuple[str, plt.Figure]], out: Path, prefix: str) -> list[Path]:
    written = []
    for name, fig in figures:
        path = out / (prefix + name)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


# -- any replay -------------------------------------------------------------------------

#: Panels of the estimates figure: title, state rows, scale to display units, unit, labels.
_PANELS = (
    ('tether angle $q_1$', [0], _DEG, '°', None),
    ('tether angle $q_2$', [1], _DEG, '°', None),
    ('tether length $q_3$', [2], 1.0, 'm', None),
    ('roll', 'euler0', _DEG, '°', None),
    ('pitch', 'euler1', _DEG, '°', None),
    ('yaw', 'euler2', _DEG, '°', None),
    ('velocity of HO, ENU', [3, 4, 5], 1.0, 'm/s', ('$v_E$', '$v_N$', '$v_U$')),
    ('accelerometer bias', [10, 11, 12], 1.0, 'm/s²', ('$b_{a,x}$', '$b_{a,y}$', '$b_{a,z}$')),
    ('gyroscope bias', [13, 14, 15], _DEG, '°/s', ('$b_{g,x}$', '$b_{g,y}$', '$b_{g,z}$')),
    ('magnetometer bias', [16, 17, 18], 1e6, 'µT', ('$b_{m,x}$', '$b_{m,y}$', '$b_{m,z}$')),
)
_AXIS_COLORS = ('tab:blue', 'tab:orange', 'tab:green')


def _truth_columns(result: ReplayResult, t0: float) -> dict[str, Any] | None:
    """Return the truth, state-shaped with Euler angles, at the truth stamps, or None."""
    truth = result.truth
    if truth is None:
        return None
    state = np.full((len(truth.stamp_s), model.NX), np.nan)
    state[:, model.P] = truth.tether
    state[:, model.V] = truth.velocity_enu_m_s
    state[:, model.Q] = truth.quaternion
    state[:, 10:19] = truth.biases
    euler = quat.euler_from_quaternion(truth.quaternion.T).T
    return {'t': truth.stamp_s - t0, 'state': state, 'euler': euler}


def _estimates_figure(result: ReplayResult, title: str) -> plt.Figure:
    s: EstimateSeries = result.series
    t0 = s.stamp_s[0]
    t = s.stamp_s - t0
    truth = _truth_columns(result, t0)
    fig, axes = plt.subplots(4, 3, figsize=(13, 11), sharex=True)
    cells = list(axes.flat)
    for ax, (name, rows, scale, unit, labels) in zip(cells, _PANELS):
        if isinstance(rows, str):            # an Euler angle: its own sigma
            k = int(rows[-1])
            values = [s.euler_rad[:, k] * scale]
            sigmas = [s.euler_std_rad[:, k] * scale if s.euler_std_rad is not None
                      else np.full(len(t), np.nan)]
            refs = [truth['euler'][:, k] * scale] if truth else [None]
            if k == 2:      # yaw wraps at ±180°: unwrap, so the band does not jump
                values = [np.unwrap(values[0], period=360.0)]
                if truth:
                    refs = [np.unwrap(refs[0], period=360.0)]
        else:
            values = [s.state[:, r] * scale for r in rows]
            sigmas = [np.sqrt(s.variance[:, r]) * scale for r in rows]
            refs = [truth['state'][:, r] * scale if truth else None for r in rows]
        for n, (v, sig, ref) in enumerate(zip(values, sigmas, refs)):
            color = _AXIS_COLORS[n] if labels else 'tab:blue'
            label = labels[n] if labels else 'estimate'
            ax.fill_between(t, v - 3 * sig, v + 3 * sig, color=color, alpha=0.2, linewidth=0,
                            label=None if labels else '±3σ')
            ax.plot(t, v, color=color, linewidth=0.9, label=label)
            if ref is not None:
                ax.plot(truth['t'], ref, color='k' if not labels else color, linestyle='--',
                        linewidth=0.8, label=None if labels else 'truth')
        ax.set_title(f'{name} [{unit}]', fontsize=9)
        ax.grid(True, alpha=0.3)
        if labels or ax is cells[0]:
            ax.legend(fontsize=7, loc='best')
    for ax in cells[len(_PANELS):]:
        ax.set_visible(False)
    # the last visible row takes the time label
    for ax in axes[-1]:
        ax.set_xlabel('t [s]')
    axes[-1][0].tick_params(labelbottom=True)
    fig.suptitle(title + ('' if truth else ' (no truth in this bag)')
                 + ': estimates with their ±3σ bands', fontsize=10)
    fig.tight_layout()
    return fig


def _running_mean(t: np.ndarray, values: np.ndarray, window_s: float) -> np.ndarray:
    """Mean of ``values`` over the ``window_s`` up to each sample (``t`` increasing)."""
    c = np.concatenate(([0.0], np.cumsum(values)))
    start = np.searchsorted(t, t - window_s, side='right')
    n = np.arange(1, len(t) + 1) - start
    return (c[1:] - c[start]) / np.maximum(n, 1)


def _nis_figure(result: ReplayResult, window_s: float, nis_warn: float,
                nis_error: float, title: str) -> plt.Figure:
    s: EstimateSeries = result.series
    t0 = s.stamp_s[0]
    t = s.stamp_s - t0
    fig, axes = plt.subplots(len(SENSORS) + 1, 1, figsize=(9, 11), sharex=True,
                             gridspec_kw={'height_ratios': [1.4] * len(SENSORS) + [1.2]})
    for ax, sensor in zip(axes, SENSORS):
        dof = MEASUREMENT_ROWS[sensor]
        rows = s.fused_rows(sensor)
        ax.set_title(f'{sensor}: NIS of each fused measurement '
                     f'({plural(dof, "degree")} of freedom)', fontsize=9)
        if not rows.any():
            ax.text(0.5, 0.5, f'no {sensor} measurement fused', transform=ax.transAxes,
                    ha='center', va='center')
            continue
        tt, nis = t[rows], s.nis[rows, SENSORS.index(sensor)]
        lo, hi = chdtri(dof, [0.975, 0.025])    # the 2.5 % and 97.5 % quantiles
        ax.plot(tt, nis, '.', markersize=1.5, color='tab:blue', label='NIS, one measurement')
        ax.plot(tt, _running_mean(tt, nis, window_s), color='tab:red', linewidth=1.0,
                label=f'mean over {window_s:g} s (mean of the run {nis.mean():.2f})')
        ax.axhline(dof, color='k', linewidth=0.8, label=f'expected mean: {dof}')
        ax.axhspan(lo, hi, color='tab:green', alpha=0.12,
                   label=f'95 % of χ²({dof}): [{lo:.2g}, {hi:.2g}]')
        ax.axhline(nis_warn * dof, color='tab:orange', linewidth=0.8, linestyle='--',
                   label=f'WARN: {window_s:g} s mean above {nis_warn * dof:g}')
        ax.axhline(nis_error * dof, color='tab:red', linewidth=0.8, linestyle='--',
                   label=f'ERROR: {window_s:g} s mean above {nis_error * dof:g}')
        ax.set_yscale('log')
        ax.set_ylim(max(min(lo, float(np.nanmin(nis[nis > 0])) if (nis > 0).any() else lo)
                        / 2, 1e-4), max(hi, float(np.nanmax(nis)), nis_error * dof) * 2)
        ax.set_ylabel('NIS')
        ax.grid(True, alpha=0.3, which='both')
        ax.legend(fontsize=6.5, loc='upper right', ncol=2, framealpha=0.9)
    ax = axes[-1]
    if s.health is not None:
        ax.step(t, s.health, where='post', color='k', linewidth=0.9, label='health')
        fractions = np.bincount(s.health, minlength=len(LEVELS)) / len(s.health)
        ax.set_title('health of each estimate: ' + ', '.join(
            f'{level.upper()} {100 * f:.1f} %' for level, f in zip(LEVELS, fractions)),
            fontsize=9)
    ax.set_yticks(range(len(LEVELS)), [level.upper() for level in LEVELS])
    ax.set_ylim(-0.3, len(LEVELS) - 0.7)
    colors = {'info': 'tab:blue', 'warn': 'tab:orange', 'error': 'tab:red'}
    for n, e in enumerate(result.events[:12], start=1):
        te = e.stamp_s - t0
        for a in axes:
            a.axvline(te, color=colors.get(e.level, '0.5'), linewidth=0.7, linestyle=':')
        ax.annotate(str(n), (te, 0.95), xycoords=('data', 'axes fraction'), fontsize=7,
                    va='top', xytext=(2, 0), textcoords='offset points')
        ax.plot([], [], color=colors.get(e.level, '0.5'), linestyle=':',
                label=f'{n}: {te:.2f} s {e.level}: {_short(e.message)}')
    if len(result.events) > 12:
        ax.plot([], [], ' ', label=f'... and {len(result.events) - 12} more events')
    rejected = sorted(result.rejected.items(), key=lambda kv: -kv[1])
    text = ('rejected samples (counted, not timed): ' + ', '.join(
        f'{sensor} {reason} x{n}' for (sensor, reason), n in rejected[:6])
        if rejected else 'no rejected sample')
    ax.text(0.01, 0.04, _short(text, 150), transform=ax.transAxes, fontsize=7,
            bbox={'facecolor': 'white', 'alpha': 0.85, 'edgecolor': '0.7'})
    ax.legend(fontsize=6.5, loc='center right', framealpha=0.9)
    ax.grid(True, alpha=0.3)
    ax.set_xlabel('t [s]')
    fig.suptitle(title + ': innovations, health and events', fontsize=10)
    fig.tight_layout()
    return fig


def _short(text: str, limit: int = 70) -> str:
    return text if len(text) <= limit else text[:limit - 3] + '...'


def replay_figures(result: ReplayResult, out_dir: str | os.PathLike,
                   integrity: Mapping[str, float] | None = None) -> list[Path]:
    """
    Write the figures of one replay: estimates, NIS and health, timing, errors with truth.

    Parameters
    ----------
    result
        A replay with estimates (truth optional), made with its sigmas (the default
        ``keep_sigmas=True``): the figures draw ±3σ bands.
    out_dir
        Directory for the PNG files (created).
    integrity
        ``window_s``, ``nis_warn``, ``nis_error`` of the integrity monitor (default the
        built-in 1 s, 3, 10): the NIS panels draw its WARN and ERROR thresholds.

    Returns
    -------
    list of Path
        ``replay_estimates.png``, ``replay_nis.png``, then the experiment figures
        (:func:`experiment_figures`: Figs. 3 and 4 only when the bag has truth).

    Raises
    ------
    ValueError
        The replay kept no sigmas (``keep_sigmas=False``).

    """
    if result.series is not None and result.series.variance is None:
        raise ValueError('this replay kept no sigmas for the ±3σ bands: replay it with '
                         'keep_sigmas=True (tethered-ukf replay --plots does)')
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if result.series is None:
        return []
    i = {'window_s': 1.0, 'nis_warn': 3.0, 'nis_error': 10.0, **(integrity or {})}
    title = f'replay, platform motion {result.platform_motion}'
    written = _save([('replay_estimates.png', _estimates_figure(result, title)),
                     ('replay_nis.png', _nis_figure(result, i['window_s'], i['nis_warn'],
                                                    i['nis_error'], title))], out, '')
    return written + experiment_figures({result.platform_motion: result}, out, markers=())
