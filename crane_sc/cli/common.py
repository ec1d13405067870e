"""Argument parsing shared by the ``crane-sc`` sub-commands: trajectories, crane parameters, output paths."""
from __future__ import annotations

import argparse
import math
import os

from ..core.params import CraneParams, Limits
from ..core.trajectory import PAPER_TRAJECTORIES, line, paper_trajectory, semicircle

__all__ = ["CLIError", "point", "path_point", "positive", "time_step", "add_trajectory_args", "crane_from_args",
           "trajectory_from_args", "ensure_dir", "output_file", "write_table", "json_clean"]

TRAJECTORY_CHOICES = ("line", "semicircle", *sorted(PAPER_TRAJECTORIES))


class CLIError(Exception):
    """A user error: printed as one line without a traceback, exit code 2."""


def _numbers(text: str, sizes, what: str) -> tuple:
    try:
        p = tuple(float(c) for c in text.split(","))
    except ValueError:
        p = ()
    if len(p) not in sizes:
        raise argparse.ArgumentTypeError(f"expected {what} in metres, got {text!r}") from None
    if not all(math.isfinite(c) for c in p):
        raise argparse.ArgumentTypeError(f"point must be finite, got {text!r}")
    return p


def point(text: str):
    """'X,Z' -> (x, z) in m."""
    return _numbers(text, (2,), "X,Z (e.g. 15,4)")


def path_point(text: str):
    """A trajectory's end: 'X,Z' (the planar crane) or 'X,Y,Z' (--crane bridge) in m."""
    return _numbers(text, (2, 3), "X,Z (or X,Y,Z for --crane bridge; e.g. 15,4)")


def positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def time_step(text: str) -> float:
    """A control period / step size in s: in (0, 1] (what every solver and node accepts)."""
    v = positive(text)
    if v > 1.0:
        raise argparse.ArgumentTypeError(f"expected a step size in (0, 1] s, got {text!r}")
    return v


def add_trajectory_args(ap: argparse.ArgumentParser, default: str = "paper1") -> None:
    g = ap.add_argument_group("trajectory")
    g.add_argument("--trajectory", choices=TRAJECTORY_CHOICES, default=default,
                   help="paper1|paper2|paper3 are the paper's trajectories (Sect. 6); line and semicircle take "
                        "--p0/--pf/--radius/--tf (default: %(default)s)")
    g.add_argument("--p0", type=path_point, help="start load position X,Z in m (z down; X,Y,Z: --crane bridge)")
    g.add_argument("--pf", type=path_point, help="goal load position X,Z in m (line; X,Y,Z: --crane bridge)")
    g.add_argument("--radius", type=positive, help="semicircle radius in m (semicircle goes over the top)")
    g.add_argument("--tf", type=positive, help="transition time in s (default: the paper's, or as fast as the "
                                                  "limits allow with --min-time)")
    g.add_argument("--min-time", action="store_true",
                   help="choose the shortest transition time the kinematic limits allow")
    g.add_argument("--rail", type=point, metavar="S_MIN,S_MAX", default=None,
                   help="trolley rail range in m (default: the crane's; the lab crane's is 0,20: Table 2 says 0,13 "
                        "but the paper's own trajectories 1 and 2 reach 15 m)")
    g.add_argument("--crane", default="lab", metavar="lab|industrial|bridge|FILE",
                   help="the crane: a shipped one (lab: the paper's, industrial: 5 t, config/industrial_crane.yaml; "
                        "bridge: the spatial bridge crane, points X,Y,Z, in feedforward, simulate and compare) or a "
                        "node parameters file (crane_sc.cranes; default %(default)s)")


def crane_from_args(args):
    """(Crane, model params, limits) of --crane and --rail (CLIError with the reason if the file is bad)."""
    from ..cranes import load_crane

    if args.crane == "bridge":
        raise CLIError("--crane bridge (the spatial crane) is in feedforward, simulate and compare only, so far")
    try:
        crane = load_crane(args.crane)
        lim = crane.limits if args.rail is None else crane.limits.with_(s=tuple(args.rail))
    except (OSError, ValueError) as exc:
        raise CLIError(f"--crane {args.crane}: {exc}") from exc
    return crane, crane.params, lim


def trajectory_from_args(args, params: CraneParams, limits: Limits, dt: float, time_margin: float = 1.0):
    """Build the trajectory the arguments describe (with --min-time: the shortest feasible tf times
    ``time_margin``, as the trajectory generator plans a goal with its planning.time_margin)."""
    from ..core.feasibility import min_transition_time

    kind = args.trajectory
    if any(p is not None and len(p) != 2 for p in (args.p0, args.pf)):
        raise CLIError("X,Y,Z points are the bridge crane's (--crane bridge); the planar crane takes X,Z")
    if kind in PAPER_TRAJECTORIES:
        if args.p0 or args.pf or args.radius:
            raise CLIError(f"--p0/--pf/--radius do not apply to {kind}; use --trajectory line|semicircle")
        make = lambda tf: paper_trajectory(kind, tf)  # noqa: E731
        default_tf = PAPER_TRAJECTORIES[kind]["tf"]
    elif kind == "line":
        if args.p0 is None or args.pf is None:
            raise CLIError("--trajectory line needs --p0 X,Z and --pf X,Z")
        make = lambda tf: line(args.p0, args.pf, tf)  # noqa: E731
        default_tf = None
    else:
        if args.p0 is None or args.radius is None:
            raise CLIError("--trajectory semicircle needs --p0 X,Z and --radius R")
        make = lambda tf: semicircle(args.p0, args.radius, tf)  # noqa: E731
        default_tf = None
    if args.min_time:
        tf, _ = min_transition_time(make, params, limits, dt)
        tf *= time_margin
    else:
        tf = args.tf or default_tf
        if tf is None:
            raise CLIError(f"--trajectory {kind} needs --tf T (or --min-time)")
    return make(tf)


def ensure_dir(path: str) -> str:
    """Create the output directory ``path`` (CLIError with the reason if that is impossible)."""
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise CLIError(f"cannot create the output directory {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK):
        raise CLIError(f"the output directory {path} is not writable")
    return path


def output_file(path: str):
    """Open ``path`` for writing a CSV (CLIError with the reason if that is impossible)."""
    try:
        return open(path, "w", newline="")
    except OSError as exc:
        raise CLIError(f"cannot write {path}: {exc.strerror or exc}") from None


def write_table(path: str, columns, table) -> None:
    """The rows of ``table`` under the header ``columns`` as CSV to ``path`` ('-': standard output), 12 digits."""
    import csv
    import sys
    out = sys.stdout if path == "-" else output_file(path)
    try:
        w = csv.writer(out)
        w.writerow(columns)
        for row in table:
            w.writerow([f"{x:.12g}" for x in row])
    finally:
        if out is not sys.stdout:
            out.close()


def json_clean(d: dict) -> dict:
    """``d`` with NaN floats as None (JSON has no NaN; ``null`` = not reached / not available)."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}
