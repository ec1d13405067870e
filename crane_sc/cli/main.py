"""``crane-sc``: tools of the crane_sc package; all but ``demo`` run offline without ROS."""
from __future__ import annotations

import argparse
import sys

from ..core.feasibility import InfeasibleTrajectoryError
from ..core.params import ParameterError
from ..core.solvers import SolverError
from ..core.trajectory import TrajectoryError
from . import compare, demo, feedforward, identify, plot, reproduce, simulate
from .common import CLIError

SUBCOMMANDS = (feedforward, simulate, reproduce, compare, identify, plot, demo)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="crane-sc", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    for mod in SUBCOMMANDS:
        mod.add_parser(sub)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (CLIError, TrajectoryError, ParameterError) as exc:
        print(f"crane-sc: error: {exc}", file=sys.stderr)
        return 2
    except InfeasibleTrajectoryError as exc:
        print(f"crane-sc: {exc}", file=sys.stderr)
        return 3
    except SolverError as exc:
        print(f"crane-sc: solver failed: {exc}", file=sys.stderr)
        return 4


if __name__ == "__main__":
    sys.exit(main())
