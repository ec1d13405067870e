"""Accuracy of the servo-constraint solutions against the flatness reference (Sect. 6.1, Fig. 2 and 3).

e(t) = max_i |u_d,i(t) - u_flat,i(t)| (Eq. 53) and e_max = max_t e(t) (Eq. 54), with u_d,k compared with
u_flat(t_k) at its own solution point.
"""
from __future__ import annotations

import numpy as np

from ..core.flatness import flat_state
from ..core.params import CraneParams
from ..core.solvers import SolverDivergedError, make_solver
from ..core.trajectory import RestToRestPolyline, paper_trajectory
from .parallel import default_jobs, run_all

__all__ = ["FIG2_DTS", "error_history", "emax_sweep", "drift_study"]

#: step sizes of Fig. 2 in s (50 ms down to 0.5 ms)
FIG2_DTS = (0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.0005)


def error_history(traj, formulation: str, params: CraneParams, dt: float, newton_max: int = 1):
    """(t, e(t) of Eq. 53, solution) for one formulation on one trajectory."""
    sol = make_solver(formulation, params, dt, newton_max).solve(traj)
    uf = np.array([flat_state(traj.sample(t), params).u for t in sol.t])
    return sol.t, np.max(np.abs(sol.u - uf), axis=1), sol


def _emax_row(traj, f: str, params: CraneParams, dt: float, nm: int) -> dict:
    row = dict(formulation=f, newton_max=nm, dt=dt, e_max=None, iterations_max=None, diverged=None)
    try:
        _, e, sol = error_history(traj, f, params, dt, nm)
        row.update(e_max=float(e.max()), iterations_max=int(sol.iterations.max()))
    except SolverDivergedError as exc:
        row["diverged"] = str(exc)
    return row


def emax_sweep(traj=None, params: CraneParams | None = None, dts=FIG2_DTS,
               formulations=("gc3", "rc3", "gc5", "rc5"), newton=(1, 10), progress=None, jobs: int | None = None):
    """e_max (Eq. 54) for each formulation, Newton limit and step size (Fig. 2), on ``jobs`` processes (default:
    one per core; 1: in this process). Every run is independent, so the rows are the same either way.

    Returns a list of dicts {formulation, newton_max, dt, e_max, iterations_max, diverged (str or None)} in the
    order formulation, Newton limit, step size.
    """
    traj = traj or paper_trajectory("paper1")
    params = params or CraneParams()
    cases = [(f, nm, dt) for f in formulations for nm in newton for dt in dts]

    def report(i, done, _row):
        if progress:
            f, nm, dt = cases[i]
            progress(done, len(cases), f"{f} imax={nm} dt={dt * 1e3:g} ms")

    return run_all(_emax_row, [(traj, f, params, dt, nm) for f, nm, dt in cases],
                   default_jobs() if jobs is None else int(jobs), report)


def drift_study(params: CraneParams | None = None, dt: float = 0.01, cycles: int = 15,
                formulations=("gc3", "rc3")):
    """Fig. 3: the error does not grow over a long run.

    Drives the load back and forth along trajectory 1 ``cycles`` times (2 x cycles x 10 s) and reports, per
    formulation, e(t), the per-segment e_max, the ratio of the last cycle's e_max to the first's, and the
    servo-constraint residual |h(y_k) - z_d(t_k)| (the constraint is imposed at position level in each step, so
    the algebraic variables cannot drift off; with one Newton step it holds to the linearisation error).
    """
    params = params or CraneParams()
    p1 = paper_trajectory("paper1")
    pts = [p1.start, p1.goal] * cycles + [p1.start]
    traj = RestToRestPolyline(pts, durations=[p1.tf] * (len(pts) - 1), name="paper1 back and forth")
    out = {"tf": traj.tf, "segment_tf": p1.tf, "formulations": {}}
    for f in formulations:
        t, e, sol = error_history(traj, f, params, dt)
        z = np.array([traj.sample(ti)[0] for ti in t])
        hx = sol.y[:, 0] + sol.y[:, 1] * np.sin(sol.y[:, 2])
        hz = sol.y[:, 1] * np.cos(sol.y[:, 2])
        pos_err = np.hypot(hx - z[:, 0], hz - z[:, 1])
        seg = np.minimum((t // p1.tf).astype(int), len(pts) - 2)
        seg_emax = [float(e[seg == k].max()) for k in range(len(pts) - 1)]
        # one cycle = lowering (p0 -> pf) and hoisting back; compare the first cycle with the last
        first, last = max(seg_emax[:2]), max(seg_emax[-2:])
        out["formulations"][f] = dict(t=t, e=e, segment_emax=seg_emax, position_residual_max=float(pos_err.max()),
                                      first_last_ratio=last / first)
    return out
