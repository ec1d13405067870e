"""Issue 12: the whole graph in one process (crane_graph) and the one list of nodes every tool reads.

The registry (crane_sc.registry) against setup.py, the bringup, the docs and the node objects; crane_graph's
arguments; and its faults: a callback that raises is reported, the crane is stopped on an exact zero command and
the process ends (in process, through the runner's safe stop, and as a real crane_graph process next to a separate
crane_sim as a real driver would be); a killed crane_graph leaves the stop to the driver's watchdog.
"""
from __future__ import annotations

import os
import re
import runpy
import signal
import sys
import threading
import time

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from crane_sc.bringup.graph import build_parser, graph_arguments
from crane_sc.bringup.processes import NODE_MODULES, params_file
from crane_sc.nodes.conversions import stamp_ns
from crane_sc.interfaces import NODE_NAMES as INTERFACE_NODE_NAMES
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.runner import EXIT_CONFIG, EXIT_ERROR, _safe_stop
from crane_sc.registry import GRAPH_EXECUTABLE, NODE_NAMES, NODES, console_scripts
from ros_harness import INSTALLED, REPO
from test_faults import CraneGraph, check_stop
from test_faults_recovery import FAST_TIMEOUT, swing_amplitude


# ------------------------------------------------------------------------------------------- the registry
def test_every_list_of_nodes_is_the_registry(monkeypatch):
    """setup.py's console scripts, the bringup's processes, the interface contract and the node classes all come
    from crane_sc.registry; a node's registered name is the name its class gives the ROS node
    (test_ros_infra.test_the_topic_table_says_who_publishes_and_subscribes_what builds them)."""
    import setuptools
    captured = {}
    monkeypatch.setattr(setuptools, "setup", lambda **kw: captured.update(kw))
    monkeypatch.chdir(REPO)
    runpy.run_path(str(REPO / "setup.py"))
    scripts = captured["entry_points"]["console_scripts"]
    assert set(console_scripts()) <= set(scripts) and f"{GRAPH_EXECUTABLE} = crane_sc.nodes.one_process:main" \
        in scripts, scripts
    assert INTERFACE_NODE_NAMES == NODE_NAMES and NODE_MODULES == {n.name: n.module for n in NODES}
    for n in NODES:
        cls = n.load()
        assert callable(sys.modules[n.module].main) and cls.__name__ == n.cls, n


def test_graph_arguments_make_every_override_node_specific():
    """Every --ros-args argument reaches every node of one process: the bringup's per-node overrides become
    ``-p node:name:=value`` (use_sim_time for all but the clock source, the controller's mode, the rate)."""
    args = build_parser().parse_args(["--sim-time", "--controller", "smc", "--rate-hz", "50",
                                      "-p", "crane_sim:wind.mean:=3.0"])
    out = graph_arguments(NODE_NAMES, args, params_file())
    assert out[:2] == ["--params-file", str(params_file())] and out.count("--params-file") == 1
    flags, items = out[2::2], out[3::2]
    assert set(flags) == {"-p"} and all(":" in i.split(":=", 1)[0] for i in items), items
    for expected in ("crane_sim:sim_time.publish_clock:=true", "trajectory_generator:use_sim_time:=true",
                     "feedback_controller:mode:=smc", "feedback_controller:supervision.coast:=false",
                     "swing_estimator:rate_hz:=50.0", "crane_sim:wind.mean:=3.0"):
        assert expected in items, (expected, items)
    assert "crane_sim:use_sim_time:=true" not in items
    assert [i for i in items if i.startswith("crane_sim:")] == \
        [i for i in graph_arguments(["crane_sim"], args, params_file())[3::2]]


def test_crane_graph_refuses_to_run_nothing_or_an_unknown_node(capsys):
    from crane_sc.nodes.one_process import main
    everything = [a for n in NODE_NAMES for a in ("--without", n)]
    assert main([GRAPH_EXECUTABLE, *everything]) == EXIT_CONFIG
    assert "every node is left out" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([GRAPH_EXECUTABLE, "--without", "moon"])
    assert exc.value.code == 2 and "invalid choice: 'moon'" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------- in process
def _raised_in(call):
    """The exception ``call()`` raises (a bug inside a node's callback, with the node's frame on its traceback)."""
    try:
        call()
    except Exception as exc:  # noqa: BLE001
        return exc
    raise AssertionError("nothing raised")


def _graph_nodes(g) -> list:
    return [g.gen, g.ff, g.ctl, g.est, g.sim]


