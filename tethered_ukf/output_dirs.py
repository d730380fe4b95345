"""
Output directories that never destroy a user's data.

Every command that writes a bag (``tethered-ukf simulate``, ``tethered-ukf replay``)
calls :func:`prepare_output` before it does any work. ``--force`` replaces an existing
directory only when it is provably a bag that the same command of this package wrote:

* it holds a ``metadata.yaml`` whose ``custom_data`` says which of our commands wrote it
  (:data:`WRITER_KEY`, or the keys that older versions wrote), and that command is the
  one asking;
* it holds nothing but that ``metadata.yaml`` and the storage files it lists (a user's
  ``flight_log.txt`` beside them makes it not ours to delete);
* it is not, does not contain and is not inside any of the command's inputs (``replay BAG
  --out BAG --force`` once deleted its own input).

Anything else is refused with a one-line :class:`OutputError` naming the reason. Default
output paths (:func:`default_output`) go beside the input bag's directory, never inside
it; ``.gitignore`` covers them (``*_estimates/``).
"""

from __future__ import annotations

from collections.abc import Iterable
import os
from pathlib import Path
import shutil

import yaml

__all__ = ['LEGACY_WRITER_KEYS', 'OutputError', 'WRITER_KEY', 'bag_directory',
           'default_output', 'prepare_output', 'written_by']

#: ``custom_data`` key of ``metadata.yaml`` naming the command that wrote the bag.
WRITER_KEY = 'tethered_ukf.written_by'
#: Keys by which bags of earlier versions name their writer.
LEGACY_WRITER_KEYS = {'tethered_ukf.sim.command': 'simulate',
                      'tethered_ukf.source_bag': 'replay'}


class OutputError(ValueError):
    """An output path that cannot be used; the message says why, in one line."""


def bag_directory(path: str | os.PathLike) -> Path:
    """Return the bag directory of ``path``: itself, or the folder of a storage file."""
    p = Path(path)
    return p.parent if p.is_file() else p


def default_output(input_bag: str | os.PathLike, suffix: str) -> Path:
    """
    Return ``<bag directory><suffix>`` beside the input bag's directory.

    ``bags/flight`` and ``bags/flight/flight_0.mcap`` both give ``bags/flight<suffix>``:
    never a path inside the input bag.
    """
    directory = bag_directory(input_bag).resolve()
    return directory.with_name(directory.name + suffix)


def _metadata(directory: Path) -> dict | None:
    try:
        data = yaml.safe_load((directory / 'metadata.yaml').read_text())
    except (OSError, yaml.YAMLError):
        return None
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    return info if isinstance(info, dict) else None


def written_by(directory: str | os.PathLike) -> str | None:
    """Return the command of this package that wrote the bag at ``directory``, or None."""
    info = _metadata(Path(directory))
    if info is None:
        return None
    custom = info.get('custom_data') or {}
    if not isinstance(custom, dict):
        return None
    if WRITER_KEY in custom:
        return str(custom[WRITER_KEY])
    for key, command in LEGACY_WRITER_KEYS.items():
        if key in custom:
            return command
    return None


def _foreign_entries(directory: Path, info: dict) -> list[str]:
    listed = {'metadata.yaml', *(str(p) for p in info.get('relative_file_paths') or [])}
    return sorted(entry.name for entry in directory.iterdir() if entry.name not in listed)


def _overlaps(a: Path, b: Path) -> bool:
    return a == b or a in b.parents or b in a.parents


def prepare_output(out: str | os.PathLike, *, force: bool, command: str,
                   inputs: Iterable[str | os.PathLike] = ()) -> Path:
    """
    Make ``out`` free for a new bag, or refuse; return it.

    Parameters
    ----------
    out
        The output bag directory the command is about to create.
    force
        Whether the user asked to replace an existing output.
    command
        The asking command (``simulate``, ``replay``): only a bag it wrote is replaced.
    inputs
        Paths the command reads: the output may not be, hold or lie inside any of them.

    Raises
    ------
    OutputError
        ``out`` overlaps an input, exists without ``force``, or is not a bag that
        ``command`` wrote (and nothing else). Nothing has been deleted then.

    """
    out_path = Path(out)
    resolved = out_path.resolve()
    for source in inputs:
        source_dir = bag_directory(source).resolve()
        if _overlaps(resolved, source_dir):
            raise OutputError(f'{out_path} would overwrite the input {source}; '
                              'choose another --out')
    if not out_path.exists() and not out_path.is_symlink():
        return out_path
    if not force:
        raise OutputError(f'{out_path} exists; use --force to replace it or another --out')
    if out_path.is_symlink() or not out_path.is_dir():
        raise OutputError(f'{out_path} exists and is not a directory; not replacing it')
    if not any(out_path.iterdir()):
        out_path.rmdir()
        return out_path
    info = _metadata(out_path)
    writer = written_by(out_path) if info is not None else None
    if info is None:
        raise OutputError(f'{out_path} exists and is not a rosbag2 bag; not replacing it')
    if writer != command:
        owner = f'written by tethered-ukf {writer}' if writer else 'not written by tethered-ukf'
        raise OutputError(f'{out_path} is a bag {owner}; --force replaces only an earlier '
                          f'output of tethered-ukf {command}')
    foreign = _foreign_entries(out_path, info)
    if foreign:
        raise OutputError(f'{out_path} also holds {", ".join(foreign[:3])}'
                          f'{" ..." if len(foreign) > 3 else ""}, which is not part of the '
                          'bag; not replacing it')
    shutil.rmtree(out_path)
    return out_path
