"""Test helpers for the crane_sc ROS nodes: an in-process harness and a subprocess launcher.

In-process (fixture ``ros``): a fresh rclpy Context per test, one executor (the nodes' own, runner.make_executor),
a helper node that publishes and records; ``wait_for(predicate, timeout)`` spins until the predicate holds (no
fixed sleeps), and ``wait_matched`` waits on get_subscription_count / get_publisher_count. ``SimClock`` drives
/clock so that nodes with use_sim_time run tick by tick, deterministically. ``call`` calls a service,
``last_status`` picks a node's latest DiagnosticStatus, ``node_in_context`` builds one node in a context of its own
(global ROS arguments).

Subprocess (fixture ``launcher``): ``start(module, ros_args)`` runs ``python -m module --ros-args ...``,
``spawn(cmd)`` any command (``bringup_cmd(args)``: crane_bringup), with the environment of the bringup's nodes
(crane_sc.bringup.processes.node_env: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, unbuffered output, the source tree
on PYTHONPATH in a checkout) and the run's ROS_DOMAIN_ID and ROS_LOG_DIR (test/conftest.py sets them), in its own
process group, with a hard deadline (SIGTERM, then SIGKILL). The finalizer stops every process it started, also
when the test fails.
"""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from crane_sc.bringup.processes import node_env
from crane_sc.nodes.base import CraneNode
from crane_sc.nodes.runner import make_executor
from crane_sc.interfaces import DIAGNOSTIC_HARDWARE_ID

REPO = Path(__file__).resolve().parents[1]
#: `make test`: run the installed console scripts (config from share/crane_sc), not the source tree's modules
INSTALLED = os.environ.get("CRANE_SC_REQUIRE_INSTALLED") == "1"

__all__ = ["shipped_config_diff", "node_in_context", "node_classes", "last_status", "diag_statuses", "RosHarness",
           "Recorder", "SimClock", "Process", "ProcessLauncher", "bringup_cmd", "ros", "launcher", "REPO",
           "INSTALLED"]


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
        # the executor the nodes run on in their processes (crane_sc.nodes.runner), so the tests exercise it too
        self.executor = make_executor(self.context)
        # a CraneNode, as the nodes under test: a plain Node's QoS event handlers would make the executor wait the
        # slow rclpy way for every node (crane_sc.nodes.executor)
        self.helper = CraneNode("test_helper", context=self.context)
        self.executor.add_node(self.helper)
        self._nodes = [self.helper]

    def add(self, node_cls, **params):
        """Construct ``node_cls`` in this context with parameter overrides (dots allowed via ``**{...}``)."""
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        return self.adopt(node_cls(context=self.context, parameter_overrides=overrides))

    def adopt(self, node):
        """Spin ``node`` (built in ``self.context``) and destroy it on close."""
        self._nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node) -> None:
        """Stop spinning ``node`` and destroy it now (to the others: its process crashed)."""
        self.executor.remove_node(node)
        self._nodes.remove(node)
        node.destroy_node()

    def call(self, client, request, timeout: float = 10.0):
        """Call a service and return its response; waits ``timeout`` s for the server, then as long for the answer."""
        assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
        fut = client.call_async(request)
        assert self.wait_for(fut.done, timeout), f"no answer from {client.srv_name}"
        return fut.result()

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


def diag_statuses(diagnostics: Recorder, node: str) -> list:
    """Every DiagnosticStatus of crane_sc node ``node`` (named crane_sc/<node>) in a /diagnostics Recorder."""
    name = f"{DIAGNOSTIC_HARDWARE_ID}/{node}"
    return [st for arr in diagnostics.msgs for st in arr.status if st.name == name]


def last_status(diagnostics: Recorder, node: str):
    """The latest DiagnosticStatus of ``node`` in a /diagnostics Recorder (None before the first)."""
    sts = diag_statuses(diagnostics, node)
    return sts[-1] if sts else None


@pytest.fixture
def ros():
    """A RosHarness, closed after the test."""
    h = RosHarness()
    try:
        yield h
    finally:
        h.close()


