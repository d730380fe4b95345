"""``colcon build`` of the package, as on a Jazzy flight computer, into a temporary tree."""

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXECUTABLES = ('estimator_node', 'bag_player', 'recorder', 'sim_node', 'controller_node',
               'tethered-ukf')


def colcon():
    """Return the colcon of this Python environment, or of the PATH (None: absent)."""
    here = Path(sys.executable).parent / 'colcon'
    return str(here) if here.exists() else shutil.which('colcon')


@pytest.mark.skipif(colcon() is None, reason='colcon is not installed (pip install '
                                             'colcon-common-extensions)')
def test_colcon_build_installs_the_executables_configuration_and_launch_files(tmp_path):
    build = subprocess.run(
        [colcon(), '--log-base', str(tmp_path / 'log'), 'build', '--base-paths', str(ROOT),
         '--build-base', str(tmp_path / 'build'), '--install-base', str(tmp_path / 'install'),
         '--merge-install', '--event-handlers', 'console_direct-'],
        cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stdout + build.stderr
    assert '1 package finished' in build.stdout
    install = tmp_path / 'install'
    for name in EXECUTABLES:
        path = install / 'lib' / 'tethered_ukf' / name
        assert path.is_file() and os.access(path, os.X_OK), name
    share = install / 'share' / 'tethered_ukf'
    assert (share / 'package.xml').is_file()
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'tethered_ukf').is_file()
    for name in ('estimator.yaml', 'sim.yaml', 'experiment1.yaml'):
        assert (share / 'config' / name).read_text() == (ROOT / 'config' / name).read_text()
    # The launch files, and every package file they name, where ros2 launch finds them.
    for name in ('estimator.launch.xml', 'sim_pipeline.launch.xml'):
        text = (share / 'launch' / name).read_text()
        assert text == (ROOT / 'launch' / name).read_text()
        named = re.findall(r'\$\(find-pkg-share tethered_ukf\)/([^"\s]+)', text)
        assert named and all((share / relative).is_file() for relative in named), named
        for executable in re.findall(r'<node pkg="tethered_ukf" exec="([^"]+)"', text):
            assert executable in EXECUTABLES, executable
    # The installed package, away from the source tree, finds its configuration through
    # the ament index, and its executables start.
    site = next(install.glob('lib/python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(install))
    env.pop('TETHERED_UKF_CONFIG_DIR', None)
    found = subprocess.run(
        [sys.executable, '-c', 'import tethered_ukf, tethered_ukf.config as c; '
                               'print(tethered_ukf.__file__); print(c.config_dir())'],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert found.returncode == 0, found.stderr
    module, config = found.stdout.split()
    assert Path(module).is_relative_to(install) and Path(config) == share / 'config'
    usage = subprocess.run([sys.executable, str(install / 'lib' / 'tethered_ukf' / 'bag_player'),
                            '--help'], cwd=tmp_path, env=env, capture_output=True, text=True,
                           timeout=60)
    assert usage.returncode == 0 and 'usage: bag_player' in usage.stdout, usage.stderr
