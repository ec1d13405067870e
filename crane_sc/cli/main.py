"""``crane-sc``: tools of the crane_sc package; all but ``demo`` and ``op`` run offline without ROS."""
from __future__ import annotations

import argparse
import sys

from .common import CLIError

#: the sub-command modules, imported when the parser is built (``op`` alone imports none of the offline tools:
#: an operator's call answers within a fraction of a second instead of one)
SUBCOMMAND_MODULES = ("feedforward", "simulate", "reproduce", "compare", "identify", "plot", "scene", "demo", "op")


def build_parser(only=None) -> argparse.ArgumentParser:
    import importlib
    ap = argparse.ArgumentParser(prog="crane-sc", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    for name in SUBCOMMAND_MODULES if only is None else (only,):
        importlib.import_module(f"{__package__}.{name}").add_parser(sub)
    return ap


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["op"]:
        args = build_parser("op").parse_args(argv)
        try:
            return args.run(args)
        except CLIError as exc:
            print(f"crane-sc: error: {exc}", file=sys.stderr)
            return 2
    from ..core.feasibility import InfeasibleTrajectoryError
    from ..core.params import ParameterError
    from ..core.solvers import SolverError
    from ..core.trajectory import TrajectoryError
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