def test_a_failing_estimator_is_taken_out_and_the_controller_stops_the_crane_on_zero(ros):  # noqa: F811
    """The runner's safe stop (crane_sc.nodes.runner._safe_stop), on the nodes of one executor: the estimator's
    callback raises 2 s into paper1 (at speed); it is taken out of the executor at once (no estimate after
    it), the controller stops the crane swing-aware (open loop: no estimate) and ends on an exact zero, refuses
    ~/enable afterwards, and the load is left swinging less than 0.01 rad."""
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    t_start = g.start("paper1")
    g.run(2.0)
    sup = g.ctl.supervisor
    exc = _raised_in(lambda: g.est._on_joint_states(None))
    t_fail = g.t_ns
    _safe_stop(ros.executor, _graph_nodes(g), exc, threading.Event(), 0.01, 30.0)
    assert g.ctl.halted(), sup.reason   # (stopped, its last command an exact zero)
    assert sup.state == "stopped" and sup.faulted and "swing_estimator raised AttributeError" in sup.reason, \
        sup.reason
    assert "swing-aware" in sup.reason and sup.counts["planned_stops"] == 1, sup.reason
    assert g.est not in ros.executor.get_nodes()
    u0, t_zero, excursion = check_stop(g, t_fail, 0.5)
    phi = swing_amplitude(g, t_zero)
    res = g.call("enable", SetBool.Request(data=True))
    print(f"\nestimator failed {(t_fail - t_start) * 1e-9:.1f} s into paper1 at |u| {np.round(u0, 3)} m/s: zero after "
          f"{(t_zero - t_fail) * 1e-9:.2f} s, drives within {np.round(1e3 * excursion, 2)} mm, swing {phi:.4f} rad; "
          f"{sup.reason}")
    assert phi < 0.01 and np.all(excursion < 1e-3) and sup.counts["damp_commands"] == 0
    assert not res.success and "halted for good" in res.message, res.message


def test_a_controller_that_keeps_failing_commands_an_exact_zero(ros):  # noqa: F811
    """The controller itself raises, and again in the stop: its last command is an exact zero all the same (the
    drives hold it)."""
    g = CraneGraph(ros, crane_sim=FAST_TIMEOUT)
    g.start("paper1")
    g.run(1.5)
    assert np.abs(g.cmds[-1]).max() > 0.1, g.cmds[-1]

    def broken(*_args, **_kw):
        raise RuntimeError("broken supervisor")

    sup = g.ctl.supervisor
    sup.tick = sup.on_estimate = sup.on_feedforward = broken
    exc = _raised_in(lambda: g.ctl._tick())
    _safe_stop(ros.executor, _graph_nodes(g), exc, threading.Event(), 0.01, 5.0)
    assert g.ctl.last_command == (0.0, 0.0) and g.ctl not in ros.executor.get_nodes()
    g.ros.spin_for(0.2)   # the helper receives what was published
    assert g.cmds[-1] == (0.0, 0.0), g.cmds[-3:]
    assert "feedback_controller raised RuntimeError: broken supervisor" in sup.reason, sup.reason


# ------------------------------------------------------------------------------------------- processes
_INJECT = """
import sys
from crane_estimator.node import SwingEstimatorNode
from crane_sc.nodes import one_process

original = SwingEstimatorNode._on_joint_states

def _on_joint_states(self, msg):
    # a bug that shows only at speed: the trolley moving faster than 0.3 m/s
    if len(msg.velocity) and abs(msg.velocity[0]) > 0.3 and not getattr(self, "_failed", False):
        self._failed = True
        raise RuntimeError("injected fault")
    return original(self, msg)

SwingEstimatorNode._on_joint_states = _on_joint_states
sys.exit(one_process.main())
"""


class _Crane:
    """A crane_sim process in real time (the driver of another host, as far as crane_graph can tell) and what the
    test sees of it: the commands, the true state."""

    def __init__(self, ros, launcher):  # noqa: F811
        self.ros = ros
        self.cmds = ros.recorder(Float64MultiArray, "/velocity_controller/commands", subscription_qos("commands"))
        self.truth = ros.recorder(JointState, "/crane_sim/true_state", subscription_qos("true_state"))
        self.request = ros.publisher(String, "/crane/trajectory_request", publisher_qos("trajectory_request"))
        self.sim = launcher.start("crane_sim.node", ["--params-file", str(params_file())], deadline_s=90.0)

    def speed(self) -> float:
        m = self.truth.last
        return abs(m.velocity[0]) if m is not None and len(m.velocity) else 0.0

    def start_paper1(self, graph, timeout: float = 40.0) -> None:
        """Wait until crane_graph tracks (autostart), send paper1 and wait until the trolley moves at 0.2 m/s.

        A process of the graph stalled for 0.2-0.35 s (seen on these shared machines when a DDS participant joins,
        as this test's own; README, Safety) trips the controller's watchdog before the motion: the designed answer,
        but not what these tests are about, so the controller is enabled again and paper1 sent once more."""
        assert graph.wait_line(r"\[feedback_controller\]: tracking$", timeout), graph.output
        assert self.ros.wait_matched(self.request, 10.0)
        for attempt in (1, 2):
            trips = graph.output.count("watchdog:")
            stopped = lambda: graph.output.count("watchdog:") > trips  # noqa: E731
            self.request.publish(String(data="paper1"))
            assert self.ros.wait_for(lambda: self.speed() > 0.2 or stopped(), 20.0), graph.output
            if not stopped():
                return
            assert attempt == 1 and self.speed() < 0.05, "the controller stopped: " + graph.output
            print("a graph process stalled before the motion (watchdog stop); resync and enable once more")
            # the generator streamed the stopped plan on: its reference first back to where the load rests (as an
            # operator does, docs/deployment.md), else ~/enable is refused for the desired state far away
            resync = self.ros.helper.create_client(Trigger, "/trajectory_generator/resync")
            assert self.ros.wait_for(lambda: self.ros.call(resync, Trigger.Request()).success, 10.0), graph.output
            enable = self.ros.helper.create_client(SetBool, "/feedback_controller/enable")
            assert self.ros.wait_for(lambda: self.ros.call(enable, SetBool.Request(data=True)).success, 10.0), \
                graph.output

    def rest_after(self, seconds: float) -> tuple:
        """Record ``seconds`` more; (largest trolley / hoist speed over the last 0.3 s, swing amplitude in rad)."""
        self.ros.spin_for(seconds)
        tail = self.truth.msgs[-30:]
        v = max(max(abs(m.velocity[0]), abs(m.velocity[1])) for m in tail)
        phi = max(np.hypot(m.position[2], m.velocity[2] * np.sqrt(m.position[1] / 9.81)) for m in tail)
        return v, phi


