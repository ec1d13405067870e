"""``crane-sc simulate``: the whole control loop offline (feedforward, feedback, UKF, simulated crane).

Two loops. ``--loop graph`` (the default): the node graph's own objects (crane_sc.embedded on crane_sim's driver
policy, crane_sc.analysis.graph_loop) with the crane file's node parameters - what the deployed graph does,
period by period, including its refusals. ``--loop paper``: the paper's experiment loop
(crane_sc.analysis.closed_loop: the same core objects without the nodes' policy), which also runs what a
deployed graph refuses or cannot do: the 0.5 m initial trolley error of trajectory 2, feedback on the true state,
the swing-damping experiment of Fig. 4 and wind gusts.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os

from crane_sim.wind import WindSettings

from ..analysis import closed_loop
from ..analysis.metrics import format_metrics
from ..analysis.plots import plot_runs, plot_swing_damping
from ..core.feasibility import check_trajectory
from ..core.params import CraneParams, Limits
from ..core.solvers import FORMULATIONS
from ..core.trajectory import PAPER_TRAJECTORIES
from . import bridge
from .common import (CLIError, add_trajectory_args, crane_from_args, ensure_dir, positive, time_step,
                     trajectory_from_args)


def add_parser(sub) -> None:
    ap = sub.add_parser("simulate", help="run the closed loop offline on the simulated crane",
                        description=closed_loop.__doc__.splitlines()[0])
    add_trajectory_args(ap)
    ap.add_argument("--controller", choices=("sc", "sc+lqr", "smc", "axes", "axes+lqr"), default="sc+lqr",
                    help="axes, axes+lqr: one planar controller per horizontal axis (--crane bridge only)")
    ap.add_argument("--estimator", choices=("ukf", "truth"), default=None,
                    help="state the feedback sees (default: ukf)")
    ap.add_argument("--formulation", choices=sorted(FORMULATIONS), default="gc3")
    ap.add_argument("--dt", type=time_step, default=0.01, help="control period in s, in (0, 1] (default %(default)s)")
    ap.add_argument("--initial-trolley-error", type=float, default=None,
                    help="trolley offset at the start in m (default: 0.5 for paper2, else 0)")
    ap.add_argument("--experiment", choices=("tracking", "swing-damping"), default="tracking",
                    help="swing-damping: the disturbance experiment of Fig. 4")
    ap.add_argument("--tau-factor", type=positive, default=1.0,
                    help="true actuator time constants = factor x the model's (model mismatch)")
    ap.add_argument("--mass-factor", type=positive, default=1.0,
                    help="true load mass = factor x the model's crane.load_mass (model mismatch; the graph loop "
                         "weighs the load at rest as the swing_estimator node does, the paper loop does not: the "
                         "estimator's worst case)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sensor noise and the turbulence (default "
                    "%(default)s)")
    w = ap.add_argument_group("wind on the load (crane_sim.wind)")
    w.add_argument("--wind-mean", type=float, default=0.0, metavar="M", help="mean wind speed in m/s along +x")
    w.add_argument("--wind-turbulence", type=float, default=0.0, metavar="I",
                   help="Dryden turbulence intensity (std / mean speed), e.g. 0.15")
    w.add_argument("--gust", type=float, default=0.0, metavar="V",
                   help="a 1-cos gust of V m/s peak, 3 s long, from the middle of the motion")
    w.add_argument("--drag-area", type=positive, default=None, metavar="A",
                   help="c_d A of the load in m^2 (default: the crane file's crane_sim wind.drag_area)")
    d = ap.add_argument_group("the load on its path under disturbances")
    d.add_argument("--swing-sensor", choices=("on", "off"), default=None,
                   help="the crane has a swing sensor (rope angle, sensors.swing noise) and the estimator fuses it "
                        "(default: as the crane file says)")
    d.add_argument("--disturbance-lean", type=float, default=None, metavar="RAD",
                   help="estimate the horizontal force on the load (a Gauss-Markov state of stationary std "
                        "g x RAD, the lean it causes) and hold the leaned load on the path (default: the crane "
                        "file's swing_estimator disturbance.lean_std with a swing sensor, else off; 0: off)")
    d.add_argument("--integral-gain", type=float, default=None, metavar="K",
                   help="integral action on the load position in 1/s (0: off; default: the crane file's "
                        "feedback_controller integral.gain)")
    ap.add_argument("--loop", choices=("graph", "paper"), default="graph",
                    help="graph: the node graph's objects (crane_sc.embedded, crane_sim.runtime) with the crane file's "
                         "node parameters - planner, feedforward recovery, the estimator's policy with the load's "
                         "weighing, the controller's supervisor and stops, as deployed; paper: the paper's experiment "
                         "loop (also --estimator truth, --experiment swing-damping, --gust, trajectory 2's initial "
                         "trolley error) (default %(default)s)")
    ap.add_argument("--no-noise", action="store_true", help="ideal sensors")
    ap.add_argument("--settle", type=positive, default=5.0, help="time simulated after the motion in s")
    ap.add_argument("--out-dir", default="results/simulate", help="CSV, metrics JSON and PNG go here")
    ap.set_defaults(run=run)


def write_run(res, out_dir: str, stem: str) -> None:
    with open(os.path.join(out_dir, stem + ".csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(res.COLUMNS)
        for row in res.table():
            w.writerow([f"{x:.10g}" for x in row])
    with open(os.path.join(out_dir, stem + ".metrics.json"), "w") as fh:
        json.dump({"meta": res.meta, "metrics": res.metrics}, fh, indent=1)


def plant_for(args, crane, params: CraneParams, limits: Limits, t_gust: float = 0.0):
    wind = None
    if args.wind_mean or args.wind_turbulence or args.gust:
        try:
            area = crane.drag_area if args.drag_area is None else args.drag_area
            wind = WindSettings(mean=args.wind_mean, turbulence=args.wind_turbulence, drag_area=area,
                                gust_speed=args.gust, gust_start=t_gust, seed=args.seed)
        except ValueError as exc:
            raise CLIError(str(exc)) from exc
    return closed_loop.lab_plant_config(params, limits, args.dt, noise=not args.no_noise, seed=args.seed,
                                        tau_factor=args.tau_factor, mass_factor=args.mass_factor,
                                        sensors=crane.sensors, wind=wind, swing_sensor=_swing_sensor(args, crane))


def _swing_sensor(args, crane) -> bool:
    return crane.swing_sensor if args.swing_sensor is None else args.swing_sensor == "on"


#: --controller -> the feedback_controller's mode
_MODE = {"sc": "sc", "sc+lqr": "lqr", "smc": "smc"}


def _graph_overrides(args, crane) -> tuple:
    """(node parameters, crane_sim parameters) of the arguments for the graph loop."""
    for bad, what in ((args.estimator != "ukf", "--estimator truth (the graph estimates)"),
                      (args.experiment != "tracking", "--experiment swing-damping"),
                      (bool(args.gust), "--gust (crane_sim has force gusts, gust.*, not wind gusts)")):
        if bad:
            raise CLIError(f"{what} needs --loop paper (the paper's experiment loop; the graph has no counterpart)")
    nodes = {"mode": _MODE[args.controller], "formulation": args.formulation, "rate_hz": 1.0 / args.dt}
    sim = {"rate_hz": 1.0 / args.dt, "noise_seed": args.seed, "sensor_noise": not args.no_noise}
    if args.rail is not None:
        nodes.update({"limits.s_min": float(args.rail[0]), "limits.s_max": float(args.rail[1])})
        sim.update({"limits.s_min": float(args.rail[0]), "limits.s_max": float(args.rail[1])})
    if args.integral_gain is not None:
        nodes["integral.gain"] = args.integral_gain
    if args.disturbance_lean is not None:
        nodes["disturbance.lean_std"] = args.disturbance_lean
    if args.swing_sensor is not None:
        nodes["swing_sensor"] = sim["swing_sensor"] = args.swing_sensor == "on"
    p = crane.params
    if args.tau_factor != 1.0:
        sim.update({"plant.tau_s": args.tau_factor * p.tau_s, "plant.tau_l": args.tau_factor * p.tau_l})
    if args.mass_factor != 1.0:
        sim["plant.load_mass"] = args.mass_factor * p.load_mass
    if args.wind_mean or args.wind_turbulence:
        sim.update({"wind.enabled": True, "wind.mean": args.wind_mean, "wind.turbulence": args.wind_turbulence,
                    "wind.seed": args.seed})
        if args.drag_area is not None:
            sim["wind.drag_area"] = args.drag_area
    return nodes, sim


def _generator_value(path, name: str):
    """The trajectory generator's parameter ``name`` as the crane file sets it (else its default)."""
    import yaml

    from ..nodes.generator_params import SPECS
    from ..nodes.parameters import file_values, spec_values
    with open(path) as fh:
        given = file_values(yaml.safe_load(fh), "trajectory_generator")
    return spec_values(SPECS, {k: v for k, v in given.items() if k == name}, "trajectory_generator")[name]


