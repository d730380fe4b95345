"""
Figures like the paper's: Fig. 3 (tether), Fig. 4 (attitude), Fig. 7 (task execution time).

Each estimate panel shows the truth (dashed black), the estimate with the platform motion
known (solid blue) and unknown (dotted red), with the absolute error under it; the
platform events a, b, c are marked. Written as PNG with matplotlib's Agg backend, so no
display is needed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
import os
from pathlib import Path

import matplotlib
import numpy as np

from . import quaternion as quat
from .evaluation import pair_by_stamp
from .replay import ReplayResult

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402,I100  the backend must be chosen first

__all__ = ['experiment_figures', 'replay_figures']

_STYLE = {'known': {'color': 'tab:blue', 'linestyle': '-', 'label': 'estimate, S motion known'},
          'unknown': {'color': 'tab:red', 'linestyle': ':',
                      'label': 'estimate, S motion unknown'},
          'auto': {'color': 'tab:green', 'linestyle': '-', 'label': 'estimate (auto)'}}
_DEG = 180.0 / math.pi


Columns = tuple[np.ndarray, np.ndarray, np.ndarray]


def _series(result: ReplayResult, t0: float, which: str) -> Columns:
    """Return time, estimate and truth columns (paired by stamp) of one variable group."""
    s, truth = result.series, result.truth
    i, j = pair_by_stamp(s.stamp_s, truth.stamp_s)
    if which == 'tether':
        est = s.state[i][:, :3].copy()
        ref = truth.tether[j].copy()
        est[:, :2] *= _DEG
        ref[:, :2] *= _DEG
    else:
        est = s.euler_rad[i] * _DEG
        ref = quat.euler_from_quaternion(truth.quaternion[j].T).T * _DEG
    return s.stamp_s[i] - t0, est, ref


def _figure(results: Mapping[str, ReplayResult], which: str, events_s: Sequence[float],
            title: str) -> plt.Figure:
    labels = (['q_1 [°]', 'q_2 [°]', 'q_3 [m]'] if which == 'tether'
              else ['roll [°]', 'pitch [°]', 'yaw [°]'])
    fig, axes = plt.subplots(6, 1, figsize=(8, 13), sharex=True,
                             gridspec_kw={'height_ratios': [2, 1] * 3})
    t0 = min(r.truth.stamp_s[0] for r in results.values())
    truth_drawn = False
    for mode, result in results.items():
        t, est, ref = _series(result, t0, which)
        err = np.abs(est - ref)
        if which != 'tether':
            err = np.abs((est - ref + 180.0) % 360.0 - 180.0)
        for k in range(3):
            if not truth_drawn:
                axes[2 * k].plot(t, ref[:, k], 'k--', linewidth=1.2, label='truth')
            axes[2 * k].plot(t, est[:, k], linewidth=1.0, **_STYLE[mode])
            axes[2 * k + 1].plot(t, err[:, k], linewidth=0.8, **_STYLE[mode])
        truth_drawn = True
    for k in range(3):
        axes[2 * k].set_ylabel(labels[k])
        unit = labels[k].split('[')[1]
        axes[2 * k + 1].set_ylabel('|error| [' + unit)
        for ax in axes[2 * k:2 * k + 2]:
            ax.grid(True, alpha=0.3)
            for name, te in zip('abc', events_s):
                ax.axvline(te, color='0.5', linewidth=0.6)
                if ax is axes[2 * k]:
                    ax.annotate(name, (te, 0.02), xycoords=('data', 'axes fraction'),
                                fontsize=8, color='0.3')
    axes[0].legend(loc='upper right', fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel('t [s]')
    fig.tight_layout()
    return fig


def _tet_figure(results: Mapping[str, ReplayResult]) -> plt.Figure:
    fig, ax = plt.subplots(figsize=(8, 3.5))
    for mode, result in results.items():
        s = result.series
        t = s.stamp_s - s.stamp_s[0]
        ms = s.step_time_s * 1e3
        full = s.fused_rows('magnetometer') | s.fused_rows('altimeter')
        ax.plot(t[~full], ms[~full], '.', markersize=1.5, color=_STYLE[mode]['color'],
                label=f'{mode}: 100 Hz steps, mean {ms[~full].mean():.2f} ms')
        ax.plot(t[full], ms[full], 'x', markersize=3, color='k' if mode == 'known' else '0.4',
                label=f'{mode}: 10 Hz steps, mean {ms[full].mean():.2f} ms')
    ax.axhline(3.5, color='tab:orange', linewidth=0.8, label='paper: 3.5 ms (100 Hz)')
    ax.axhline(4.2, color='tab:brown', linewidth=0.8, label='paper: 4.2 ms (10 Hz)')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('TET [ms]')
    ax.set_ylim(0, max(5.0, float(np.percentile(np.concatenate(
        [r.series.step_time_s for r in results.values()]) * 1e3, 99.9)) * 1.2))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title('Filter task execution time per step (one BLAS thread)')
    fig.tight_layout()
    return fig


def experiment_figures(results: Mapping[str, ReplayResult], out_dir: str | os.PathLike,
                       events_s: Sequence[float] = (5.0, 15.0, 25.0),
                       prefix: str = '') -> list[Path]:
    """
    Write Figs. 3, 4 and 7 for replays of one bag in one or more platform modes.

    Parameters
    ----------
    results
        Platform mode -> replay (each with truth).
    out_dir
        Directory for the PNG files (created).
    events_s
        Times of the platform events a, b, c from the start of the run, s.
    prefix
        Prepended to the file names.

    Returns
    -------
    list of Path
        The files written.

    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with_truth = {m: r for m, r in results.items() if r.truth is not None and r.series}
    figures = []
    if with_truth:
        figures += [('fig3_tether.png', _figure(with_truth, 'tether', events_s,
                                                'Tether angles q1, q2 and length q3')),
                    ('fig4_attitude.png', _figure(with_truth, 'attitude', events_s,
                                                  'Roll, pitch and yaw (eqs. 54-56)'))]
    timed = {m: r for m, r in results.items() if r.series}
    figures.append(('fig7_tet.png', _tet_figure(timed)))
    for name, fig in figures:
        path = out / (prefix + name)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def replay_figures(result: ReplayResult, out_dir: str | os.PathLike) -> list[Path]:
    """Write the figures of one replay (its own platform mode)."""
    return experiment_figures({result.platform_motion: result}, out_dir)
