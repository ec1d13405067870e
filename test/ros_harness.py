"""Test helpers for the crane_sc ROS nodes: an in-process harness and a subprocess launcher.

In-process (fixture ``ros``): a fresh rclpy Context per test, one SingleThreadedExecutor, a helper node that
publishes and records; ``wait_for(predicate, timeout)`` spins until the predicate holds (no fixed sleeps), and
``wait_matched`` waits on get_subscription_count / get_publisher_count. ``SimClock`` drives /clock so that nodes
with use_sim_time run tick by tick, deterministically.

Subprocess (fixture ``launcher``): ``start(module, ros_args)`` runs ``python -m module --ros-args ...`` with
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, the run's ROS_DOMAIN_ID and ROS_LOG_DIR (test/conftest.py sets them),
in its own process group, with a hard deadline (SIGTERM, then SIGKILL). The finalizer stops every process it
started, also when the test fails.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

REPO = Path(__file__).resolve().parents[1]

__all__ = ["shipped_config_diff", "RosHarness", "Recorder", "SimClock", "NodeProcess", "ProcessLauncher", "ros", "launcher", "REPO"]


class Recorder:
    """Messages received on one topic, in order (``msgs``), with the count."""

    def __init__(self):
        self.msgs = []

    def __call__(self, msg):
        self.msgs.append(msg)

    def __len__(self):
        return len(self.msgs)

    @property
    def last(self):
        return self.msgs[-1] if self.msgs else None

    def clear(self):
        self.msgs.clear()


class RosHarness:
    """One Context, one executor, a helper node; nodes under test are added with ``add``."""

    def __init__(self):
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.helper = Node("test_helper", context=self.context)
        self.executor.add_node(self.helper)
        self._nodes = [self.helper]

    def add(self, node_cls, **params):
        """Construct ``node_cls`` in this context with parameter overrides (dots allowed via ``**{...}``)."""
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        node = node_cls(context=self.context, parameter_overrides=overrides)
        self._nodes.append(node)
        self.executor.add_node(node)
        return node

    def publisher(self, msg_type, topic: str, qos: QoSProfile):
        return self.helper.create_publisher(msg_type, topic, qos)

    def recorder(self, msg_type, topic: str, qos: QoSProfile) -> Recorder:
        rec = Recorder()
        rec.subscription = self.helper.create_subscription(msg_type, topic, rec, qos)
        return rec

    def spin_once(self, timeout: float = 0.01) -> None:
        self.executor.spin_once(timeout_sec=timeout)

    def wait_for(self, predicate, timeout: float = 5.0) -> bool:
        """Spin until ``predicate()`` is true (returns True) or ``timeout`` s of wall time passed (False)."""
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.005)
        return True

    def spin_for(self, seconds: float) -> None:
        """Spin for a fixed wall time (only to count events over a time window, never to wait for readiness)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.002)

    def wait_matched(self, endpoint, timeout: float = 10.0) -> bool:
        """Wait until a publisher has a subscriber or a subscription has a publisher (discovery)."""
        count = endpoint.get_subscription_count if hasattr(endpoint, "get_subscription_count") \
            else endpoint.get_publisher_count
        return self.wait_for(lambda: count() > 0, timeout)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        for node in reversed(self._nodes):
            node.destroy_node()
        self.context.try_shutdown()


class SimClock:
    """Publishes /clock; nodes with use_sim_time follow it (their timers fire when it passes a period)."""

    def __init__(self, harness: RosHarness, start_ns: int, topic: str = "/clock"):
        self.harness = harness
        self.pub = harness.publisher(Clock, topic, QoSProfile(depth=1))
        self.now_ns = int(start_ns)

    def set(self, t_ns: int) -> None:
        self.now_ns = int(t_ns)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(self.now_ns, 1_000_000_000)
        self.pub.publish(msg)

    def wait_ready(self, node, timeout: float = 10.0) -> bool:
        """Wait until ``node`` subscribes to /clock and has seen the current time."""
        self.set(self.now_ns)
        ok = self.harness.wait_matched(self.pub, timeout)
        self.set(self.now_ns)
        return ok and self.harness.wait_for(lambda: node.get_clock().now().nanoseconds == self.now_ns, timeout)


@pytest.fixture
def ros():
    """A RosHarness, closed after the test."""
    h = RosHarness()
    try:
        yield h
    finally:
        h.close()


# ------------------------------------------------------------------------------------------- subprocess
class NodeProcess:
    """A node in a subprocess (own process group), output collected by a reader thread."""

    def __init__(self, module: str, ros_args=(), deadline_s: float = 60.0, args=()):
        env = dict(os.environ)
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env.pop("ROS_LOCALHOST_ONLY", None)
        env["ROS_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]
        env["ROS_LOG_DIR"] = os.environ["ROS_LOG_DIR"]
        env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep)
                                                           if p])
        env["PYTHONUNBUFFERED"] = "1"
        cmd = [sys.executable, "-m", module, *args, "--ros-args", *ros_args]
        self.proc = subprocess.Popen(cmd, env=env, cwd=str(REPO), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, start_new_session=True)
        self.lines: list = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._deadline = threading.Timer(deadline_s, self.stop)
        self._deadline.daemon = True
        self._deadline.start()

    def _read(self):
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    @property
    def output(self) -> str:
        with self._cond:
            return "\n".join(self.lines)

    def wait_output(self, text: str, timeout: float = 10.0) -> bool:
        """Wait until a line containing ``text`` was printed (or the process ended)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not any(text in ln for ln in self.lines):
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    return any(text in ln for ln in self.lines)
                self._cond.wait(min(left, 0.1))
            return True

    def send(self, sig) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)

    def wait(self, timeout: float):
        """Exit code, or None if still running after ``timeout`` s."""
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sig=signal.SIGTERM, timeout: float = 5.0):
        """``sig``, then SIGKILL after ``timeout`` s; returns the exit code (negative = killed by a signal)."""
        self.send(sig)
        code = self.wait(timeout)
        if code is None:
            self.send(signal.SIGKILL)
            code = self.wait(5.0)
        self._deadline.cancel()
        self._reader.join(timeout=2.0)
        return code


class ProcessLauncher:
    def __init__(self):
        self.procs: list = []

    def start(self, module: str, ros_args=(), deadline_s: float = 60.0, args=()) -> NodeProcess:
        p = NodeProcess(module, ros_args, deadline_s, args)
        self.procs.append(p)
        return p

    def close(self) -> None:
        for p in self.procs:
            p.stop()


@pytest.fixture
def launcher():
    """A ProcessLauncher whose processes are stopped (SIGTERM, then SIGKILL) after the test."""
    lp = ProcessLauncher()
    try:
        yield lp
    finally:
        lp.close()


def shipped_config_diff(node_cls, specs) -> dict:
    """Parameters whose value (or type) from config/crane_sc.yaml differs from the SPECS default: {} when the shipped
    file (/** and the node's section) states exactly the defaults."""
    ctx = Context()
    rclpy.init(context=ctx, args=["--ros-args", "--params-file", str(REPO / "config" / "crane_sc.yaml")],
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = node_cls(context=ctx)
        diff = {s.name: node.params[s.name] for s in specs if node.params[s.name] != s.default
                or type(node.params[s.name]) is not type(s.default)}
        node.destroy_node()
    finally:
        ctx.try_shutdown()
    return diff
