"""The bridge crane's closed loop offline, and the comparison with the industrial practice (issue 15).

One period k at t_k: the servo-constraint solver steps to t_{k+1} through the nodes' one-step-ahead wrapper
(crane_sc.core.feedforward.FeedforwardStream: u_{k+1}, held over [t_k, t_{k+1}), with the desired state y_d(t_k),
v_d(t_k) of the step before and v_d' over the period), the controller forms the command from the crane's state at
t_k - the true state (``estimator='truth'``) or the spatial UKF's estimate (``'ukf'``,
crane_estimator.bridge_ukf: predicted with the command held over the last period, updated with the measurement
at t_k) - and the simulated bridge crane (crane_sim.bridge_plant) holds it over the period.

Controllers (CONTROLLERS):

- ``sc``, ``sc+lqr``, ``smc``: the spatial servo-constraints (GC3 or RC3) alone, with the spatial LQR, or with the
  planar SMC per axis around the spatial solution (crane_sc.core.bridge.control);
- ``axes``, ``axes+lqr``: what bridge cranes run today, one planar controller per horizontal axis: the load path
  projected into the x-z and the y-z plane, each solved by the planar solver of that axis (the same formulation,
  its drive's time constant)
  and fed back with the planar LQR on that axis' trolley position and its rope-angle encoder (the angle of the rope
  projected into the axis' vertical plane); the hoist follows the x-axis solution.

Metrics: those of the planar runs (crane_sc.analysis.metrics.run_metrics, the same keys: the load's error |r - r_d|
during the motion, at the end and its mean over the last seconds, the swing - here the rope's angle from the
vertical - during and after the motion, the settling time, the commands' peaks and total variation per drive),
named for the table as path_error_max_m / path_error_rms_m / max_swing_deg, and the swing estimate's error.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from crane_estimator.bridge_ukf import BridgeNoise, BridgeSwingEstimator
from crane_estimator.ukf import NODE_TAU_RATE
from crane_sim.bridge_plant import BridgePlant, BridgePlantConfig
from crane_sim.plant import SensorChannel

from ..core.bridge.control import BridgeAxisSMC, BridgeLQR
from ..core.bridge.feasibility import BridgeLimits
from ..core.bridge.flatness import bridge_flat_state
from ..core.bridge.model import BridgeParams, projected_angles
from ..core.bridge.solvers import make_bridge_solver
from ..core.control.lqr import Deviations, linearize_rest, lqr_gain
from ..core.feedforward import FeedforwardStream
from ..core.params import SensorNoise
from .metrics import run_metrics
from ..core.solvers import make_solver

__all__ = ["CONTROLLERS", "BridgeLoopResult", "run_bridge_loop", "noisy_plant"]

CONTROLLERS = ("sc", "sc+lqr", "smc", "axes", "axes+lqr")
#: the controllers around the spatial servo-constraint solution
SPATIAL = ("sc", "sc+lqr", "smc")


@dataclass
class BridgeLoopResult:
    t: np.ndarray          #: (N,) s from the start of the motion
    load: np.ndarray       #: (N, 3) true load position, m
    desired: np.ndarray    #: (N, 3) r_d
    command: np.ndarray    #: (N, 3) m/s
    swing_deg: np.ndarray  #: (N,) the rope's angle from the vertical
    metrics: dict


class _Axes:
    """One planar controller per horizontal axis (module docstring)."""

    def __init__(self, traj, p: BridgeParams, dt: float, lqr: bool, deviations: Deviations, formulation: str,
                 rope_range=(1.0, 20.0), grid_step: float = 0.5):
        self.traj, self.lqr = traj, lqr
        self.streams = [FeedforwardStream(make_solver(formulation, p.planar(ax), dt)) for ax in ("x", "y")]
        for a, s in enumerate(self.streams):
            s.start(0.0, self._plane(0.0, a))
        # the planar gain schedule of each axis, on the grid of the spatial one (BridgeLQR)
        lo, hi = rope_range
        m = max(int(math.ceil((hi - lo) / grid_step)), 1)
        self._grid = (lo, (hi - lo) / m)
        self._gains = [[lqr_gain(*linearize_rest(lo + (hi - lo) * i / m, p.planar(ax)),
                                 *deviations.weights(lo + (hi - lo) * i / m)) for i in range(m + 1)]
                       for ax in ("x", "y")] if lqr else None

    def _plane(self, t, axis):
        r = self.traj.sample(t)
        return r[:, [axis, 2]]

    def command(self, t_next, y, v):
        u = [0.0, 0.0, 0.0]
        theta, dtheta = projected_angles(y, v)
        for a, s in enumerate(self.streams):
            ff = s.advance(self._plane(t_next, a))   # u_d for [t, t + dt), y_d(t), v_d(t) of this axis' plane
            c, hoist = ff.u
            if self.lqr:
                lo, step = self._grid
                table = self._gains[a]
                K = table[min(max(int(round((ff.y[1] - lo) / step)), 0), len(table) - 1)]
                e = np.array([y[a] - ff.y[0], y[2] - ff.y[1], theta[a] - ff.y[2],
                              v[a] - ff.v[0], v[2] - ff.v[1], dtheta[a] - ff.v[2]])
                du = -K @ e
                c, hoist = c + du[0], hoist + du[1]
            u[a] = c
            if a == 0:
                u[2] = hoist
        return tuple(u)


def noisy_plant(params: BridgeParams, dt: float, **kw) -> BridgePlantConfig:
    """The simulated bridge crane with the laboratory crane's sensors (crane_sc.core.params.SensorNoise: encoders
    0.5 mm, 0.1 mm steps; drive speeds 2 mm/s; load cell 1 N, 0.1 N steps) on each axis."""
    s = SensorNoise()
    return BridgePlantConfig(params=params, dt=dt, position_sensor=SensorChannel(s.s, s.s_resolution),
                             l_sensor=SensorChannel(s.l, s.l_resolution), speed_sensor=SensorChannel(s.ds),
                             force_sensor=SensorChannel(s.rope_force, s.rope_force_resolution),
                             swing_sensor=SensorChannel(s.swing), **kw)


def _estimator(p: BridgeParams, cfg: BridgePlantConfig, dt: float, swing_sensor: bool, tau_rate: float):
    """The spatial UKF with the noise of the plant's sensors (the larger of noise and quantisation)."""
    def sd(ch):
        return max(ch.std, ch.resolution / math.sqrt(12.0), 1e-6)
    noise = BridgeNoise(position=sd(cfg.position_sensor), rope=sd(cfg.l_sensor), speed=sd(cfg.speed_sensor),
                        rope_force=sd(cfg.force_sensor),
                        swing=sd(cfg.swing_sensor) if cfg.swing_sensor is not None else 2e-3, tau_rate=tau_rate)
    return BridgeSwingEstimator(p, dt, noise, swing_sensor=swing_sensor, accel_limits=cfg.accel_limits,
                                swing_kind=cfg.swing_kind)