def run_graph(args, crane, params, limits) -> int:
    from ..analysis.graph_loop import run_graph_loop
    from ..nodes.parameters import ConfigurationError
    from ..nodes.reference_planner import PlanRefused

    nodes, sim = _graph_overrides(args, crane)
    out = ensure_dir(args.out_dir)   # (before the run: a bad directory must not cost a simulation)
    # --min-time as the generator plans a goal: with its time margin, which leaves the feedback room within the
    # limits (at the bare minimum time the controller's saturation supervision stops the crane, as it should)
    try:
        margin = _generator_value(crane.path, "planning.time_margin")
        traj = trajectory_from_args(args, params, limits, args.dt, time_margin=margin)
        res = run_graph_loop(traj, crane.path, nodes, sim, args.initial_trolley_error or 0.0, args.settle)
    except (ConfigurationError, PlanRefused) as exc:
        raise CLIError(f"the graph refuses it: {exc}") from exc
    res.meta.update(crane=crane.name, controller_arg=args.controller, seed=args.seed, tau_factor=args.tau_factor,
                    mass_factor=args.mass_factor, wind_mean=args.wind_mean, wind_turbulence=args.wind_turbulence)
    stem = f"{args.trajectory}_{args.controller.replace('+', '-')}"
    write_run(res, out, stem)
    plot_runs({args.controller.upper() + " (graph)": res}, os.path.join(out, stem + ".png"),
              f"{args.trajectory}, {args.controller.upper()}, node graph objects, {crane.name}")
    _report(res, params)
    print(f"controller: {res.meta['controller']}; enable: {res.meta['enable']}")
    for pid, verdict, text in res.meta["outcomes"]:
        print(f"plan {pid} {verdict}: {text}")
    print(f"wrote {os.path.join(out, stem)}.csv/.metrics.json/.png")
    if not res.meta["outcomes"] or res.meta["outcomes"][-1][1] != "finished":
        print("the plan did not finish (see the controller's state above)")
        return 1
    return 0


