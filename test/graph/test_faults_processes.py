"""The watchdogs with every node in a process of its own (issue 12: the fault tests in both modes).

The in-process fault suites (test_faults*) run the nodes on one executor, as crane_graph does, and
test_one_process kills and breaks a real crane_graph process. Here the four control nodes run as separate
processes, as ``ros2 run`` starts them, next to a crane_sim process in real time (the driver), and one of them is
killed with SIGKILL at speed: nothing of it can say goodbye, the controller's own watchdog must notice the silence
within input_timeout (0.1 s) and stop the crane swing-aware, ending on an exact zero command.
"""
from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from crane_sc.bringup.processes import params_file
from crane_sc.registry import NODES
from test_faults import assert_commands_safe
from test_one_process import _Crane

#: the log line's wall-clock stamp, e.g. "[ERROR] [1797643560.059610111] [feedback_controller]: stopping: ..."
_STAMP = r"\[(\d+\.\d+)\] \[feedback_controller\]: "


def _outputs(crane, procs) -> str:
    """Every process's output, for a failure message: which one stalled or complained."""
    return "\n".join(f"--- {name}:\n{p.output}" for name, p in {"crane_sim": crane.sim, **procs}.items())


def _crane_at_speed(ros, launcher):  # noqa: F811
    """crane_sim (real time) and the four control nodes as processes, paper1 running at > 0.5 m/s: (crane, every
    command, processes). A process stalled for longer than input_timeout before the kill (DDS shared memory when
    processes join: README, Known limitation) gets the designed answer - a watchdog stop, or no start from an estimate
    that went stale - but that is not what this test is about: it is reported and the setup runs once more (a
    second stall fails the test)."""
    for attempt in (1, 2):
        crane = _Crane(ros, launcher)   # crane_sim in real time: the driver
        # every command, to check the rate limit across the stop (reliable and deep: the publisher is reliable)
        every_cmd = ros.recorder(Float64MultiArray, "/velocity_controller/commands",
                                 QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE))
        args = ["--params-file", str(params_file()), "-p", "feedback_controller:autostart:=true"]
        procs = {n.name: launcher.start(n.module, args, deadline_s=90.0) for n in NODES if n.name != "crane_sim"}
        ctl = procs["feedback_controller"]
        try:
            crane.start_paper1(ctl)
            assert ros.wait_for(lambda: crane.speed() > 0.5, 20.0), "paper1 did not reach 0.5 m/s"
            assert "stopping:" not in ctl.output, "the controller stopped before the kill"
            return crane, every_cmd, procs
        except AssertionError as exc:
            # a stall at speed trips the watchdog; one at the start (every process joining at once: README, Known
            # limitation) leaves the estimator re-initialised with the swing unknown, so tracking never starts
            stalled = attempt == 1 and re.search(r"(stopping|stopped): watchdog: .* older than|"
                                                 r"state estimate dropped \(stamp_stale\)", ctl.output)
            if not stalled:
                raise AssertionError(f"{exc}\n{_outputs(crane, procs)}") from None
            print(f"\nthe machine stalled a process before the kill ({stalled.group(0)}); setting up once more")
            for p in [crane.sim, *procs.values()]:
                p.stop()


@pytest.mark.parametrize("victim, reason", [("swing_estimator", "state estimate"), ("sc_feedforward", "feedforward")])
def test_a_killed_node_process_is_noticed_within_the_timeout_and_the_crane_stops_swing_aware(
        ros, launcher, victim, reason):  # noqa: F811
    crane, every_cmd, procs = _crane_at_speed(ros, launcher)
    v_kill, t_kill = crane.speed(), time.time()
    procs[victim].send(signal.SIGKILL)
    ctl = procs["feedback_controller"]
    assert ros.wait_for(lambda: "stopped swing-aware" in ctl.output, 20.0), ctl.output   # (spinning: recording)
    v, phi = crane.rest_after(1.5)
    m = re.search(_STAMP + r"stopping: watchdog: " + reason + r" older than 0\.1 s", ctl.output)
    assert m, ctl.output
    noticed = float(m.group(1)) - t_kill
    last = list(crane.cmds.last.data)
    print(f"\n{victim} killed at {v_kill:.2f} m/s: the controller stopped {noticed:.3f} s later (wall), last "
          f"command {last}, drives {v:.1e} m/s and swing {phi:.4f} rad 1.5 s after the stop")
    # the watchdog trips at the first period more than 0.1 s after the last input, which came up to a period or two
    # before the kill; the processes run at normal scheduling on a shared machine: up to 0.2 s more for the
    # controller to be scheduled (measured 0.100-0.105 s)
    assert 0.07 < noticed < 0.3, noticed
    assert last == [0.0, 0.0] and v < 1e-3 and phi < 0.01, (last, v, phi)
    assert_commands_safe(np.array([list(c.data) for c in every_cmd.msgs]))
    assert all(p.proc.poll() is None for name, p in procs.items() if name != victim)   # nobody else died
