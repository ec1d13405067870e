"""``--crane bridge`` of ``crane-sc feedforward``, ``simulate`` and ``compare``: the spatial bridge crane offline
(crane_sc.core.bridge; issue 15). Points are X,Y,Z in m (x along the runway, y along the girder, z down).

Not there yet for the bridge crane (refused with the reason): wind, the swing-damping experiment, the paper's
trajectories (planar), the nodes.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys

import numpy as np

from ..analysis.bridge_loop import CONTROLLERS, noisy_plant, run_bridge_loop
from ..core.bridge import (BridgeLimits, BridgeParams, bridge_flat_state, bridge_min_transition_time,
                           check_bridge_trajectory, line3, make_bridge_solver)
from ..core.feasibility import InfeasibleTrajectoryError
from ..core.solvers import SolverError
from .common import CLIError, ensure_dir, write_table

__all__ = ["BRIDGE", "is_bridge", "run_feedforward", "run_simulate", "run_compare", "COMPARE_SCENARIOS"]

BRIDGE = "bridge"
FF_COLUMNS = ("t", "u_x", "u_y", "u_l", "s_x", "s_y", "l", "phi_x", "phi_y", "ds_x", "ds_y", "dl", "dphi_x", "dphi_y",
              "rope_force")
#: name -> (start, goal, tf): diagonal moves with hoisting; ``fast`` is 13 % above the shortest feasible time
COMPARE_SCENARIOS = {"diagonal": ((10.0, 4.0, 5.0), (13.0, 6.0, 4.0), 6.0),
                     "fast": ((10.0, 4.0, 6.0), (14.0, 8.0, 3.0), 5.0)}
#: name -> drive time-constant factor of the simulated crane against the model
COMPARE_CONDITIONS = {"nominal": 1.0, "drives x1.5": 1.5}
_TITLES = {"nominal": "nominal drives", "drives x1.5": "drives 50 % slower than the model"}


def is_bridge(args) -> bool:
    return getattr(args, "crane", None) == BRIDGE


def _model(args):
    if getattr(args, "rail", None) is not None:
        raise CLIError("--rail is the planar crane's; the bridge crane's runway and girder are BridgeLimits")
    return BridgeParams(), BridgeLimits()


def _trajectory(args, params: BridgeParams, limits: BridgeLimits, dt: float):
    if args.trajectory != "line" or args.radius is not None:
        raise CLIError("--crane bridge takes --trajectory line with --p0 X,Y,Z and --pf X,Y,Z (the paper's "
                       "trajectories and the semicircle are planar)")
    if args.p0 is None or args.pf is None or len(args.p0) != 3 or len(args.pf) != 3:
        raise CLIError("--crane bridge needs --p0 X,Y,Z and --pf X,Y,Z in m (z down)")
    try:
        if args.min_time:
            tf, _ = bridge_min_transition_time(lambda tf: line3(args.p0, args.pf, tf), params, limits, dt)
        elif args.tf is None:
            raise CLIError("--trajectory line needs --tf T (or --min-time)")
        else:
            tf = args.tf
        return line3(args.p0, args.pf, tf)
    except InfeasibleTrajectoryError as exc:
        raise CLIError(f"infeasible goal: {exc}") from None
    except ValueError as exc:
        raise CLIError(str(exc)) from None


def _checked(args, params, limits, dt):
    traj = _trajectory(args, params, limits, dt)
    if not getattr(args, "no_check", False):
        report = check_bridge_trajectory(traj, params, limits, dt)
        if not report.ok:
            print(f"crane-sc: refusing an infeasible trajectory (use --no-check to override): {report}",
                  file=sys.stderr)
            return None
    return traj


def run_feedforward(args) -> int:
    params, limits = _model(args)
    if args.formulation not in ("gc3", "rc3", "flat"):
        raise CLIError(f"--crane bridge has the formulations gc3, rc3 and flat, not {args.formulation}")
    traj = _checked(args, params, limits, args.dt)
    if traj is None:
        return 3
    if args.formulation == "flat":
        rows = []
        for t in args.dt * np.arange(int(round(traj.tf / args.dt)) + 1):
            fs = bridge_flat_state(traj.sample(t), params)
            rows.append((t, *fs.u, *fs.y, *fs.v, fs.rope_force))
        table = np.array(rows)
    else:
        try:
            sol = make_bridge_solver(args.formulation, params, args.dt, args.newton_max, args.tol).solve(traj)
        except SolverError as exc:
            print(f"crane-sc: the solver failed: {exc}", file=sys.stderr)
            return 4
        table = np.column_stack([sol.t, sol.u, sol.y, sol.v, sol.rope_force])
    write_table(args.out, FF_COLUMNS, table)
    if args.out != "-":
        print(f"wrote {len(table)} rows (bridge crane, {args.formulation}, dt = {args.dt:g} s, tf = {traj.tf:g} s) "
              f"to {args.out}", file=sys.stderr)
    return 0


def _plant(params: BridgeParams, dt: float, tau_factor: float, mass_factor: float, noise: bool = True,
           seed: int = 0):
    """The simulated bridge crane: drives ``tau_factor`` slower, the load ``mass_factor`` heavier than the model,
    the laboratory crane's sensors on each axis (or ideal ones), the limits of BridgeLimits."""
    from crane_sim.bridge_plant import BridgePlantConfig
    limits = BridgeLimits()
    truth = params.with_(tau_x=params.tau_x * tau_factor, tau_y=params.tau_y * tau_factor,
                         tau_l=params.tau_l * tau_factor, load_mass=params.load_mass * mass_factor)
    kw = dict(velocity_limits=limits.speed, accel_limits=limits.accel, runway=limits.runway, girder=limits.girder,
              rope=limits.rope, seed=seed)
    return noisy_plant(truth, dt, **kw) if noise else BridgePlantConfig(params=truth, dt=dt, **kw)


