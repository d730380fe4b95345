"""Outputs never destroy data: ``--force`` replaces only the asking command's own bags."""

from pathlib import Path
import shutil
import subprocess

import pytest
from tethered_ukf.cli import main
from tethered_ukf.config import default_config_path
from tethered_ukf.output_dirs import (default_output, OutputError, prepare_output,
                                      WRITER_KEY, written_by)
import yaml

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope='module')
def flight(tmp_path_factory):
    """Simulate a 2 s bag (written by ``simulate``) into a folder of its own."""
    root = tmp_path_factory.mktemp('flight')
    document = yaml.safe_load(default_config_path('experiment1.yaml').read_text())
    document['scenario']['ros__parameters']['duration_s'] = 2.0
    scenario = root / 'short.yaml'
    scenario.write_text(yaml.safe_dump(document))
    bag = root / 'flight'
    assert main(['simulate', '--scenario', str(scenario), '--seed', '3', '--quiet',
                 '--out', str(bag)]) == 0
    return bag


def _tree(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob('*'))
            if p.is_file()}


def test_force_never_deletes_a_folder_of_user_files(flight, tmp_path, capsys):
    out = tmp_path / 'my_results'
    out.mkdir()
    (out / 'flight_log.txt').write_text('do not lose me')
    status = main(['replay', str(flight), '--out', str(out), '--force'])
    assert status == 2
    assert (out / 'flight_log.txt').read_text() == 'do not lose me'
    assert 'not a rosbag2 bag' in capsys.readouterr().err


def test_force_never_deletes_the_input_bag(flight, capsys):
    before = _tree(flight)
    assert main(['replay', str(flight), '--out', str(flight), '--force']) == 2
    assert _tree(flight) == before
    assert 'would overwrite the input' in capsys.readouterr().err
    inside = flight / 'estimates'
    assert main(['replay', str(flight), '--out', str(inside), '--force']) == 2
    assert not inside.exists()
    assert _tree(flight) == before


def test_force_never_replaces_a_bag_another_command_wrote(flight, tmp_path, capsys):
    copy = tmp_path / 'simulated'
    shutil.copytree(flight, copy)
    before = _tree(copy)
    assert main(['replay', str(flight), '--out', str(copy), '--force']) == 2
    assert _tree(copy) == before
    assert 'written by tethered-ukf simulate' in capsys.readouterr().err


def test_force_never_replaces_a_bag_holding_other_files(flight, tmp_path, capsys):
    out = tmp_path / 'estimates'
    assert main(['replay', str(flight), '--out', str(out)]) == 0
    assert written_by(out) == 'replay'
    (out / 'notes.txt').write_text('mine')
    capsys.readouterr()
    assert main(['replay', str(flight), '--out', str(out), '--force']) == 2
    assert (out / 'notes.txt').read_text() == 'mine'
    assert 'notes.txt' in capsys.readouterr().err
    (out / 'notes.txt').unlink()
    first = (out / 'metadata.yaml').stat().st_mtime_ns
    assert main(['replay', str(flight), '--out', str(out), '--force']) == 0
    assert (out / 'metadata.yaml').stat().st_mtime_ns != first
    assert written_by(out) == 'replay'


def test_without_force_an_existing_output_is_refused(flight, tmp_path, capsys):
    out = tmp_path / 'empty'
    out.mkdir()
    (out / 'x').write_text('x')
    assert main(['replay', str(flight), '--out', str(out)]) == 2
    assert '--force' in capsys.readouterr().err
    assert (out / 'x').exists()


def test_default_output_lands_beside_the_bag_folder(flight, tmp_path):
    storage = next(flight.glob('*.mcap'))
    assert default_output(storage, '_estimates') == flight.resolve().with_name('flight_estimates')
    assert default_output(flight, '_estimates') == flight.resolve().with_name('flight_estimates')
    before = _tree(flight)
    assert main(['replay', str(storage)]) == 0
    out = flight.with_name('flight_estimates')
    try:
        assert written_by(out) == 'replay'
        assert _tree(flight) == before
    finally:
        shutil.rmtree(out)


def test_simulate_force_refuses_what_is_not_its_own(flight, tmp_path, capsys):
    foreign = tmp_path / 'data'
    foreign.mkdir()
    (foreign / 'metadata.yaml').write_text('rosbag2_bagfile_information:\n  version: 8\n')
    (foreign / 'recording_0.mcap').write_bytes(b'\x89MCAP0\r\n')
    before = _tree(foreign)
    assert main(['simulate', '--scenario', 'hover', '--out', str(foreign), '--force',
                 '--quiet']) == 2
    assert _tree(foreign) == before
    assert 'not written by tethered-ukf' in capsys.readouterr().err


def test_prepare_output_rules(tmp_path):
    empty = tmp_path / 'empty'
    empty.mkdir()
    assert prepare_output(empty, force=True, command='replay') == empty
    assert not empty.exists()
    missing = tmp_path / 'missing'
    assert prepare_output(missing, force=False, command='replay') == missing
    link = tmp_path / 'link'
    link.symlink_to(tmp_path)
    with pytest.raises(OutputError, match='not a directory'):
        prepare_output(link, force=True, command='replay')
    own = tmp_path / 'own'
    own.mkdir()
    (own / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  relative_file_paths: [own_0.mcap]\n'
        f'  custom_data: {{{WRITER_KEY}: replay}}\n')
    (own / 'own_0.mcap').write_bytes(b'')
    with pytest.raises(OutputError, match='tethered-ukf replay'):
        prepare_output(own, force=True, command='simulate')
    with pytest.raises(OutputError, match='input'):
        prepare_output(tmp_path, force=True, command='replay', inputs=[own])
    assert prepare_output(own, force=True, command='replay') == own
    assert not own.exists()


def test_default_outputs_are_git_ignored():
    if shutil.which('git') is None or not (REPO / '.git').exists():
        pytest.skip('not a git checkout')
    result = subprocess.run(['git', 'check-ignore', '-q', 'bags/experiment1_seed1_estimates/x'],
                            cwd=REPO)
    assert result.returncode == 0


def test_demo_refuses_a_directory_that_is_not_its_own(tmp_path, capsys):
    home = tmp_path / 'home'
    home.mkdir()
    (home / 'figures').mkdir()
    (home / 'figures' / 'holiday.png').write_bytes(b'png')
    (home / 'thesis.tex').write_text('x')
    assert main(['demo', '--out', str(home)]) == 2
    assert (home / 'figures' / 'holiday.png').exists()
    assert 'not an earlier demo output' in capsys.readouterr().err