def _graph_cmd(*args) -> list:
    exe = os.path.join(os.path.dirname(sys.executable), GRAPH_EXECUTABLE)
    base = [exe] if INSTALLED else [sys.executable, "-m", "crane_sc.nodes.one_process"]
    return [*base, *args]


_GRAPH_ROS_ARGS = ["--ros-args", "--params-file", str(params_file()), "-p", "feedback_controller:autostart:=true"]


def test_a_callback_that_raises_in_crane_graph_stops_the_crane_and_ends_the_process(ros, launcher, tmp_path):  # noqa: F811
    """crane_graph next to a separate crane_sim (real time): the estimator's callback raises at speed. The process
    logs which node raised and why, the controller stops the crane swing-aware, the last command on the wire is an
    exact zero, and the process exits with code 1; the crane comes to rest."""
    crane = _Crane(ros, launcher)
    script = tmp_path / "inject.py"
    script.write_text(_INJECT)
    graph = launcher.spawn([sys.executable, str(script), "--without", "crane_sim", *_GRAPH_ROS_ARGS],
                           deadline_s=60.0, cwd=REPO)
    crane.start_paper1(graph)
    t0 = time.monotonic()
    assert ros.wait_for(lambda: graph.proc.poll() is not None, 20.0), graph.output
    code, ended = graph.wait(5.0), time.monotonic() - t0
    v, phi = crane.rest_after(1.5)
    last = list(crane.cmds.last.data)
    print(f"\ncrane_graph: the estimator raised at speed; exit {code} after {ended:.2f} s, last command {last}, "
          f"drives {v:.1e} m/s and swing {phi:.4f} rad 1.5 s later")
    assert code == EXIT_ERROR, graph.output
    assert re.search(r"swing_estimator raised RuntimeError: injected fault; stopping the crane", graph.output), \
        graph.output
    assert "Traceback" in graph.output and "stopped swing-aware" in graph.output, graph.output
    assert last == [0.0, 0.0] and v < 1e-3, (last, v)
    assert phi < 0.02, phi


def test_a_killed_crane_graph_is_stopped_by_the_driver_watchdog(ros, launcher):  # noqa: F811
    """SIGKILL to crane_graph at speed: nothing in it can act; the driver's watchdog (crane_sim
    driver.command_timeout, 0.1 s) zeroes the drives, which stop within their acceleration limits."""
    crane = _Crane(ros, launcher)
    graph = launcher.spawn(_graph_cmd("--without", "crane_sim", *_GRAPH_ROS_ARGS), deadline_s=60.0, cwd=REPO)
    crane.start_paper1(graph)
    v_kill, t_kill = crane.speed(), stamp_ns(crane.truth.last.header.stamp)
    n_cmd = len(crane.cmds)
    graph.send(signal.SIGKILL)
    assert graph.wait(10.0) == -signal.SIGKILL
    t0 = time.monotonic()
    # the drives at rest in a state stamped later than 0.1 s watchdog + v / 3 m/s^2 + 0.2 s for the drives' time
    # constants after the kill. (Seen once under the whole suite: no state from crane_sim for a while after the
    # kill - Fast DDS between a killed participant and the living ones - so the wait is on crane_sim's own
    # stamps, with 15 s of wall time for it.)
    t_rest = t_kill + int((0.1 + v_kill / 3.0 + 0.2) * 1e9)

    def at_rest() -> bool:
        m = crane.truth.last
        return stamp_ns(m.header.stamp) > t_rest and max(abs(m.velocity[0]), abs(m.velocity[1])) < 1e-3

    assert ros.wait_for(at_rest, 15.0), (v_kill, list(crane.truth.last.velocity), crane.sim.proc.poll())
    waited = time.monotonic() - t0
    print(f"\ncrane_graph killed at {v_kill:.3f} m/s: the drives at rest {(t_rest - t_kill) * 1e-9:.2f} s later "
          f"(crane_sim's time; seen {waited:.2f} s of wall time after the kill)")
    assert len(crane.cmds) <= n_cmd + 5 and crane.sim.proc.poll() is None