# ------------------------------------------------------------------------------------------- subprocess
def bringup_cmd(args=()) -> list:
    """crane_bringup with ``args``: the installed console script under `make test`, else the source tree's."""
    if INSTALLED:
        return [os.path.join(os.path.dirname(sys.executable), "crane_bringup"), *args]
    return [sys.executable, "-m", "crane_sc.bringup", *args]


class Process:
    """``cmd`` in a subprocess (own process group; ``env`` entries over the node environment), output collected line
    by line by a reader thread; after ``deadline_s`` s it is stopped (SIGTERM to its group, then SIGKILL), whatever
    the test does."""

    def __init__(self, cmd, deadline_s: float = 60.0, cwd=None, env=None):
        self.cmd = list(cmd)
        self.proc = subprocess.Popen(self.cmd, env=node_env({**os.environ, **(env or {})}),
                                     cwd=None if cwd is None else str(cwd),
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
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

    def tail(self, n: int) -> str:
        """The last ``n`` lines of the output so far."""
        with self._cond:
            return "\n".join(self.lines[-n:])

    def wait_line(self, pattern: str, timeout: float = 10.0):
        """The first ``re.search(pattern, line)`` match of the output; waits up to ``timeout`` s for it (None if
        it did not come, or the process ended without it)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for ln in self.lines:
                    m = re.search(pattern, ln)
                    if m:
                        return m
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._reader.is_alive()):
                    return None
                self._cond.wait(min(left, 0.1))

    def wait_output(self, text: str, timeout: float = 10.0) -> bool:
        """Wait until a line containing ``text`` was printed (or the process ended)."""
        return self.wait_line(re.escape(text), timeout) is not None

    def send(self, sig) -> None:
        """``sig`` to the process group (nothing if it has exited)."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float):
        """Exit code, or None if still running after ``timeout`` s; once it exited, ``output`` is complete."""
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None
        self._deadline.cancel()
        self._reader.join(timeout=5.0)
        return code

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

    def spawn(self, cmd, deadline_s: float = 60.0, cwd=None) -> Process:
        p = Process(cmd, deadline_s, cwd)
        self.procs.append(p)
        return p

    def start(self, module: str, ros_args=(), deadline_s: float = 60.0, args=()) -> Process:
        """``python -m module *args --ros-args *ros_args`` from the repository root."""
        return self.spawn([sys.executable, "-m", module, *args, "--ros-args", *ros_args], deadline_s, cwd=REPO)

    def close(self) -> None:
        for p in self.procs:
            p.stop()


@pytest.fixture
def launcher(request):
    """A ProcessLauncher whose processes are stopped (SIGTERM, then SIGKILL) after the test; when the test failed,
    the end of every process's output is printed (pytest shows it with the failure), to tell which one went wrong."""
    lp = ProcessLauncher()
    try:
        yield lp
    finally:
        lp.close()
        report = getattr(request.node, "rep_call", None)
        if report is not None and report.failed:
            for p in lp.procs:
                print(f"----- {' '.join(map(str, p.cmd))[-160:]} (exit {p.proc.returncode})\n{p.tail(80)}")


# ------------------------------------------------------------------------------------------- node objects
def node_classes() -> dict:
    """Node name -> the rclpy Node class that runs it (crane_sc.registry; imported on demand)."""
    from crane_sc.registry import NODES
    return {n.name: n.load() for n in NODES}


@contextmanager
def node_in_context(node_cls, ros_args=()):
    """``node_cls`` built in a fresh Context whose global arguments are ``ros_args`` (as ros2 run gives them);
    destroyed and the context shut down on exit."""
    ctx = Context()
    rclpy.init(args=["crane_sc_test", "--ros-args", *ros_args], context=ctx,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = node_cls(context=ctx)
        try:
            yield node
        finally:
            node.destroy_node()
    finally:
        ctx.try_shutdown()


def shipped_config_diff(node_cls, specs) -> dict:
    """Parameters whose value (or type) from config/crane_sc.yaml differs from the SPECS default: {} when the shipped
    file (/** and the node's section) states exactly the defaults."""
    with node_in_context(node_cls, ["--params-file", str(REPO / "config" / "crane_sc.yaml")]) as node:
        return {s.name: node.params[s.name] for s in specs if node.params[s.name] != s.default
                or type(node.params[s.name]) is not type(s.default)}
