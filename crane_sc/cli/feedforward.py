"""``crane-sc feedforward``: the servo-constraint (or flatness) feedforward of one trajectory, as CSV."""
from __future__ import annotations

import sys

import numpy as np

from ..core.feasibility import check_trajectory
from ..core.flatness import flat_state
from ..core.params import CraneParams
from ..core.solvers import FORMULATIONS, make_solver
from . import bridge
from .common import (CLIError, add_trajectory_args, crane_from_args, positive, time_step, trajectory_from_args,
                     write_table)

COLUMNS = ("t", "u_s", "u_l", "s", "l", "phi", "ds", "dl", "dphi", "rope_force")


def add_parser(sub) -> None:
    ap = sub.add_parser("feedforward", help="compute the feedforward for a trajectory and write a CSV",
                        description="Solve the servo-constraint problem (Sect. 3-4) for one trajectory. Row k "
                                    "is the solution point at t_k; hold u of row k+1 over [t_k, t_k+1).")
    add_trajectory_args(ap)
    ap.add_argument("--dt", type=time_step, default=0.01, help="step size in s, in (0, 1] (default %(default)s)")
    ap.add_argument("--formulation", choices=(*FORMULATIONS, "flat"), default="gc3",
                    help="servo-constraint formulation, or the analytic flatness reference (default %(default)s)")
    ap.add_argument("--newton-max", type=int, default=1,
                    help="Newton iterations per step; 1 = linear implicit Euler (default %(default)s)")
    ap.add_argument("--tol", type=positive, default=1e-9, help="Newton tolerance ||F||_max (Eq. 35)")
    ap.add_argument("--out", default="-", help="CSV file (default: standard output)")
    ap.add_argument("--no-check", action="store_true", help="skip the feasibility check against the limits")
    ap.set_defaults(run=run)


def feedforward_table(traj, formulation: str, params: CraneParams, dt: float, newton_max: int = 1,
                      tol: float = 1e-9) -> np.ndarray:
    """(N, 10) array with the columns of ``COLUMNS``."""
    if formulation == "flat":
        t = dt * np.arange(int(round(traj.tf / dt)) + 1)
        rows = []
        for ti in t:
            fs = flat_state(traj.sample(ti), params)
            rows.append((ti, *fs.u, *fs.y, *fs.v, fs.rope_force))
        return np.array(rows)
    sol = make_solver(formulation, params, dt, newton_max, tol).solve(traj)
    return np.column_stack([sol.t, sol.u, sol.y, sol.v, sol.rope_force])


def run(args) -> int:
    if not 1 <= args.newton_max <= 100:
        raise CLIError("--newton-max must be in [1, 100]")
    if bridge.is_bridge(args):
        return bridge.run_feedforward(args)
    _, params, limits = crane_from_args(args)
    traj = trajectory_from_args(args, params, limits, args.dt)
    if not args.no_check:
        report = check_trajectory(traj, params, limits, args.dt)
        if not report.ok:
            print(f"crane-sc: refusing an infeasible trajectory (use --no-check to override): {report}",
                  file=sys.stderr)
            return 3
    table = feedforward_table(traj, args.formulation, params, args.dt, args.newton_max, args.tol)
    write_table(args.out, COLUMNS, table)
    if args.out != "-":
        print(f"wrote {len(table)} rows ({args.formulation}, dt = {args.dt:g} s, tf = {traj.tf:g} s) to {args.out}",
              file=sys.stderr)
    return 0
