"""Bring up the whole crane_sc graph without ros2 launch: ``crane_bringup`` / ``python -m crane_sc.bringup``.

processes - the five nodes as processes (own process groups, loopback discovery, hard deadline, no leftovers)
recorder  - the recorder node in the bringup process and the evaluation of a recording (metrics, timing)
report    - printed summary, CSV / JSON / PNG
graph     - command line and the run: readiness, plan, record, stop, evaluate
"""
from .graph import build_parser, main, run

__all__ = ["main", "run", "build_parser"]
