"""The tests' node processes: started by the ``processes`` fixture, stopped and awaited here."""

import signal
import subprocess
import sys
import threading
import time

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


class TopicCounter:
    """
    Count the messages on one topic from now on, in this process.

    Its own context, spun in a thread, so that a test can wait for a node to have
    published them all. Use as a context manager; :meth:`wait_for` waits on the count,
    never on the clock.
    """

    def __init__(self, topic, msgtype, qos=None, matched=True):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from tethered_ukf.nodes.common import message_class
        self.count = 0
        self._topic = topic
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self._node = rclpy.create_node('topic_counter', context=self._context)
        subscription = self._node.create_subscription(
            message_class(msgtype), topic, self._on_message,
            qos or QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        # matched with the (running) publisher before anything is published, so that no
        # message is missed while discovery is under way (``matched``: it runs already)
        deadline = time.monotonic() + 60.0
        while matched and subscription.get_publisher_count() == 0 \
                and time.monotonic() < deadline:
            time.sleep(0.05)

    def _on_message(self, data):
        self.count += 1

    def _spin(self):
        while not self._stop.is_set():
            self._executor.spin_once(timeout_sec=0.05)

    def wait_for_subscribers(self, n, timeout_s):
        """Wait until the topic has ``n`` subscribers, this one included; return how many."""
        deadline = time.monotonic() + timeout_s
        while self._node.count_subscribers(self._topic) < n and time.monotonic() < deadline:
            time.sleep(0.05)
        return self._node.count_subscribers(self._topic)

    def wait_for(self, n, timeout_s):
        """Wait until ``n`` messages have come (``timeout_s`` at most); return the count."""
        deadline = time.monotonic() + timeout_s
        while self.count < n and time.monotonic() < deadline:
            time.sleep(0.05)
        return self.count

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        import rclpy
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._executor.shutdown()
        self._node.destroy_node()
        rclpy.shutdown(context=self._context)
