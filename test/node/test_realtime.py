"""Real-time scheduling that cannot starve the machine (issue 10, case 5; crane_sc.nodes.realtime), the parameters
no node takes at run time (case 4), and the demo's defaults.

Seen once: a graph at SCHED_FIFO 20 (the whole process, DDS threads included) spun at 95 % CPU in a Fast DDS thread
for 11 minutes and ignored SIGTERM. Now only the executor thread is real time, a spinning real-time thread is
demoted (RLIMIT_RTTIME's SIGXCPU, and a CPU budget), and the demo runs at normal scheduling unless asked.
Real-time scheduling needs root or CAP_SYS_NICE (CI runs as root); without it these tests skip.
"""
import os
import subprocess
import sys
import textwrap

import pytest
from rclpy.parameter import Parameter

from ros_harness import node_classes

CAN_RT = hasattr(os, "SCHED_FIFO") and os.geteuid() == 0
needs_rt = pytest.mark.skipif(not CAN_RT, reason="SCHED_FIFO needs root or CAP_SYS_NICE")


def _child(code: str, timeout: float = 20.0):
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          timeout=timeout)


@needs_rt
def test_a_real_time_thread_that_spins_is_demoted_by_rlimit_rttime():
    """A busy loop at SCHED_FIFO (priority 1): after 0.2 s of CPU without blocking the kernel's SIGXCPU demotes
    the thread to normal scheduling; the process goes on and ends normally."""
    r = _child("""
        import os, time
        from crane_sc.nodes.realtime import enter_realtime
        assert enter_realtime(1, log=print, soft_s=0.2, hard_s=5.0)
        t0 = time.monotonic()
        while os.sched_getscheduler(0) != os.SCHED_OTHER and time.monotonic() - t0 < 3.0:
            pass   # spin: never blocks
        print("demoted after %.2f s" % (time.monotonic() - t0), os.sched_getscheduler(0) == os.SCHED_OTHER)
    """)
    assert r.returncode == 0, r.stderr
    assert "RLIMIT_RTTIME" in r.stdout and "True" in r.stdout, r.stdout
    t = float(r.stdout.split("demoted after ")[1].split(" s")[0])
    assert 0.15 < t < 1.5, r.stdout


@needs_rt
def test_a_real_time_thread_over_its_cpu_budget_is_demoted():
    """Blocking briefly now and then (so RLIMIT_RTTIME never fires) but busy 90 % of the time: two 0.2 s windows
    over a budget of 50 % demote it."""
    r = _child("""
        import os, time
        from crane_sc.nodes.realtime import CpuBudget, enter_realtime
        assert enter_realtime(1, log=print)
        budget, t0 = CpuBudget(0.5, window_s=0.2), time.monotonic()
        while budget.active and time.monotonic() - t0 < 3.0:
            t1 = time.monotonic()
            while time.monotonic() - t1 < 0.009:
                pass
            time.sleep(0.001)
            budget.check()
        print("demoted after %.2f s" % (time.monotonic() - t0), os.sched_getscheduler(0) == os.SCHED_OTHER)
    """)
    assert r.returncode == 0, r.stderr
    assert "over its budget" in r.stdout and "True" in r.stdout, r.stdout


def _policies(pid: int) -> dict:
    """thread id -> (name, scheduling policy) of the process ``pid`` (field 41 of /proc/<pid>/task/<tid>/stat)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as fh:
                head, tail = fh.read().rsplit(")", 1)
        except OSError:
            continue
        out[int(tid)] = (head.split("(", 1)[1], int(tail.split()[38]))
    return out


@needs_rt
def test_only_the_executor_thread_of_a_node_runs_real_time(launcher):  # noqa: F811
    """realtime.priority: SCHED_FIFO for the executor (main) thread only, not for the DDS threads; the
    generator's planning process runs at normal scheduling."""
    p = launcher.start("crane_sc.nodes.trajectory_generator", ["-p", "realtime.priority:=5"], deadline_s=60.0)
    assert p.wait_output("executor thread at SCHED_FIFO priority 5", 30.0), p.output
    assert p.wait_output("running", 10.0), p.output
    threads = _policies(p.proc.pid)
    fifo = {tid: name for tid, (name, pol) in threads.items() if pol == os.SCHED_FIFO}
    print(f"\n{len(threads)} threads; real time: {fifo}")
    assert list(fifo) == [p.proc.pid], threads       # the main thread alone
    assert len(threads) > 3                           # (the DDS threads exist, at normal scheduling)
    children = [int(c) for c in open(f"/proc/{p.proc.pid}/task/{p.proc.pid}/children").read().split()]
    assert children and all(pol != os.SCHED_FIFO for c in children for _, pol in _policies(c).values())
    assert p.stop() == 0, p.output


def test_use_sim_time_cannot_be_changed_at_run_time(ros):  # noqa: F811
    """Issue 10, case 4: switching use_sim_time at run time stopped the controller for good and froze crane_sim."""
    for name, cls in node_classes().items():
        node = ros.add(cls)
        (res,) = node.set_parameters([Parameter("use_sim_time", value=True)])
        assert not res.successful and "fixed at start" in res.reason, (name, res.reason)
        assert node.get_parameter("use_sim_time").value is False


def test_the_demo_runs_at_normal_scheduling_in_sim_time_in_one_process_and_judges_its_accuracy_by_default():
    from crane_sc.cli.main import build_parser

    args = build_parser().parse_args(["demo"])
    assert args.rt_priority is None and args.max_error == 0.01 and args.sim_time is True
    assert build_parser().parse_args(["demo", "--real-time"]).sim_time is False
    # one process for the graph by default (the cheaper mode in make bench), five with --processes
    assert args.one_process is True and build_parser().parse_args(["demo", "--processes"]).one_process is False
