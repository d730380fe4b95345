"""
``tethered-ukf parameters``: the nodes' parameter tables, generated from their schemas.

The README's parameter tables are this command's output, between the markers
``<!-- parameters:NODE -->`` and ``<!-- /parameters:NODE -->``;
``test/test_parameters_table.py`` checks that they are equal, so the README cannot drift
from :data:`tethered_ukf.config.ESTIMATOR_PARAMS` or
:data:`tethered_ukf.sim.parameters.SIM_PARAMS`.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
import json
from pathlib import Path
import re
from typing import Any

from ..config import CONTROLLER_PARAMS, ESTIMATOR_PARAMS, ParamSpec

__all__ = ['NODES', 'add_arguments', 'markdown_table', 'node_specs', 'replace_tables', 'run']

#: The nodes whose parameters this command lists.
NODES = ('estimator_node', 'sim_node', 'controller_node')


def node_specs(node: str) -> tuple[ParamSpec, ...]:
    """Return the parameter schema of ``estimator_node``, ``sim_node`` or ``controller_node``."""
    if node == 'estimator_node':
        return ESTIMATOR_PARAMS
    if node == 'controller_node':
        return CONTROLLER_PARAMS
    if node == 'sim_node':
        from ..sim.parameters import SIM_PARAMS
        return SIM_PARAMS
    raise ValueError(f'unknown node {node!r}; one of {", ".join(NODES)}')


def _default(spec: ParamSpec) -> str:
    value: Any = spec.default
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_default_item(v) for v in value) + ']'
    return _default_item(value)


def _default_item(value: Any) -> str:
    return f'{value:g}' if isinstance(value, float) else str(value)


def _allowed(spec: ParamSpec) -> str:
    # ParamSpec.allowed() without the kind (its own column) and without the unit (too)
    parts = []
    if spec.choices is not None:
        parts.append(', '.join(f'`{c}`' for c in spec.choices))
    if spec.length is not None:
        parts.append(f'{spec.length} elements')
    if spec.low is not None or spec.high is not None:
        lo = '-inf' if spec.low is None else f'{spec.low:g}'
        hi = 'inf' if spec.high is None else f'{spec.high:g}'
        parts.append(f'[{lo}, {hi}]')
    return '; '.join(parts)


def markdown_table(specs: Iterable[ParamSpec]) -> str:
    """
    Format parameter specs as a Markdown table, in schema order.

    Parameters
    ----------
    specs
        The schema.

    Returns
    -------
    str
        Columns parameter, type, default, unit, allowed, run time (``yes`` when the
        parameter may change while the node runs), description; one row per parameter.

    """
    lines = ['| parameter | type | default | unit | allowed | run time | description |',
             '|---|---|---|---|---|---|---|']
    for spec in specs:
        description = spec.description.replace('|', '\\|')
        lines.append(f'| `{spec.name}` | {spec.kind} | `{_default(spec)}` | {spec.unit} | '
                     f'{_allowed(spec)} | {"" if spec.read_only else "yes"} | '
                     f'{description} |')
    return '\n'.join(lines)


def replace_tables(text: str) -> str:
    """
    Return ``text`` with each node's table between its markers regenerated.

    Parameters
    ----------
    text
        A Markdown document with ``<!-- parameters:NODE -->`` ... ``<!-- /parameters:NODE
        -->`` for some of :data:`NODES`.

    Returns
    -------
    str
        The document with the current tables there.

    Raises
    ------
    ValueError
        A node's markers are missing, or appear more than once.

    """
    for node in NODES:
        pattern = re.compile(rf'(<!-- parameters:{node} -->\n).*?(<!-- /parameters:{node} -->)',
                             re.DOTALL)
        if len(pattern.findall(text)) != 1:
            raise ValueError(f'expected one "<!-- parameters:{node} -->" ... '
                             f'"<!-- /parameters:{node} -->" block')
        table = markdown_table(node_specs(node))
        text = pattern.sub(lambda m: f'{m.group(1)}\n{table}\n\n{m.group(2)}', text)
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``parameters`` options to ``parser``."""
    parser.add_argument('--node', choices=NODES, default='estimator_node',
                        help='whose parameters (default: estimator_node)')
    parser.add_argument('--json', action='store_true',
                        help='print them as JSON (name, type, default, unit, allowed, '
                             'read_only, description) instead of a Markdown table')
    parser.add_argument('--update', metavar='MARKDOWN', default=None,
                        help='rewrite the tables between the parameter markers of this file '
                             '(the README) instead of printing one')


def run(args: argparse.Namespace) -> int:
    """Print the table (or update a file's tables)."""
    if args.update is not None:
        from ..cli import CommandError
        path = Path(args.update)
        try:
            text = path.read_text(encoding='utf-8')
            path.write_text(replace_tables(text), encoding='utf-8')
        except (OSError, ValueError) as exc:
            raise CommandError(f'{path}: {exc}') from None
        return 0
    specs = node_specs(args.node)
    if args.json:
        print(json.dumps([{'name': s.name, 'type': s.kind, 'default': s.default,
                           'unit': s.unit, 'allowed': s.allowed(), 'read_only': s.read_only,
                           'description': s.description} for s in specs], indent=1))
    else:
        print(markdown_table(specs))
    return 0