def run(args) -> int:
    if bridge.is_bridge(args):
        return bridge.run_simulate(args)
    if args.controller.startswith("axes"):
        raise CLIError(f"--controller {args.controller} is the bridge crane's (--crane bridge)")
    args.estimator = args.estimator or "ukf"
    crane, params, limits = crane_from_args(args)
    if args.loop == "graph":
        return run_graph(args, crane, params, limits)
    # the crane file's disturbance estimate, with a swing sensor only (Crane.process_noise_for)
    process = crane.process_noise_for(_swing_sensor(args, crane))
    if args.disturbance_lean is not None:
        if not (math.isfinite(args.disturbance_lean) and 0.0 <= args.disturbance_lean < 0.5):
            raise CLIError(f"--disturbance-lean must be in [0, 0.5) rad, got {args.disturbance_lean!r}")
        process = dataclasses.replace(process, disturbance_std=params.g * args.disturbance_lean)
    if args.integral_gain is None:
        args.integral_gain = crane.integral_gain
    if not (math.isfinite(args.integral_gain) and 0.0 <= args.integral_gain <= 10.0):
        raise CLIError(f"--integral-gain must be in [0, 10] 1/s, got {args.integral_gain!r}")
    noise = dict(measurement_noise=crane.measurement_noise, process_noise=process)
    out = ensure_dir(args.out_dir)
    if args.experiment == "swing-damping":
        res = closed_loop.run_swing_damping(args.controller if args.controller != "sc" else "free",
                                            args.estimator, params, limits, plant_for(args, crane, params, limits),
                                            args.dt, formulation=args.formulation, **noise)
        stem = f"swing-damping_{args.controller}"
        write_run(res, out, stem)
        plot_swing_damping({args.controller: res}, os.path.join(out, stem + ".png"), "Fig. 4: swing damping",
                           res.tf)
        print(json.dumps(res.metrics, indent=1))
        print(f"wrote {os.path.join(out, stem)}.csv/.metrics.json/.png")
        return 0
    traj = trajectory_from_args(args, params, limits, args.dt)
    report = check_trajectory(traj, params, limits, args.dt)
    if not report.ok:
        raise CLIError(f"refusing an infeasible trajectory: {report}")
    err = args.initial_trolley_error
    if err is None:
        err = PAPER_TRAJECTORIES.get(args.trajectory, {}).get("trolley_error", 0.0)
    res = closed_loop.run_closed_loop(traj, args.controller, args.estimator, args.formulation, params, limits,
                                      plant_for(args, crane, params, limits, 0.5 * traj.tf), args.dt, err,
                                      args.settle, **noise, lqr=crane.lqr, integral_gain=args.integral_gain)
    res.meta.update(loop="paper", crane=crane.name, tau_factor=args.tau_factor, mass_factor=args.mass_factor,
                    seed=args.seed, wind_mean=args.wind_mean, wind_turbulence=args.wind_turbulence, gust=args.gust,
                    drag_area=crane.drag_area if args.drag_area is None else args.drag_area,
                    swing_sensor=_swing_sensor(args, crane), disturbance_std=process.disturbance_std,
                    integral_gain=args.integral_gain)
    stem = f"{args.trajectory}_{args.controller.replace('+', '-')}_paper"
    write_run(res, out, stem)
    plot_runs({args.controller.upper(): res}, os.path.join(out, stem + ".png"),
              f"{args.trajectory}, {args.controller.upper()}, {args.formulation.upper()}, {args.estimator}, paper loop")
    _report(res, params)
    print(f"wrote {os.path.join(out, stem)}.csv/.metrics.json/.png")
    return 0


