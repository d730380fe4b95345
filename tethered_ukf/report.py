"""
Scoring a replay and printing it: RMS errors beside the paper's Table II, NEES, NIS.

:func:`score` turns a :class:`tethered_ukf.replay.ReplayResult` into a plain dict (the
``--json`` output); :func:`format_table` prints one or more of them against the paper.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .evaluation import nees, nees_band, nis_by_sensor, PAPER_TABLE_II, rms_errors, RMS_KEYS
from .integrity import LEVELS
from .replay import ReplayResult

__all__ = ['COLUMN_LABELS', 'NEES_LEGEND', 'TABLE_LEGEND', 'format_table', 'plural', 'score']

#: The last line of :func:`format_table`: what its mark means.
TABLE_LEGEND = "* above the paper's value (Table II, same platform mode)"

#: Printed under NEES figures: which side of the band means what.
NEES_LEGEND = ('NEES below the band: conservative (covariance larger than the error); '
               'above: overconfident (covariance smaller than the error)')

COLUMN_LABELS = {'q1_deg': 'q1 [deg]', 'q2_deg': 'q2 [deg]', 'q3_m': 'q3 [m]',
                 'roll_deg': 'roll [deg]', 'pitch_deg': 'pitch [deg]', 'yaw_deg': 'yaw [deg]'}


def score(result: ReplayResult) -> dict[str, Any]:
    """
    Summarise a replay: counts, speed, timing and, with truth, RMS errors and NEES.

    Returns
    -------
    dict
        JSON-ready: ``estimates``, ``platform_motion``, ``speed``, ``step_time_ms``,
        ``nis`` (per sensor), ``rejected``, ``resets``, ``frame_id_mismatches`` (per
        sensor), ``measured_noise`` (noise.adaptive: the noise the streams showed, by
        ``noise.*`` name and in its units), ``health`` (the fraction of
        estimates at each level and the estimates per reason) and, when the bag had truth,
        ``rms`` (keys of Table II) and ``nees`` (``mean``, ``band95`` for one run).

    """
    series = result.series
    out: dict[str, Any] = {
        'estimates': result.count,
        'platform_motion': result.platform_motion,
        'data_s': round(result.data_s, 3),
        'wall_s': round(result.wall_s, 3),
        'speed': round(result.speed, 2),
        'rejected': {f'{s}: {r}': n for (s, r), n in sorted(result.rejected.items())},
        'resets': int(result.counts.get('resets', 0)),
        # Input messages whose frame_id is not the configured frames.<sensor> (mounting).
        'frame_id_mismatches': {k.split('.', 1)[1]: int(n) for k, n in
                                sorted(result.counts.items())
                                if k.startswith('frame_id_mismatch.')},
        'events': [f'{e.stamp_s:.2f} s {e.level}: {e.message}' for e in result.events],
    }
    if result.measured_noise is not None:
        out['measured_noise'] = dict(result.measured_noise)
    if series is None:
        return out
    ms = series.step_time_s * 1e3
    out['step_time_ms'] = {'mean': float(ms.mean()), 'p99': float(np.percentile(ms, 99)),
                           'max': float(ms.max())}
    out['nis'] = nis_by_sensor(series)
    if series.health is not None:
        # The integrity monitor's verdicts (the node's /diagnostics reports the same).
        fractions = np.bincount(series.health, minlength=len(LEVELS)) / len(series.health)
        out['health'] = {level: round(float(f), 4) for level, f in zip(LEVELS, fractions)}
        out['health']['reasons'] = dict(sorted(series.health_reasons.items(),
                                               key=lambda kv: -kv[1])[:10])
    if result.truth is not None:
        out['rms'] = rms_errors(series, result.truth)
        _, values = nees(series, result.truth)
        out['nees'] = {'mean': float(values.mean()), 'band95': list(nees_band(1))}
    return out


def plural(count: int, noun: str) -> str:
    """Return ``'1 seed'``, ``'2 seeds'``: the count and the noun, plural unless one."""
    return f'{count} {noun}' + ('' if count == 1 else 's')


def _cell(value: Any) -> str:
    if isinstance(value, Mapping):
        # A standard deviation over a single seed says nothing: show the value alone.
        if len(value.get('per_seed', (0, 0))) < 2:
            return f'{value["mean"]:.4f}'
        return f'{value["mean"]:.4f} ± {value["std"]:.4f}'
    return f'{value:.4f}'


def format_table(rows: Sequence[tuple[str, str, Mapping[str, Any]]],
                 paper_table: Mapping[str, Mapping[str, float]] = PAPER_TABLE_II,
                 table_name: str = 'Table II') -> str:
    """
    Format RMS rows beside the paper's Table II row of the same platform mode.

    Parameters
    ----------
    rows
        ``(label, mode, rms)``: ``mode`` is ``known`` or ``unknown``; ``rms`` maps the keys
        of Table II to numbers, or to ``{'mean', 'std', 'per_seed'}`` for Monte Carlo
        results (``± std`` is shown only over two seeds or more).
    paper_table, table_name
        The paper's table to compare with, by mode, and its name (experiment 2:
        :data:`~tethered_ukf.evaluation.PAPER_TABLE_III`, ``'Table III'``).

    Returns
    -------
    str
        A text table; a cell above the paper's value is marked with ``*``, and the last
        line, :data:`TABLE_LEGEND`, says so.

    """
    width = max(19, max((len(_cell(r[2][k])) for r in rows for k in RMS_KEYS), default=0) + 1)
    head = f'{"":28}' + ''.join(f'{COLUMN_LABELS[k]:>{width}}' for k in RMS_KEYS)
    lines = [head]
    for label, mode, rms in rows:
        paper = paper_table.get(mode)
        cells = []
        for k in RMS_KEYS:
            value = rms[k]
            mean = value['mean'] if isinstance(value, Mapping) else value
            mark = '*' if paper is not None and mean > paper[k] else ' '
            cells.append(f'{_cell(value) + mark:>{width}}')
        lines.append(f'{label:28}' + ''.join(cells))
        if paper is not None:
            lines.append(f'{"  paper, " + table_name + " (" + mode + ")":28}'
                         + ''.join(f'{paper[k]:>{width - 1}.4f} ' for k in RMS_KEYS))
    lines.append(TABLE_LEGEND.replace('Table II', table_name))
    return '\n'.join(lines)