def run_simulate(args) -> int:
    params, limits = _model(args)
    estimator = args.estimator or "ukf"
    sensor = args.swing_sensor == "on"
    if args.controller not in CONTROLLERS:
        raise CLIError(f"--crane bridge has the controllers {', '.join(CONTROLLERS)}")
    if args.formulation not in ("gc3", "rc3"):
        raise CLIError(f"--crane bridge has the formulations gc3 and rc3, not {args.formulation}")
    if args.initial_trolley_error or args.drag_area is not None:
        raise CLIError("--initial-trolley-error and --drag-area are the planar crane's")
    if args.wind_mean or args.wind_turbulence or args.gust or args.experiment != "tracking" \
            or args.disturbance_lean or args.integral_gain:
        raise CLIError("wind, gusts, the disturbance estimate and the swing-damping experiment are the planar "
                       "crane's so far")
    if sensor and estimator == "truth":
        raise CLIError("--swing-sensor on is for the estimator (--estimator ukf)")
    traj = _checked(args, params, limits, args.dt)
    if traj is None:
        raise CLIError("refusing an infeasible trajectory")
    plant = _plant(params, args.dt, args.tau_factor, args.mass_factor, not args.no_noise, args.seed)
    if estimator == "ukf" and args.no_noise:
        raise CLIError("the estimator needs the sensors' noise to weigh them: --no-noise goes with --estimator truth")
    res = run_bridge_loop(traj, args.controller, args.formulation, params, plant, args.dt, args.settle,
                          estimator=estimator, swing_sensor=sensor)
    out = ensure_dir(args.out_dir)
    stem = f"bridge_{args.controller.replace('+', '-')}"
    m = dict(res.metrics, crane=BRIDGE, tau_factor=args.tau_factor, mass_factor=args.mass_factor, tf=traj.tf,
             seed=args.seed, swing_sensor=sensor, noise=not args.no_noise)
    with open(os.path.join(out, stem + ".metrics.json"), "w") as f:
        json.dump({"metrics": m}, f, indent=1)
    with open(os.path.join(out, stem + ".csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(("t", "x2", "y2", "z2", "x2_d", "y2_d", "z2_d", "u_x", "u_y", "u_l", "swing_deg"))
        for row in np.column_stack([res.t, res.load, res.desired, res.command, res.swing_deg]):
            w.writerow([f"{x:.9g}" for x in row])
    print(json.dumps(m, indent=1))
    print(f"wrote {os.path.join(out, stem)}.csv/.metrics.json")
    return 0


def compare_rows(scenarios=COMPARE_SCENARIOS, conditions=COMPARE_CONDITIONS, controllers=CONTROLLERS,
                 formulation: str = "rc3", dt: float = 0.01, settle: float = 5.0, keep=(), estimator: str = "truth"):
    """One row per scenario x condition x controller (run_bridge_loop's metrics; ``truth``: ideal sensors, ``ukf``:
    the laboratory crane's, the estimate without swing sensors); the runs named in ``keep`` ((scenario,
    condition, controller)) are returned too, for the figure."""
    params, rows, runs = BridgeParams(), [], {}
    for sname, (p0, pf, tf) in scenarios.items():
        traj = line3(p0, pf, tf)
        for cname, tau in conditions.items():
            for ctrl in controllers:
                res = run_bridge_loop(traj, ctrl, formulation, params, _plant(params, dt, tau, 1.0, estimator == "ukf"),
                                      dt, settle, estimator=estimator)
                rows.append(dict(scenario=sname, condition=cname, **res.metrics))
                if (sname, cname, ctrl) in keep:
                    runs[(sname, cname, ctrl)] = res
    return rows, runs


def markdown(rows) -> str:
    lines = ["| move | condition | controller | path error max / RMS mm | final error mm | residual swing deg | "
             "max swing deg |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['condition']} | {r['controller']} | {1e3 * r['path_error_max_m']:.2f} / "
                     f"{1e3 * r['path_error_rms_m']:.2f} | {1e3 * r['final_load_error_m']:.2f} | "
                     f"{r['residual_swing_deg']:.3f} | {r['max_swing_deg']:.1f} |")
    return "\n".join(lines)


def plot_compare(runs: dict, path: str, title: str) -> None:
    from ..analysis.plots import pyplot
    plt = pyplot()
    fig = plt.figure(figsize=(14, 4.8))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    ax_e, ax_s = fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3)
    first = next(iter(runs.values()))
    ax3.plot(first.desired[:, 0], first.desired[:, 1], first.desired[:, 2], "k--", lw=1.2, label="desired")
    for (_, _, ctrl), res in runs.items():
        ax3.plot(res.load[:, 0], res.load[:, 1], res.load[:, 2], lw=1.2, label=ctrl)
        ax_e.plot(res.t, 1e3 * np.linalg.norm(res.load - res.desired, axis=1), label=ctrl)
        ax_s.semilogy(res.t, np.maximum(res.swing_deg, 1e-4), label=ctrl)
    ax3.invert_zaxis()
    ax3.set(xlabel="x (runway) m", ylabel="y (girder) m", zlabel="z (down) m", title="load path")
    ax_e.set(xlabel="t s", ylabel="|r - r_d| mm", title="path error")
    ax_s.set(xlabel="t s", ylabel="deg", title="rope angle from the vertical (log)", ylim=(1e-3, 30.0))
    for a in (ax3, ax_e, ax_s):
        a.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout(w_pad=3.0)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_compare(args) -> int:
    if args.robustness or args.scenarios or args.conditions or args.methods or args.feedback or args.jobs:
        raise CLIError("--robustness, --scenarios, --conditions, --methods, --feedback and --jobs are the planar "
                       "cranes' comparison; --crane bridge runs its own table (--quick: the fast move, nominal drives)")
    estimator = args.estimator or "truth"
    out = ensure_dir(args.out_dir)
    scenarios = {"fast": COMPARE_SCENARIOS["fast"]} if args.quick else COMPARE_SCENARIOS
    conditions = {"nominal": 1.0} if args.quick else COMPARE_CONDITIONS
    shown = list(conditions)[-1]   # the figure: the fast move under the last condition (drives 50 % slow)
    keep = {("fast", shown, c) for c in ("sc+lqr", "axes+lqr")} if not args.no_plots else set()
    rows, runs = compare_rows(scenarios, conditions, dt=args.dt, settle=args.settle, keep=keep, estimator=estimator)
    with open(os.path.join(out, "compare_bridge.json"), "w") as f:
        json.dump({"rows": rows}, f, indent=1)
    table = markdown(rows)
    with open(os.path.join(out, "compare_bridge.md"), "w") as f:
        f.write(table + "\n")
    if runs:
        plot_compare(runs, os.path.join(out, "compare_bridge.png"), "bridge crane, fast diagonal move with hoisting, "
                                                                     f"{_TITLES[shown]} ({estimator})")
    print(table)
    print(f"wrote {os.path.join(out, 'compare_bridge')}.md/.json" + ("/.png" if runs else ""), file=sys.stderr)
    return 0 if all(math.isfinite(r["path_error_max_m"]) for r in rows) else 1
