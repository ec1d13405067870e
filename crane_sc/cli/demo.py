"""``crane-sc demo``: the whole ROS 2 graph on the simulated crane (crane_sc.bringup), paper trajectory 1 with
SC+LQR in real time by default; prints the tracking and timing summary and writes CSV / JSON / PNG.

Run as root (as ``make demo`` is on these machines) the node processes get SCHED_FIFO priority 20 unless
``--rt-priority`` says otherwise: on a shared machine, normal scheduling let the 30 ms input watchdog trip now and
then (measured p99 command jitter 1.5-6.7 ms normal, 0.5-0.9 ms FIFO).
"""
from __future__ import annotations

import argparse
import os

#: SCHED_FIFO priority of the demo's node processes when the user may use it
DEMO_RT_PRIORITY = 20


def add_parser(sub) -> None:
    from ..bringup.graph import add_arguments

    ap = sub.add_parser("demo", help="run the ROS 2 graph (five nodes) on the simulated crane",
                        description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(ap, out_dir="results/demo")
    ap.set_defaults(run=run)


def run(args) -> int:
    from ..bringup.graph import run as run_graph

    if args.rt_priority is None and hasattr(os, "geteuid") and os.geteuid() == 0 and not args.sim_time:
        args.rt_priority = DEMO_RT_PRIORITY
        print(f"crane-sc demo: node processes run with SCHED_FIFO priority {DEMO_RT_PRIORITY}", flush=True)
    return run_graph(args)
