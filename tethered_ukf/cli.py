"""
The ``tethered-ukf`` command line: ``tethered-ukf <command> [options]``.

Each command lives in the module that owns its concern and provides
``add_arguments(parser)`` and ``run(args) -> int``; this file only dispatches, so that
adding a command touches no other command.
"""

from __future__ import annotations

import argparse
import importlib
import os
from pathlib import Path
import sys

#: command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    'simulate': ('tethered_ukf.sim.command',
                 'simulate a tethered flight and write a rosbag2 (MCAP) bag'),
    'replay': ('tethered_ukf.commands.replay',
               'run the estimator over a rosbag2 bag and write its estimates'),
    'evaluate': ('tethered_ukf.commands.evaluate',
                 "Monte Carlo over seeds against the paper's Table II"),
    'scenarios': ('tethered_ukf.commands.scenarios',
                  'evaluate experiment 1 made harder, one difficulty at a time, against the '
                  'bound (the README table)'),
    'bench': ('tethered_ukf.bench', "time the filter step and tick, filterpy's UKF on the "
              'same model and the replay; print the figures'),
    'demo': ('tethered_ukf.commands.demo',
             'run sim_node, estimator_node and the recorder live on experiment 1, then score '
             'the estimates against the paper'),
    'latency': ('tethered_ukf.commands.latency',
                "measure the live node's output rate and latency from sensor stamp"),
    'parameters': ('tethered_ukf.commands.parameters',
                   "print a node's parameters (the README's tables) from its schema"),
}


class CommandError(Exception):
    """A user error: printed as one line, exit status 2, no traceback."""


def chosen_command(words: list[str]) -> str | None:
    """Return the command named by the command line ``words``, or None (no or unknown)."""
    for word in words:
        if not word.startswith('-'):
            return word if word in COMMANDS else None
    return None


def _module_exists(module_name: str) -> bool:
    # without importing it (or its package: tethered_ukf.sim's imports scipy)
    path = Path(__file__).resolve().parent.joinpath(*module_name.split('.')[1:])
    return path.with_suffix('.py').is_file() or (path / '__init__.py').is_file()


def build_parser(command: str | None = None, every_command: bool = False
                 ) -> argparse.ArgumentParser:
    """
    Return the parser with one sub-parser per available command.

    Only the module of ``command`` (all of them with ``every_command``) is imported and
    adds its options: the others are listed by their one-line help alone, so that
    ``tethered-ukf --help`` and a usage error import no numpy, scipy or rosbags.

    Abbreviated options are refused (``--plot`` is not taken for ``--plots``): a typo must
    be an error, not a different option.
    """
    parser = argparse.ArgumentParser(
        prog='tethered-ukf', allow_abbrev=False,
        description='SR-UKF attitude and tether-relative position estimation '
                    'for a tethered unmanned helicopter.')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        if not (every_command or name == command):
            if _module_exists(module_name):
                sub.add_parser(name, help=help_text, description=help_text,
                               allow_abbrev=False)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        parser_ = sub.add_parser(name, help=help_text, description=help_text,
                                 allow_abbrev=False)
        module.add_arguments(parser_)
        parser_.set_defaults(run=module.run, parser=parser_)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``tethered-ukf``."""
    words = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(chosen_command(words))
    args, unknown = parser.parse_known_args(words)
    if unknown:
        # argparse leaves a sub-command's unknown options to the top-level parser, which
        # would print its own usage; the user needs the sub-command's, unless the unknown
        # word came before the command's name.
        before = words[:words.index(args.command)]
        owner = parser if any(u in before for u in unknown) else args.parser
        owner.error(f'unrecognized arguments: {" ".join(unknown)}')
    try:
        return int(args.run(args) or 0)
    except CommandError as exc:
        print(f'tethered-ukf {args.command}: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'tethered-ukf {args.command}: interrupted', file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (``... | head``): not an error of ours.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == '__main__':
    # ``python -m tethered_ukf.cli`` is ``python -m tethered_ukf`` (it did nothing before)
    sys.exit(main())
