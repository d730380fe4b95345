"""Test-wide set-up: isolate DDS traffic and keep BLAS single-threaded."""

import fcntl
import os
import tempfile

# Before any test imports numpy or rclpy: one BLAS thread, and DDS traffic confined to
# this machine and to a domain of this test process, so parallel runs never cross.
os.environ.setdefault('OMP_NUM_THREADS', '1')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# the open lock file of this process's domain (see _domain_id), held until it exits
_DOMAIN_LOCK: list[int] = []


def _domain_id() -> int:
    """
    Return a DDS domain, 1-100, that no other test process on this machine holds.

    Each test process (plain pytest, colcon test, each pytest-xdist worker) locks a
    domain's file in the temporary directory for its lifetime (flock: released when it
    exits, killed too): the workers of one run and concurrent runs (other checkouts, other
    users) never share a domain, where pid arithmetic only made a clash unlikely.
    """
    first = os.getpid() % 100
    for k in range(100):
        domain = 1 + (first + k) % 100
        path = os.path.join(tempfile.gettempdir(), f'tethered_ukf_test_domain_{domain}.lock')
        try:
            # read-only: another user's lock file locks as well as one's own
            fd = os.open(path, os.O_RDONLY | os.O_CREAT, 0o666)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:                     # held by a live test process
            os.close(fd)
            continue
        _DOMAIN_LOCK.append(fd)
        return domain
    raise RuntimeError('every DDS domain 1-100 is held by a test process on this machine')


os.environ['ROS_DOMAIN_ID'] = str(_domain_id())
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')

from pathlib import Path  # noqa: E402,I100  after the environment, before numpy loads

from node_processes import running_nodes  # noqa: E402
import pytest  # noqa: E402
from setuptools._distutils.core import run_setup  # noqa: E402
from tethered_ukf.config import default_config_path  # noqa: E402
import yaml  # noqa: E402


@pytest.fixture
def processes():
    """Give tests a starter of node processes by name; kill those they leave running."""
    yield from running_nodes()


@pytest.fixture
def short_scenario(tmp_path):
    """Return a maker of shortened copies of a shipped scenario: ``(name, duration_s)``."""
    def make(name: str, duration_s: float) -> Path:
        document = yaml.safe_load(default_config_path(f'{name}.yaml').read_text())
        document['scenario']['ros__parameters']['duration_s'] = duration_s
        path = tmp_path / f'{name}_{duration_s:g}s.yaml'
        path.write_text(yaml.safe_dump(document))
        return path
    return make


@pytest.fixture(scope='session')
def distribution():
    """Run setup.py up to its configuration (setup.cfg read), as colcon and pip do."""
    here = os.getcwd()
    os.chdir(Path(__file__).resolve().parents[1])
    try:
        return run_setup('setup.py', stop_after='config')
    finally:
        os.chdir(here)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """
    Run the modules holding a ``slow`` test first, the others after, each in its own order.

    ``make test`` hands whole modules to its workers in this order
    (``--no-loadscope-reorder``): the long ones started first keep one worker from running
    the longest alone at the end.
    """
    slow = {item.path for item in items if item.get_closest_marker('slow') is not None}
    items.sort(key=lambda item: item.path not in slow)