def run_bridge_loop(traj, controller: str = "sc+lqr", formulation: str = "rc3", params: BridgeParams | None = None,
                    plant: BridgePlantConfig | None = None, dt: float = 0.01, t_settle: float = 5.0,
                    deviations: Deviations = Deviations(), estimator: str = "truth",
                    swing_sensor: bool = False, tau_rate: float = NODE_TAU_RATE) -> BridgeLoopResult:
    """Track ``traj`` (a (5, 3) sampler with ``tf``) on the simulated bridge crane (module docstring). ``params``:
    the controller's model (default: the plant's); ``plant``: the simulated crane (default BridgePlantConfig with
    ideal sensors, its time step ``dt``); ``estimator`` ``truth`` or ``ukf`` (``swing_sensor``: it fuses the
    plant's rope-angle sensors; ``tau_rate`` > 0: it tracks the drives' time constants, by default as the planar
    estimator node does)."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose one of {CONTROLLERS}")
    if estimator not in ("truth", "ukf"):
        raise ValueError(f"estimator must be 'truth' or 'ukf', got {estimator!r}")
    cfg = plant or BridgePlantConfig(dt=dt)
    if abs(cfg.dt - dt) > 1e-12:
        raise ValueError(f"the controller's period {dt!r} s differs from the plant's {cfg.dt!r} s")
    if not t_settle >= dt:
        raise ValueError(f"t_settle must be at least one period ({dt:g} s), got {t_settle!r}")
    if swing_sensor and cfg.swing_sensor is None:
        raise ValueError("swing_sensor needs a plant with swing sensors (BridgePlantConfig.swing_sensor)")
    p = params or cfg.params
    sim = BridgePlant(cfg)
    fs = bridge_flat_state(traj.sample(0.0), cfg.params)
    sim.reset(fs.y, fs.v)
    est = None
    if estimator == "ukf":
        est = _estimator(p, cfg, dt, swing_sensor, tau_rate)
        est.reset(fs.y, fs.v)
    swing_err = []
    n = int(round((traj.tf + t_settle) / dt))
    if controller in SPATIAL:
        stream = FeedforwardStream(make_bridge_solver(formulation, p, dt))   # the nodes' one-step-ahead wrapper
        stream.start(0.0, traj.sample(0.0))
        lqr = BridgeLQR(p, dt, deviations=deviations, velocity_limits=cfg.velocity_limits or (1e9,) * 3,
                        accel_limits=cfg.accel_limits or (1e9,) * 3) if controller == "sc+lqr" else None
        smc = BridgeAxisSMC(p, dt, BridgeLimits(speed=cfg.velocity_limits or (1e3,) * 3,
                                                accel=cfg.accel_limits or (1e3,) * 3)) if controller == "smc" else None
    else:
        axes = _Axes(traj, p, dt, controller == "axes+lqr", deviations, formulation)
    rows = []
    for k in range(n):
        t = k * dt
        _, y_true, v_true = sim.true_state
        y, v = (y_true, v_true) if est is None else (est.y, est.v)
        if est is not None:
            swing_err.append(max(abs(y[3] - y_true[3]), abs(y[4] - y_true[4])))
        if controller in SPATIAL:
            ff = stream.advance(traj.sample(t + dt))   # u_d for [t, t + dt), y_d(t), v_d(t), v_d'
            if smc is not None:
                u = smc.command(y, v, ff.y, ff.v, ff.dv)
            else:
                u = ff.u if lqr is None else lqr.command(y, v, ff.y, ff.v, ff.u)
        else:
            u = axes.command(t + dt, y, v)
        n_z = math.cos(y_true[3]) * math.cos(y_true[4])
        load = sim.load_position()
        m = sim.step(u)
        # the command the drives held over the period (after their speed limits), as the planar runs record it
        rows.append((t, load, traj.sample(t)[0], sim.applied_command, math.degrees(math.acos(min(1.0, n_z)))))
        if est is not None:   # with what the drives got (after their speed limits), as the estimator node sees it
            est.predict(sim.applied_command)
            est.update(m)
    _, y_true, _ = sim.true_state   # the state the last command led to: the run's last row
    n_z = math.cos(y_true[3]) * math.cos(y_true[4])
    rows.append((n * dt, sim.load_position(), traj.sample(n * dt)[0], rows[-1][3],
                 math.degrees(math.acos(min(1.0, n_z)))))
    if est is not None:
        swing_err.append(max(abs(est.y[3] - y_true[3]), abs(est.y[4] - y_true[4])))
    t = np.array([r[0] for r in rows])
    load, desired = np.array([r[1] for r in rows]), np.array([r[2] for r in rows])
    swing, commands = np.array([r[4] for r in rows]), np.array([r[3] for r in rows])
    after = t > traj.tf
    # the planar runs' metrics (crane_sc.analysis.metrics: the same keys and meanings), and the table's names
    metrics = run_metrics(t, desired, load, np.radians(swing), commands, tf=traj.tf)
    metrics.update(controller=controller, formulation=formulation + ("" if controller in SPATIAL else " per axis"),
                   path_error_max_m=metrics["max_load_error_m"], path_error_rms_m=metrics["rms_load_error_m"],
                   max_swing_deg=metrics["peak_swing_deg"], estimator=estimator)
    if est is not None and est.tracks_drives:
        metrics["tau_estimate_s"] = list(est.time_constants)
    if swing_err:
        e = np.degrees(np.array(swing_err))
        metrics.update(phi_estimate_max_deg=float(e.max()), phi_estimate_rms_deg=float(np.sqrt(np.mean(e ** 2))),
                       phi_estimate_after_deg=float(e[after].max()))
    return BridgeLoopResult(t, load, desired, commands, swing, metrics)
