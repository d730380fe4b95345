"""
Figures of experiment 2 like the paper's Figs. 5 and 6, and the tether's inclination.

Figs. 5 and 6 are the estimates of the flight on the estimate's feedback (platform motion
unknown) against the truth, drawn as :mod:`tethered_ukf.plots` draws Figs. 3 and 4; the
inclination figure shows the true tether's angle from the vertical on each feedback, with
the 1 deg line the settle times are read against. PNG, matplotlib's Agg backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
from pathlib import Path

import numpy as np

from . import plots
from .closed_loop import ClosedLoopResult

__all__ = ['closed_loop_figures']

_FEEDBACK_STYLE = {'estimate': {'color': 'tab:red', 'linestyle': '-',
                                'label': 'flown on the estimate'},
                   'truth': {'color': 'k', 'linestyle': '--', 'label': 'flown on the truth'}}


def _inclination_figure(results: Mapping[str, ClosedLoopResult],
                        events_s: Sequence[float]) -> plots.plt.Figure:
    fig, ax = plots.plt.subplots(figsize=(8, 3.8))
    for feedback, r in results.items():
        v = r.verticality
        ax.plot(r.time_s, np.degrees(r.inclination_rad), linewidth=0.9,
                **{**_FEEDBACK_STYLE[feedback],
                   'label': f'{_FEEDBACK_STYLE[feedback]["label"]}: RMS '
                            f'{v["rms_inclination_deg"]:.2f}°, worst '
                            f'{v["max_inclination_deg"]:.2f}°'})
    ax.axhline(1.0, color='tab:orange', linewidth=0.8, label='1°')
    for name, te in zip('abc', events_s):
        ax.axvline(te, color='0.5', linewidth=0.6)
        ax.annotate(name, (te, 0.92), xycoords=('data', 'axes fraction'), fontsize=8,
                    color='0.3')
    ax.set_xlabel('t [s]')
    ax.set_ylabel('tether from the vertical [°]')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title('Experiment 2: the true tether inclination, platform motion unknown')
    fig.tight_layout()
    return fig


def closed_loop_figures(results: Mapping[str, ClosedLoopResult],
                        out_dir: str | os.PathLike, prefix: str = '',
                        markers: Sequence[plots.Marker] | None = None) -> list[Path]:
    """
    Write Figs. 5 and 6 (if flown on the estimate) and the inclination figure.

    Parameters
    ----------
    results
        Feedback (``estimate``, ``truth``) -> the closed-loop run of one seed.
    out_dir
        Directory for the PNG files (created).
    prefix
        Prepended to the file names.
    markers
        The scenario's moves in words (:func:`tethered_ukf.plots.scenario_markers`) for
        Figs. 5 and 6; None: the platform moves, unnamed.

    Returns
    -------
    list of Path
        The files written.

    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    first = next(iter(results.values()))
    events = first.verticality['move_times_s']
    if markers is None:
        markers = tuple((float(t), 'platform move') for t in events)
    figures = []
    if 'estimate' in results:
        flown = {'unknown': results['estimate'].as_replay_result()}
        figures += [('fig5_tether.png', plots._figure(
                        flown, 'tether', markers,
                        'Experiment 2 on the estimate: tether angles q1, q2 and length q3')),
                    ('fig6_attitude.png', plots._figure(
                        flown, 'attitude', markers,
                        'Experiment 2 on the estimate: roll, pitch and yaw'))]
    figures.append(('fig_tether_inclination.png', _inclination_figure(results, events)))
    written = []
    for name, fig in figures:
        path = out / (prefix + name)
        fig.savefig(path, dpi=110)
        plots.plt.close(fig)
        written.append(path)
    return written
