"""The node graph's period offline: crane_sc.embedded.EmbeddedController (the four controller nodes' objects) on
crane_sim's driver (crane_sim.runtime.PlantRuntime in lockstep, crane_sim's plant), both from a crane's node
parameters file, one step per period and no ROS.

Unlike crane_sc.analysis.closed_loop (the paper's loop: the objects of Sect. 5-6 wired directly, the plan known,
the true state available), this runs what a deployment runs: the reference planner and the feedforward stream's
recovery rules, the estimator's policy (stamp grid, gates, weighing at rest, the swing's side), the controller's
supervisor (enable from a consistent state, watchdog, supervision, swing-aware stops) with the nodes' defaults and
the crane file's values. The crane starts at rest at the trajectory's start; after two periods the controller is
enabled (as ~/enable) and the trajectory installed as a plan from the next period (EmbeddedController.follow); times
in the result count from the plan's start.
"""
from __future__ import annotations

import numpy as np
import yaml

from crane_sim.params import SPECS as SIM_SPECS
from crane_sim.params import offline_driver

from ..core import model
from ..embedded import EmbeddedController
from ..nodes.parameters import ConfigurationError, file_values, seconds_ns, spec_values
from ..nodes.reference_planner import PlanRefused
from .closed_loop import LoopResult, _result, estimate_metrics
from .metrics import run_metrics

__all__ = ["run_graph_loop"]

#: periods before the request: the first initialises the filter and the reference, the second feeds enable()
_LEAD = 2


def _sim_values(params_file, sim: dict, start, trolley_error: float) -> dict:
    """crane_sim's values: the file's section, the load at rest at ``start`` (the generator's initial_load too)."""
    with open(params_file) as f:
        doc = yaml.safe_load(f) or {}
    declared = {s.name for s in SIM_SPECS}
    given = {k: v for k, v in file_values(doc, "crane_sim").items() if k in declared}
    given.update({"initial_load.x": float(start[0]), "initial_load.z": float(start[1]),
                  "initial.trolley_error": float(trolley_error), "initial.phi": 0.0, "initial.dphi": 0.0})
    given.update(sim)
    return spec_values(SIM_SPECS, given, "crane_sim")


def run_graph_loop(traj, params_file, params: dict | None = None, sim: dict | None = None,
                   initial_trolley_error: float = 0.0, t_settle: float = 5.0) -> LoopResult:
    """Track ``traj`` with the node graph's objects (module docstring). ``params``: node parameters for
    EmbeddedController (e.g. ``{"mode": "smc"}``); ``sim``: crane_sim parameters (e.g. ``{"noise_seed": 3,
    "plant.tau_s": 0.06}``). ConfigurationError for bad parameters; PlanRefused if the graph refuses the plan or
    the controller refuses to track (a crane not at rest where the plan starts, as ~/enable refuses it);
    a run in which the controller stops still returns its result (``meta["controller"]`` says why)."""
    start = traj.sample(0.0)[0]
    ctrl = EmbeddedController({"initial_load.x": float(start[0]), "initial_load.z": float(start[1]), **(params or {})},
                              params_file=str(params_file))
    v = _sim_values(params_file, sim or {}, start, initial_trolley_error)
    if v["rate_hz"] != ctrl.values["feedback_controller"]["rate_hz"]:
        raise ConfigurationError(f"crane_sim rate_hz {v['rate_hz']:g} differs from the controller's "
                                 f"{ctrl.values['feedback_controller']['rate_hz']:g}")
    driver = offline_driver(v, seconds_ns(v["sim_time.command_timeout"]))
    plant = driver.plant
    dt, mass = ctrl.dt, plant.config.params.load_mass
    n = _LEAD + 2 + int(round((traj.tf + t_settle) / dt))   # (at rest a plan starts the period after the next)
    rows, enabled = [], None
    for k in range(n):
        t = driver.t_ns * 1e-9
        cmd = ctrl.step(t, driver.measurement)   # (the plant's sample is the core's Measurement record)
        if k == _LEAD - 1:
            enabled = ctrl.enable()
            if not enabled[0]:   # as ~/enable refuses it: the crane is not where the plan starts
                raise PlanRefused(f"the controller refuses to track: {enabled[1]}")
            ctrl.follow(traj, getattr(traj, "name", "trajectory") or "trajectory")
        if ctrl.plan_start is not None and driver.t_ns >= round(ctrl.plan_start * 1e9):   # from the plan's start
            _, y, vel = plant.true_state
            est, ff = ctrl.last_estimate, ctrl.last_feedforward
            yh = est.y if est is not None else (np.nan,) * 3
            zd = ctrl.planner.sample(driver.t_ns)[0]
            ukf = ctrl.estimator.ukf
            rows.append((t, *zd, *model.output(y), *model.output(yh), *y, *vel, *yh, *ff.y, *cmd.u, *ff.u,
                         plant.true_rope_force, plant.true_disturbance, ukf.disturbance_force[0]))
        if not driver.answer(cmd.u):
            break
    tab = np.array(rows)
    t0 = ctrl.plan_start if ctrl.plan_start is not None else tab[0, 0]
    tab[:, 0] -= t0
    meta = dict(trajectory=getattr(traj, "name", ""), loop="graph", params_file=str(params_file),
                mode=ctrl.values["feedback_controller"]["mode"], dt=dt,
                initial_trolley_error=initial_trolley_error,
                enable=enabled[1] if enabled else "", controller=f"{ctrl.state}: {ctrl.reason}",
                outcomes=[list(o) for o in ctrl.outcomes], load_mass_true_kg=mass)
    res = _result(tab, traj.tf, meta)
    res.metrics = run_metrics(res.t, res.z_d, res.z, res.y[:, 2], res.u, res.y, tf=traj.tf, limits=ctrl.limits)
    res.metrics["phi_estimate_rms_deg"] = float(np.degrees(np.sqrt(np.nanmean((res.y_hat[:, 2] - res.y[:, 2]) ** 2))))
    ukf = ctrl.estimator.ukf
    estimate_metrics(res, ukf, traj.tf, ukf.disturbance)
    counts = ctrl.diagnostics()
    res.metrics["graph"] = {k: counts[k] for k in ("controller.watchdog_trips", "controller.tracking_commands",
                                                   "controller.ramp_commands", "controller.stop_commands",
                                                   "estimator.received", "estimator.weighings") if k in counts}
    res.metrics["graph"]["rejections"] = len(ctrl.rejections)
    res.metrics["graph"]["state"] = ctrl.state
    return res
