"""``crane-sc demo``: the whole ROS 2 graph on the simulated crane (crane_sc.bringup), paper trajectory 1 with
SC+LQR; prints the tracking and timing summary, writes CSV / JSON / PNG and judges its own accuracy: the run fails
(exit code 1, with the reason) when the load leaves the path by more than ``--max-error`` (10 mm by default;
measured 1.5-3.7 mm).

Sim time by default: crane_sim is the clock and steps in lockstep with the commands, so the five nodes and their
DDS traffic run exactly as in real time, only as fast as the machine answers, and the result does not depend on
how busy the machine is. ``--real-time`` runs them against the wall clock at 100 Hz: that needs the CPU for it
(README, graph performance: about 0.6 of a core on a quiet 2-core machine); a machine that cannot keep up is
found by the watchdogs, which stop the crane with the reason, and the run fails.

One process for the five nodes by default (crane_graph, ``--processes`` for five): the same nodes, topics and
parameters, at less CPU and jitter (README, graph performance; ``make bench``).

Normal scheduling by default, also as root: a real-time process that spins could starve everything else.
``--rt-priority N`` runs the nodes' executor threads with SCHED_FIFO, bounded (crane_sc.nodes.realtime).
"""
from __future__ import annotations

import argparse

#: the demo's tracking bound in m (its measured runs: 1.5-3.7 mm max load error)
DEMO_MAX_ERROR = 0.01


def add_parser(sub) -> None:
    from ..bringup.graph import add_arguments

    ap = sub.add_parser("demo", help="run the ROS 2 graph (five nodes, one process) on the simulated crane",
                        description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(ap, out_dir="results/demo")
    ap.add_argument("--real-time", dest="sim_time", action="store_false",
                    help="run against the wall clock at the control rate instead of the default sim time")
    ap.add_argument("--processes", dest="one_process", action="store_false",
                    help="one process per node instead of the default one process for the graph (crane_graph)")
    ap.set_defaults(run=run, max_error=DEMO_MAX_ERROR, parser=ap, sim_time=True, one_process=True)


def run(args) -> int:
    from ..bringup.graph import check_arguments, run as run_graph

    check_arguments(args.parser, args)
    return run_graph(args)