def _report(res, params) -> None:
    """The run's metrics as text (both loops)."""
    print(format_metrics(res.metrics))
    print(f"swing estimate RMS error {res.metrics['phi_estimate_rms_deg']:.3f} deg")
    if "load_mass_estimate_kg" in res.metrics:
        print(f"load mass in the estimator's model at the end: {res.metrics['load_mass_estimate_kg']:.4g} kg")
    if res.metrics["disturbance_max_n"] > 0.0:
        print(f"disturbance force on the load (true): mean {res.metrics['disturbance_mean_n']:.2f} N, largest "
              f"{res.metrics['disturbance_max_n']:.2f} N")
    if "tau_estimate_s" in res.metrics:
        print("drive time constants tracked: tau_s {:.4g} s, tau_l {:.4g} s at the end (the model's {:.4g}, {:.4g} s)"
              .format(*res.metrics["tau_estimate_s"], params.tau_s, params.tau_l))
    if "disturbance_estimate_mean_n" in res.metrics:
        print(f"disturbance after the motion: estimated mean {res.metrics['disturbance_estimate_mean_n']:.2f} N, true "
              f"{res.metrics['disturbance_true_mean_after_n']:.2f} N, RMS error "
              f"{res.metrics['disturbance_estimate_rms_error_n']:.2f} N")
