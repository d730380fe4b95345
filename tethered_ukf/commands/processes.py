"""
Child processes of a command: own process groups, logs in files, always stopped.

The demo's nodes are started here and stopped with SIGINT first, then SIGTERM, then
SIGKILL. Each child leads its own session, so the terminal's Ctrl-C reaches only the command,
which then stops the children in order instead of leaving them to race.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import multiprocessing
import os
from pathlib import Path
import signal
import subprocess
import time
from typing import Any

__all__ = ['ProcessSet', 'node_environment', 'worker_context']


def worker_context() -> multiprocessing.context.BaseContext:
    """
    Return the start method of the commands' worker processes: spawn, never fork.

    A forked child inherits the parent's threads' locks and half-built objects: after rclpy
    or Fast DDS ran in the parent (a test session, a notebook), the garbage collector of a
    forked worker destroys their handles and the worker dies of a segmentation fault.
    """
    return multiprocessing.get_context('spawn')


def node_environment() -> dict[str, str]:
    """
    Return the environment for node processes: this one, with defaults for a local run.

    One BLAS thread, discovery on this machine only, Fast DDS, and a DDS domain of the
    run's own (unless ``ROS_DOMAIN_ID`` is set), so that a second run or a test run on the
    machine never mixes in.
    """
    env = dict(os.environ)
    for name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
        env.setdefault(name, '1')
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    return env


class ProcessSet:
    """
    Named child processes; a context manager that stops them all on exit.

    Parameters
    ----------
    log_dir
        Each child's stdout and stderr go to ``log_dir/<name>.log``.
    env
        Their environment.

    """

    def __init__(self, log_dir: str | os.PathLike, env: Mapping[str, str]) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(env)
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, Any] = {}

    def __enter__(self) -> ProcessSet:
        """Return self."""
        return self

    def __exit__(self, *exc: Any) -> None:
        """Stop every child that still runs."""
        self.stop()

    def start(self, name: str, argv: Sequence[str]) -> subprocess.Popen:
        """
        Start a child in a new session.

        Parameters
        ----------
        name
            Its name (and log file's).
        argv
            The command line.

        Returns
        -------
        subprocess.Popen
            The process.

        """
        log = open(self.log_dir / f'{name}.log', 'w', encoding='utf-8')  # noqa: SIM115
        self._logs[name] = log
        self.procs[name] = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT,
                                            env=self.env, start_new_session=True)
        return self.procs[name]

    def exited(self) -> dict[str, int]:
        """Return name -> exit status of the children that have exited."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def log_tail(self, name: str, lines: int = 15) -> str:
        """Return the last lines of a child's log."""
        if not self._logs[name].closed:
            self._logs[name].flush()
        text = (self.log_dir / f'{name}.log').read_text(encoding='utf-8', errors='replace')
        return '\n'.join(text.splitlines()[-lines:])

    def stop(self, names: Sequence[str] | None = None, interrupt_s: float = 10.0,
             terminate_s: float = 3.0) -> dict[str, int | None]:
        """
        Stop children: SIGINT to each group, then SIGTERM, then SIGKILL.

        Parameters
        ----------
        names
            Which (None: all), in the order to interrupt them.
        interrupt_s
            How long to wait after SIGINT before SIGTERM.
        terminate_s
            How long to wait after SIGTERM before SIGKILL.

        Returns
        -------
        dict
            Name -> exit status (negative: the signal that ended it).

        """
        chosen = list(self.procs) if names is None else list(names)
        # A second Ctrl-C or a kill must not cut the stopping short and orphan a child.
        previous = {n: signal.signal(n, signal.SIG_IGN)
                    for n in (signal.SIGINT, signal.SIGTERM)}
        try:
            for sig, wait_s in ((signal.SIGINT, interrupt_s), (signal.SIGTERM, terminate_s),
                                (signal.SIGKILL, 5.0)):
                running = [n for n in chosen if self.procs[n].poll() is None]
                if not running:
                    break
                for name in running:
                    try:
                        os.killpg(self.procs[name].pid, sig)
                    except ProcessLookupError:
                        pass
                deadline = time.monotonic() + wait_s
                while time.monotonic() < deadline and any(
                        self.procs[n].poll() is None for n in running):
                    time.sleep(0.05)
        finally:
            for number, handler in previous.items():
                signal.signal(number, handler)
        for name in chosen:
            if self.procs[name].poll() is not None and not self._logs[name].closed:
                self._logs[name].close()
        return {n: self.procs[n].poll() for n in chosen}
