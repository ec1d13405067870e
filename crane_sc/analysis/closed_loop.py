"""Offline closed loop of Sect. 5-6: trajectory -> servo-constraint feedforward -> feedback -> plant -> UKF.

One control period k (time t_k, period dt):

1. the plant's measurement at t_k (s, l, s', l', F_S, and the rope angle where the plant has a swing sensor)
   updates the UKF, which was predicted with the command held over [t_{k-1}, t_k) (or the true state is used,
   ``estimator='truth'``);
2. the feedforward stream steps the solver to t_{k+1} (crane_sc.core.feedforward) and returns u_d for
   [t_k, t_{k+1}) with the desired state y_d(t_k), v_d(t_k) and v_d' (Eq. 49);
3. the controller forms the command: ``sc`` u = u_d; ``sc+lqr`` u = u_d - K [y^ - y_d; v^ - v_d] (Eq. 38, 39);
   with the drives tracked by the UKF the SMC's drive model takes their identified time constants;
   ``smc`` Eq. 42 on the sliding surface Eq. 40 (the SMC contains the feedforward itself); with a disturbance
   estimate (ProcessNoise.disturbance_std > 0) the feedback holds the leaned load on the path (FeedbackLaw: the
   estimated a_d, or the true one with ``estimator='truth'``);
4. the plant holds the command over [t_k, t_{k+1}).

The ROS nodes run exactly these objects, one per node; this module wires them in one process.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from crane_estimator.ukf import ROPE_FORCE_RELATIVE, MeasurementNoise, ProcessNoise, SwingEstimator
from crane_sim.experiments import FIG4_DRIVE_TIME, FIG4_START, FIG4_WAIT_TIME, disturbance_experiment_inputs
from crane_sim.plant import CranePlant, PlantConfig

from ..core import model
from ..core.control import FeedbackLaw
from ..core.feedforward import FeedforwardStream
from ..core.flatness import flat_state
from ..core.params import CraneParams, Limits, SensorNoise
from ..core.solvers import make_solver
from ..core.trajectory import Stationary
from .metrics import run_metrics

__all__ = ["CONTROLLERS", "LAB_SENSORS", "LoopResult", "estimator_noise", "make_controller", "lab_plant_config",
           "run_closed_loop", "run_swing_damping", "estimate_metrics"]

CONTROLLERS = ("sc", "sc+lqr", "smc", "lqr")

#: Sensors of the simulated laboratory crane (crane_sc.core.params.SensorNoise defaults); estimator_noise gives the
#: matching UKF noise (the swing_estimator node's defaults: the rope force's as a fraction of m g).
LAB_SENSORS = SensorNoise()


def estimator_noise(params: CraneParams, sensors: SensorNoise = LAB_SENSORS,
                    rope_force_relative: float = ROPE_FORCE_RELATIVE) -> MeasurementNoise:
    """The UKF's measurement noise for ``sensors`` with the rope force's ``rope_force_relative`` of m g (as the
    swing_estimator node sets it: the same weight of the load cell for every load)."""
    return MeasurementNoise.from_sensors(sensors).with_rope_force_relative(rope_force_relative,
                                                                            params.load_mass * params.g)


def lab_plant_config(params: CraneParams | None = None, limits: Limits | None = None, dt: float = 0.01,
                     noise: bool = True, seed: int = 0, tau_factor: float = 1.0, mass_factor: float = 1.0,
                     sensors: SensorNoise = LAB_SENSORS, **kw) -> PlantConfig:
    """Plant with ``sensors`` (default: the laboratory's; ``noise`` False: ideal), the given true parameters and
    limits; ``tau_factor`` scales the true actuator time constants tau_s, tau_l (model mismatch of the drives),
    ``mass_factor`` the true load mass."""
    if tau_factor != 1.0 or mass_factor != 1.0:
        params = params or CraneParams()
        params = params.with_(tau_s=tau_factor * params.tau_s, tau_l=tau_factor * params.tau_l,
                              load_mass=mass_factor * params.load_mass)
    return PlantConfig.for_crane(params, limits, dt, sensors if noise else None, seed, **kw)


#: controller name -> FeedbackLaw mode
_MODE = {"sc": "sc", "sc+lqr": "lqr", "lqr": "lqr", "smc": "smc"}


def make_controller(name: str, params: CraneParams, limits: Limits, dt: float, l_f: float,
                    schedule: bool = False, lqr: dict | None = None, integral_gain: float = 0.0) -> FeedbackLaw:
    """FeedbackLaw for ``name`` in CONTROLLERS; LQR at the final rope length l_f (m) unless ``schedule``; ``lqr``:
    LQRController keywords (Q, R or deviations; default Table 3); ``integral_gain`` (1/s) of the load position."""
    if name not in _MODE:
        raise ValueError(f"unknown controller {name!r}; choose from {CONTROLLERS}")
    law = FeedbackLaw(_MODE[name], params, limits, dt, lqr=lqr, schedule=schedule, integral_gain=integral_gain)
    law.set_operating_point(l_f)
    return law


@dataclass
class LoopResult:
    """Samples of a closed-loop run (row k at t_k; u is the command held over [t_k, t_k+1)). SI units."""

    t: np.ndarray
    z_d: np.ndarray        #: desired load position (N, 2)
    z: np.ndarray          #: true load position (N, 2)
    z_hat: np.ndarray      #: estimated load position, Eq. 50 (N, 2)
    y: np.ndarray          #: true (s, l, phi) (N, 3)
    v: np.ndarray          #: true velocities (N, 3)
    y_hat: np.ndarray      #: estimated (s, l, phi)
    y_d: np.ndarray        #: desired (s, l, phi)
    u: np.ndarray          #: applied command (N, 2)
    u_d: np.ndarray        #: feedforward (N, 2)
    rope_force: np.ndarray  #: true rope force (N,)
    disturbance: np.ndarray  #: true horizontal force on the load, N (gusts, wind) (N,)
    disturbance_hat: np.ndarray  #: estimated horizontal force on the load, N (0 without a disturbance state) (N,)
    tf: float              #: end of the planned motion (s)
    meta: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)

    COLUMNS = ("t", "zd_x", "zd_z", "z_x", "z_z", "zhat_x", "zhat_z", "s", "l", "phi", "ds", "dl", "dphi",
               "s_hat", "l_hat", "phi_hat", "s_d", "l_d", "phi_d", "u_s", "u_l", "ud_s", "ud_l", "rope_force",
               "disturbance", "disturbance_hat")

    def table(self) -> np.ndarray:
        return np.column_stack([self.t, self.z_d, self.z, self.z_hat, self.y, self.v, self.y_hat, self.y_d,
                                self.u, self.u_d, self.rope_force, self.disturbance, self.disturbance_hat])


def _loop(plant, meas, stream, traj, ctrl, est, n_steps, pre_inputs=None, t_on=None, lean=False):
    """Run n_steps periods from t = 0, where the plant was reset and measured ``meas``; before t_on (if given)
    the open-loop ``pre_inputs(t)`` drive the crane. ``lean``: the feedback compensates the disturbance (the
    estimated one, or the true one without an estimator)."""
    dt = plant.config.dt
    mass = plant.config.params.load_mass
    rows = []
    u_prev = (0.0, 0.0)
    for k in range(n_steps + 1):
        t = k * dt
        _, y, v = plant.true_state
        if est is not None:
            if k > 0:
                est.predict(u_prev)
                est.update(meas)
            yh, vh = est.y, est.v
            if est.tracks_drives and ctrl is not None:   # the SMC's drive model from the identified drives
                ctrl.set_drive_time_constants(*est.identified_time_constants())
            f_hat = est.disturbance_force[0]
            a_d = est.disturbance_accel if lean else 0.0
        else:
            yh, vh = y, v
            f_hat = plant.true_disturbance if lean else 0.0
            a_d = f_hat / mass
        feedback = t_on is None or t >= t_on - 1e-9
        if feedback and not stream.running:
            # switch-on: the reference is rest where the crane is now (Fig. 4), feedback from the estimate
            traj = Stationary(model.output((yh[0], yh[1], 0.0)))
            stream.start(t, traj.sample(t))
            ctrl.reset(u_prev)
        if feedback:
            ff = stream.advance(traj.sample(t + dt))
            u = ctrl.command(yh, vh, ff, a_d)
            yd, ud, zd = ff.y, ff.u, traj.sample(t)[0]
        else:
            u = pre_inputs(t)
            yd, ud, zd = (math.nan,) * 3, (math.nan,) * 2, (math.nan, math.nan)
        zh = model.output(yh)
        rows.append((t, *zd, *model.output(y), *zh, *y, *v, *yh, *yd, *u, *ud, plant.true_rope_force,
                     plant.true_disturbance, f_hat))
        if k == n_steps:
            break
        meas = plant.step(u)
        u_prev = plant.applied_command
    return np.array(rows)


def _result(tab, tf, meta):
    c = {n: i for i, n in enumerate(LoopResult.COLUMNS)}
    g = lambda *names: tab[:, [c[n] for n in names]]  # noqa: E731
    res = LoopResult(t=tab[:, 0], z_d=g("zd_x", "zd_z"), z=g("z_x", "z_z"), z_hat=g("zhat_x", "zhat_z"),
                     y=g("s", "l", "phi"), v=g("ds", "dl", "dphi"), y_hat=g("s_hat", "l_hat", "phi_hat"),
                     y_d=g("s_d", "l_d", "phi_d"), u=g("u_s", "u_l"), u_d=g("ud_s", "ud_l"),
                     rope_force=tab[:, c["rope_force"]], disturbance=tab[:, c["disturbance"]],
                     disturbance_hat=tab[:, c["disturbance_hat"]], tf=tf, meta=meta)
    return res


def _phi_estimate_rms_deg(res: LoopResult) -> float:
    """RMS error of the swing angle estimate in deg over the run."""
    return float(np.degrees(np.sqrt(np.mean((res.y_hat[:, 2] - res.y[:, 2]) ** 2))))


def run_closed_loop(traj, controller: str = "sc+lqr", estimator: str = "ukf", formulation: str = "gc3",
                    params: CraneParams | None = None, limits: Limits | None = None,
                    plant_config: PlantConfig | None = None, dt: float = 0.01, initial_trolley_error: float = 0.0,
                    t_settle: float = 5.0, newton_max: int = 1, stream=None,
                    schedule: bool = False, metrics_tf: float | None = None,
                    measurement_noise: MeasurementNoise | None = None,
                    process_noise: ProcessNoise = ProcessNoise(), lqr: dict | None = None,
                    integral_gain: float = 0.0) -> LoopResult:
    """Track ``traj`` from rest at its start (trolley offset by ``initial_trolley_error`` m) for tf + t_settle s.

    ``params`` is the controller's model; ``plant_config.params`` the true crane (model mismatch when they
    differ). ``estimator`` is 'ukf' or 'truth'. ``stream``: a ready-made feedforward stream with the
    FeedforwardStream interface (e.g. crane_sc.core.baselines) used instead of ``make_solver(formulation)``.
    ``metrics_tf``: end of the motion in s for the metrics (default traj.tf; a shaper's motion ends later).
    ``measurement_noise``, ``process_noise``: the UKF's (default: the laboratory sensors', estimator_noise);
    ``lqr``: the LQR weights (make_controller). A plant with a swing sensor (PlantConfig.swing_sensor) gives the UKF
    the rope angle; ``process_noise.disturbance_std`` > 0 estimates the disturbance, and the feedback holds the
    leaned load on the path (with the true disturbance for ``estimator='truth'``); ``integral_gain`` (1/s):
    integral action on the load position (FeedbackLaw).
    """
    params = params or CraneParams()
    limits = limits or Limits()
    plant_config = plant_config or lab_plant_config(params, limits, dt)
    if estimator not in ("ukf", "truth"):
        raise ValueError(f"estimator must be 'ukf' or 'truth', got {estimator!r}")
    fs0, fsf = flat_state(traj.sample(0.0), params), flat_state(traj.sample(traj.tf), params)
    plant = CranePlant(plant_config)
    y0 = (fs0.y[0] + initial_trolley_error, fs0.y[1], 0.0)
    meas = plant.reset(y0)
    est = None
    if estimator == "ukf":
        est = SwingEstimator(params, dt, process_noise, measurement_noise or estimator_noise(params),
                             accel_limits=limits.accel, swing_sensor=plant_config.swing_sensor is not None)
        est.reset((meas.s, meas.l, 0.0))
    if stream is None:
        stream = FeedforwardStream(make_solver(formulation, params, dt, newton_max))
    stream.start(0.0, traj.sample(0.0))
    ctrl = make_controller(controller, params, limits, dt, l_f=fsf.y[1], schedule=schedule, lqr=lqr,
                           integral_gain=integral_gain)
    n = int(round((traj.tf + t_settle) / dt))
    tab = _loop(plant, meas, stream, traj, ctrl, est, n, lean=process_noise.disturbance_std > 0.0)
    meta = dict(trajectory=getattr(traj, "name", ""), controller=controller, estimator=estimator,
                formulation=formulation, dt=dt, initial_trolley_error=initial_trolley_error)
    res = _result(tab, traj.tf, meta)
    res.metrics = run_metrics(res.t, res.z_d, res.z, res.y[:, 2], res.u, res.y,
                              tf=traj.tf if metrics_tf is None else metrics_tf, limits=limits)
    res.metrics["phi_estimate_rms_deg"] = _phi_estimate_rms_deg(res)
    estimate_metrics(res, est, traj.tf, process_noise.disturbance_std > 0.0)
    return res


def estimate_metrics(res: LoopResult, est, tf: float, disturbance: bool) -> None:
    """Add what the run's estimator ``est`` (a SwingEstimator, None: feedback on the truth) found to
    ``res.metrics``: the true disturbance force, the drive time constants and the load mass it ended with, and with
    a ``disturbance`` state its estimate of the force after the motion (from ``tf`` on) against the truth."""
    res.metrics["disturbance_mean_n"] = float(np.mean(res.disturbance))
    res.metrics["disturbance_max_n"] = float(np.max(np.abs(res.disturbance)))
    if est is None:
        return
    res.metrics["load_mass_estimate_kg"] = float(est.load_mass)   # (the model's unless the load was weighed)
    if est.tracks_drives:
        res.metrics["tau_estimate_s"] = list(est.time_constants[:2])   # at the end of the run
    if disturbance:
        after = res.t >= tf   # after the motion: the steady wind the estimate should have found
        res.metrics["disturbance_estimate_mean_n"] = float(np.mean(res.disturbance_hat[after]))
        res.metrics["disturbance_true_mean_after_n"] = float(np.mean(res.disturbance[after]))
        res.metrics["disturbance_estimate_rms_error_n"] = float(np.sqrt(np.mean(
            (res.disturbance_hat - res.disturbance)[after] ** 2)))


def run_swing_damping(controller: str = "smc", estimator: str = "ukf", params: CraneParams | None = None,
                      limits: Limits | None = None, plant_config: PlantConfig | None = None, dt: float = 0.01,
                      t_feedback: float = 20.0, formulation: str = "gc3",
                      measurement_noise: MeasurementNoise | None = None,
                      process_noise: ProcessNoise = ProcessNoise()) -> LoopResult:
    """Fig. 4: u_s = -0.5 m/s for 3 s, 3 s of free swing, then ``controller`` ('free' for none) brings the
    crane to rest where it is. Metrics are taken from the switch-on time."""
    params = params or CraneParams()
    limits = limits or Limits()
    plant_config = plant_config or lab_plant_config(params, limits, dt)
    plant = CranePlant(plant_config)
    meas = plant.reset(FIG4_START)
    est = None
    if estimator == "ukf":
        est = SwingEstimator(params, dt, process_noise, measurement_noise or estimator_noise(params),
                             accel_limits=limits.accel, swing_sensor=plant_config.swing_sensor is not None)
        est.reset((FIG4_START[0], FIG4_START[1], 0.0))
    t_on = FIG4_DRIVE_TIME + FIG4_WAIT_TIME
    free = controller == "free"
    stream = FeedforwardStream(make_solver(formulation, params, dt))
    ctrl = None if free else make_controller(controller, params, limits, dt, l_f=FIG4_START[1])
    n = int(round((t_on + t_feedback) / dt))
    tab = _loop(plant, meas, stream, None, ctrl, est, n, pre_inputs=disturbance_experiment_inputs,
                t_on=math.inf if free else t_on)
    res = _result(tab, t_on, dict(experiment="swing-damping", controller=controller, estimator=estimator, dt=dt))
    on = res.t >= t_on - 1e-9
    phi_deg = np.degrees(np.abs(res.y[:, 2]))
    res.metrics = {
        "swing_at_switch_on_deg": float(phi_deg[on].max() if free else
                                        np.degrees(np.abs(res.y[(res.t >= t_on - 2.0) & ~on, 2])).max()),
        "time_to_0.5deg_s": _time_below(res.t[on], phi_deg[on], 0.5, t_on),
        "time_to_0.1deg_s": _time_below(res.t[on], phi_deg[on], 0.1, t_on),
        "residual_swing_deg": float(phi_deg[res.t >= res.t[-1] - 2.0].max()),
        "peak_command_m_s": [float(np.abs(res.u[on, 0]).max()), float(np.abs(res.u[on, 1]).max())],
        "phi_estimate_rms_deg": _phi_estimate_rms_deg(res),
    }
    return res


def _time_below(t, val, thr, t0):
    """Time after t0 from which ``val`` stays below ``thr`` (NaN if never)."""
    above = np.nonzero(val >= thr)[0]
    if len(above) == 0:
        return 0.0
    if above[-1] == len(val) - 1:
        return math.nan
    return float(t[above[-1] + 1] - t0)
