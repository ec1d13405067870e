"""crane_bringup --rt-priority: the node's executor thread really runs with SCHED_FIFO, its DDS threads do not
(crane_sc.nodes.realtime), and the process is gone afterwards."""
import os
import time

import pytest

from crane_sc.bringup.processes import GraphProcesses

RESET = getattr(os, "SCHED_RESET_ON_FORK", 0)


def _policies(pid: int) -> dict:
    """thread id -> (scheduling policy, priority) of every thread of ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = (os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority)
        except OSError:   # the thread ended meanwhile
            pass
    return out


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_node_executor_thread_runs_with_fifo_priority_and_the_dds_threads_do_not(tmp_path):
    procs = GraphProcesses(tmp_path, rt_priority=20)
    try:
        node = procs.start("trajectory_generator", "crane_sc.nodes.trajectory_generator", [])
        deadline = time.monotonic() + 20.0   # the node enters real time once it is set up and spins
        while time.monotonic() < deadline and _policies(node.pid).get(node.pid, (0,))[0] & ~RESET != os.SCHED_FIFO:
            assert node.poll() is None, "the node died"
            time.sleep(0.1)
        pol = _policies(node.pid)
        # the main thread runs the executor; reset-on-fork: the planning process it starts runs at normal priority
        assert pol[node.pid] == (os.SCHED_FIFO | RESET, 20), pol
        others = [p for t, p in pol.items() if t != node.pid]
        assert others and all(p[0] & ~RESET == os.SCHED_OTHER for p in others), pol   # the DDS threads: normal
    finally:
        procs.stop_all()
    assert node.poll() is not None
