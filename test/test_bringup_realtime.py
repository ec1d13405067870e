"""crane_bringup --rt-priority: node processes really run with SCHED_FIFO (and are gone afterwards)."""
import os

import pytest

from crane_sc.bringup.processes import GraphProcesses


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="SCHED_FIFO needs root here")
def test_node_process_runs_with_fifo_priority(tmp_path):
    procs = GraphProcesses(tmp_path, rt_priority=20)
    try:
        node = procs.start("trajectory_generator", "crane_sc.nodes.trajectory_generator", [])
        assert os.sched_getscheduler(node.pid) == os.SCHED_FIFO
        assert os.sched_getparam(node.pid).sched_priority == 20
    finally:
        procs.stop_all()
    assert node.poll() is not None
