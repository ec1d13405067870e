"""``crane_graph``: the crane_sc nodes as separate rclpy nodes in one process, on one executor.

    crane_graph [--without NODE ...] --ros-args --params-file config/crane_sc.yaml [-p node:name:=value ...]

The nodes of crane_sc.registry (all of them, or all but those left out: ``--without crane_sim`` next to a real
crane driver) are built in the data-flow order and spun by one executor in the main thread (runner.run_nodes,
executor.LeanExecutor). Node names, topics, services and parameters are those of the five processes of
``ros2 run``, so the two modes are interchangeable: the same parameters file, the same remappings. Every
``--ros-args`` argument reaches every node of the process, so an override meant for one node is written
``-p node_name:name:=value`` (a plain ``-p name:=value`` sets it on every node that declares it).

Messages between the nodes still go through DDS (rclpy has no intra-process transport), but one interpreter, one
executor wake-up per event instead of five processes polling, and no per-process Python and DDS overhead make
the graph cheaper (measured in ``make bench``).

Faults: a callback that raises is logged with its node and traceback, that node is taken out of the executor,
the feedback controller (if it runs here) stops the crane - swing-aware when it can, ending on an exact zero
command - and the process exits with code 1 (runner._safe_stop). Killed, the process stops publishing; the
driver's command watchdog (crane_sim's ``driver.command_timeout``) stops the drives.
"""
from __future__ import annotations

import argparse
import sys

from ..registry import GRAPH_EXECUTABLE, NODE_NAMES, entry

__all__ = ["main", "build_parser", "selected_nodes"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=GRAPH_EXECUTABLE, description=__doc__.splitlines()[0],
                                 epilog="ROS arguments follow --ros-args (--params-file, -p node:name:=value, -r).")
    ap.add_argument("--without", action="append", default=[], choices=NODE_NAMES, metavar="NODE",
                    help=f"do not run NODE here (repeatable; one of {', '.join(NODE_NAMES)})")
    return ap


def selected_nodes(without=()) -> list:
    """Names of the nodes to run, in the registry's order; ValueError if nothing is left."""
    names = [n for n in NODE_NAMES if n not in set(without)]
    if not names:
        raise ValueError("every node is left out: nothing to run")
    return names


def main(args=None) -> int:
    from rclpy.utilities import remove_ros_args

    from .runner import EXIT_CONFIG, run_nodes

    argv = sys.argv if args is None else list(args)
    ap = build_parser()
    opts = ap.parse_args(remove_ros_args(argv)[1:])
    try:
        names = selected_nodes(opts.without)
    except ValueError as exc:
        print(f"{GRAPH_EXECUTABLE}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    return run_nodes([entry(n).load() for n in names], argv)


if __name__ == "__main__":
    sys.exit(main())
