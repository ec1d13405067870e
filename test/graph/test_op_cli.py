"""``crane-sc op`` against a running one-process graph (real time, this machine), and without one (issue 14).

A new user without the ros2 CLI had no way to enable, send a goal, stop or see the crane from a shell, and a plan
sent before ~/enable was accepted and streamed while the crane stood still."""
import os
import re
import subprocess
import sys
import time

from crane_sc.bringup.processes import params_file
from ros_harness import INSTALLED, REPO
from test_one_process import _graph_cmd


def op(*args, timeout=60.0, env=None):
    """``crane-sc op ARGS``: the installed tool under `make test`, else the source tree's."""
    base = [os.path.join(os.path.dirname(sys.executable), "crane-sc")] if INSTALLED else \
        [sys.executable, "-m", "crane_sc.cli.main"]
    t = time.monotonic()
    r = subprocess.run([*base, "op", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO, env=env)
    print(f"[{time.monotonic() - t:.2f} s] crane-sc op {' '.join(args)}")
    return r


def test_the_operator_command_line_drives_the_graph(launcher):  # noqa: F811
    graph = launcher.spawn(_graph_cmd("--ros-args", "--params-file", str(params_file()),
                                      "-p", "trajectory_generator:planning.hold_time:=0.5"), deadline_s=150.0, cwd=REPO)
    r = op("--timeout", "30", "watch", "--count", "2", "--period", "0.2")   # (status: one frame, below)
    print(f"\n$ crane-sc op watch --count 2\n{r.stdout}{r.stderr}")
    assert r.returncode == 0, r.stdout + r.stderr + graph.output[-2000:]
    assert r.stdout.count("controller: stopped: disabled (waiting for ~/enable)") == 2, r.stdout
    assert all(f"{n} " in r.stdout for n in ("trajectory_generator", "sc_feedforward", "feedback_controller",
                                             "swing_estimator", "crane_sim")), r.stdout
    m = re.search(r"load \(estimate\): x (\S+) m, z (\S+) m", r.stdout)
    assert m, r.stdout
    x, z = float(m.group(1)), float(m.group(2))
    assert abs(x - 15.0) < 5e-3 and abs(z - 4.0) < 5e-3, r.stdout   # crane_sim's initial load position
    # a plan before ~/enable waits for the controller (planning.hold_time, 0.5 s here), then is refused with the
    # reason
    r = op("run", "paper1")
    print(f"$ crane-sc op run paper1\n{r.stdout}{r.stderr}")
    assert r.returncode == 1 and "waiting" in r.stdout and "refused" in r.stdout, r.stdout + r.stderr
    assert "did not track within 0.5 s" in r.stdout and "call /feedback_controller/enable first" in r.stdout
    r = op("enable")
    assert r.returncode == 0 and r.stdout.startswith("enable: ok: tracking"), r.stdout + r.stderr
    r = op("goal", "14.5", "4.5", "--wait", timeout=90.0)
    print(f"$ crane-sc op goal 14.5 4.5 --wait\n{r.stdout}{r.stderr}")
    assert r.returncode == 0 and "accepted" in r.stdout and "finished" in r.stdout, r.stdout + r.stderr
    # parameters: checked against the node's table first, then the node's own refusal (only while stopped)
    r = op("set", "feedback_controller", "mode", "smc")
    assert r.returncode == 1 and "refused" in r.stdout and "only while stopped" in r.stdout, r.stdout + r.stderr
    r = op("set", "feedback_controller", "mode", "fuzzy")
    assert r.returncode == 2 and "must be one of" in r.stderr, r.stderr
    r = op("stop")
    assert r.returncode == 0 and r.stdout.startswith("stop: ok"), r.stdout + r.stderr
    r = op("set", "feedback_controller", "mode", "smc")
    assert r.returncode == 0 and "ok" in r.stdout, r.stdout + r.stderr
    # the controller's lifecycle through its standard services (a refused or lost transition:
    # test_op_lifecycle_answers, and an invalid one at the node: test_node_feedback_lifecycle)
    r = op("lifecycle", "deactivate")
    assert r.returncode == 0 and r.stdout.startswith("deactivate: ok") and \
        r.stdout.endswith("feedback_controller: inactive\n"), r.stdout + r.stderr
    r = op("lifecycle", "activate")
    assert r.returncode == 0 and r.stdout.endswith("feedback_controller: active\n"), r.stdout + r.stderr
    # no graph (domain 0: the test runs pick 1-101, conftest): a clear error naming what was not found
    env = {**os.environ, "ROS_DOMAIN_ID": "0"}
    r = op("--timeout", "1", "status", env=env)
    assert r.returncode == 2 and "no crane_sc graph found: nothing on /diagnostics" in r.stderr, r.stderr
