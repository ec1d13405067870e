"""``crane-sc demo``: the whole ROS 2 graph on the simulated crane (crane_sc.bringup), paper trajectory 1 with
SC+LQR in real time by default; prints the tracking and timing summary and writes CSV / JSON / PNG."""
from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    from ..bringup.graph import add_arguments

    ap = sub.add_parser("demo", help="run the ROS 2 graph (five nodes) on the simulated crane",
                        description=__doc__, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(ap, out_dir="results/demo")
    ap.set_defaults(run=run)


def run(args) -> int:
    from ..bringup.graph import run as run_graph

    return run_graph(args)
