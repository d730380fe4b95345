"""The tests' node processes: started by the ``processes`` fixture, stopped and awaited here."""

import signal
import subprocess
import sys

import pytest

PYTHON = [sys.executable, '-m']


def running_nodes():
    """
    Yield ``start(name, *args, env=None)``, which runs a node; then kill the ones left.

    The body of the ``processes`` fixture (conftest.py): processes are stopped by their
    own pids, never by name.
    """
    started = []

    def start(name, *args, env=None):
        started.append(subprocess.Popen(PYTHON + [f'tethered_ukf.nodes.{name}', *args],
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                        text=True, env=env))
        return started[-1]
    yield start
    for process in started:
        if process.poll() is None:
            process.kill()
            process.communicate()


def stop(process, timeout_s=15.0):
    """SIGINT, then wait: the node must exit cleanly by itself."""
    process.send_signal(signal.SIGINT)
    try:
        _, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
        pytest.fail(f'{process.args[2]} did not stop on SIGINT:\n{err}')
    assert process.returncode == 0, err
    return err


def wait(process, timeout_s):
    """Wait for a process to finish by itself, successfully; return its stderr."""
    try:
        _, err = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        _, err = process.communicate()
        pytest.fail(f'{process.args[2]} did not finish:\n{err}')
    assert process.returncode == 0, err
    return err
