"""Unscented Kalman filter for the swing angle of the crane (Sect. 6 of the paper: "the swing angle is
estimated by an unscented Kalman filter based on measurements of rope length and rope force").

State x = [s, l, phi, s', l', phi', mu] (order of params.STATE_NAMES, then their rates, SI units), and mu the ratio
of the load's mass to the model's crane.load_mass: a random walk (``ProcessNoise.mass_rate``). The rope force is
m g to first order, so an error of the mass is a force offset of many load-cell sigma (3 % of 5 t: 30 sigma of a
50 N load pin) that the filter, without mu, could only explain by a swing: cos(phi) for a lighter load, l phi'^2
for a heavier one - measured 6-7 deg RMS of swing-estimate error on the industrial crane for a mass 3 % off. mu
takes the slow offset, the swing keeps the fast signature (twice the pendulum frequency, the coupling with the
trolley acceleration). A load picked up changes the mass faster than mu follows: crane_estimator.weighing weighs
it at rest.

Process model: Eq. 7 with the commanded input u = (u_s, u_l) held over dt, integrated with ``substeps``
classic RK4 steps, all 15 sigma points in one numpy evaluation (filterpy calls the model point by point; see
_BatchUKF). Optionally the drives' acceleration limits clip (u - v) / tau as the simulated and real drives do.

Process noise (``ProcessNoise``): piecewise-constant white accelerations of s, l and phi over each period (filterpy
``Q_discrete_white_noise``), in units that scale with the crane and set every period from the estimate:

- the drives: drive_accel, small. A velocity-controlled drive follows its command as Eq. 3, 4 model it, and the
  encoders measure the rest. A large value (0.05 m/s^2 before) let the filter explain encoder noise as trolley
  accelerations, which the model turns into a swing: a phantom swing of 0.05-0.25 deg after a transfer on a 12 m
  rope that the LQR fed back into a real one, and a swing error of 0.4 deg RMS with drives 50 % off their time
  constants (0.005 m/s^2: 0.004 deg and 0.04 deg; test_ukf.py, README). A term in proportion to the modelled
  acceleration, meant for drives off their data sheet, made both worse and is not offered;
- the swing: a horizontal disturbance acceleration load_accel of the load (wind, an unmodelled push), in m/s^2,
  which swings the pendulum by phi'' = load_accel / l: the same intent for a 3 m and a 20 m rope;
- the mass ratio mu: a random walk of mass_rate per sqrt(s) (a fraction), from mass_std at a start;
- optionally the disturbance a_d = F_d / m (``disturbance_std`` > 0): the horizontal force on the load (wind) over
  its mass, m/s^2, as a first-order Gauss-Markov state (correlation time ``disturbance_time``, stationary std
  ``disturbance_std``) - a constant wind is followed, and without evidence the state returns to zero instead of
  wandering off as a random walk would. It enters as the plant has it (crane_sim.plant): phi'' += a_d cos(phi) / l,
  F_S += m a_d sin(phi). A steady force only leans the load by atan(a_d / g): the rope force changes by the second
  order (m g / cos), so from s, l and F_S alone a_d is not observable (it stays at its prior). With a swing sensor
  it is: the lean is measured;
- optionally the drives' time constants (``tau_rate`` > 0): their ratios to the model's tau_s, tau_l as random-walk
  states (from ``tau_std`` at the first start; a restart keeps them), in the drive model of Eq. 3, 4 and of the
  rope force. A drive off its data sheet otherwise leaves the filter a position lag it explains by a swing: on
  trajectory 1 of the lab crane with the drives x1.5 SC+LQR on the filter went 9.9 mm RMS off the path with the
  model's tau, 2.1 mm with tau tracked (on the true state 2.1 mm; the estimates 0.0449 / 0.0300 s for 0.045 /
  0.030 s). A drive that does not move (the hoist of a pure transfer) is not identified: its ratio only wanders.

Measurement noise of the rope force: ``MeasurementNoise.rope_force`` in N; the nodes and the offline loop set it
as a fraction of the load's weight m g (``MeasurementNoise.from_sensors`` / ``with_rope_force_relative``), so the
filter weighs the load cell the same for 13 kg and 40 t.

Measurement model: z = [s, l, F_S], optionally [s', l'] (joint_state_broadcaster velocities) and the rope angle phi
of a swing sensor (``swing_sensor``: an encoder on the rope's suspension, joint ``swing``), which removes the
sign ambiguity below. The rope force
F_S = m (g cos(phi) - s'' sin(phi) - l'' + l phi'^2) (model.rope_force) depends on u through s'', l''.

Observability trap: near rest F_S is even in phi, so the rope force alone gives |phi| but not its sign; the
sign comes from the coupling with the trolley acceleration (the -m s'' sin(phi) term of F_S and the
-cos(phi) s'' / l term of phi''). A swing that starts while the trolley stands still is therefore only
resolved once the trolley moves (see test/unit/test_ukf.py).

The swing angle is a plain real number (no wrap-around): the model holds for a taut rope with the load below
the trolley, |phi| < pi/2, and an estimate outside that range counts as divergence.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Optional

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter, unscented_transform
from scipy.linalg.lapack import dgesv as _gesv
from scipy.linalg.lapack import dpotrf as _potrf

from crane_sc.core import model
from crane_sc.core.params import STATE_NAMES, CraneParams, Limits, SensorNoise, check_vector

__all__ = ["EstimatorError", "EstimatorDivergedError", "MeasurementNoise", "ProcessNoise", "SwingEstimator",
           "ROPE_FORCE_RELATIVE", "STATE", "MEASUREMENT_NAMES", "DISTURBANCE_STATE", "DRIVE_STATES", "NODE_TAU_RATE",
           "NODE_LEAN_STD"]

#: names of the filter state, in order (mu: the load's mass over the model's); with a disturbance state
#: (ProcessNoise.disturbance_std > 0) DISTURBANCE_STATE follows
STATE = tuple(STATE_NAMES) + tuple("d" + n for n in STATE_NAMES) + ("mu",)
#: the horizontal disturbance acceleration of the load, F_d / m in m/s^2 (+x), when estimated
DISTURBANCE_STATE = "a_d"
#: the drives' time constants over the model's (tau_s, tau_l), when tracked (ProcessNoise.tau_rate > 0); they follow
DRIVE_STATES = ("tau_ratio_s", "tau_ratio_l")
_PHI = STATE_NAMES.index("phi")
_AD = len(STATE)   # index of a_d
#: |phi| in rad beyond which the estimate is taken as diverged: the model (taut rope, load below the trolley)
#: holds for |phi| < pi/2, so phi is a plain real number and needs no wrap-around
_MAX_SWING = 0.5 * math.pi
#: state sign flips of the mirrored swing hypothesis (phi, phi' negated): the same rope force and joint readings
#: while the trolley does not accelerate (module docstring)
_MIRROR = np.array([1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
#: default std of the rope force as a fraction of the load's weight m g: the simulated laboratory crane's load cell
#: (1 N at 12.9 kg)
ROPE_FORCE_RELATIVE = 0.008
#: the estimator node's defaults where they differ from ProcessNoise's (which reproduce the paper's filter): a real
#: drive differs from its data sheet, so the node tracks the time constants (1/sqrt(s)); with a swing sensor it
#: estimates the wind's force, with a lean prior in rad for a light load (3 N on 12.9 kg lean it by 0.024 rad)
NODE_TAU_RATE, NODE_LEAN_STD = 0.01, 0.02
#: measurement channels in order; ds, dl only with ``use_velocity=True``, swing only with ``swing_sensor=True``
MEASUREMENT_NAMES = ("s", "l", "rope_force", "ds", "dl", "swing")


#: the state row of each measurement channel that is a state (the rope force is computed)
_MEASURED_STATE = {"s": 0, "l": 1, "ds": 3, "dl": 4, "swing": _PHI}


def _all_finite(a) -> bool:
    """All entries of the array ``a`` finite. A finite sum of squares proves it (a NaN or an infinity makes it NaN or
    infinite) at half the cost of np.isfinite; only a non-finite sum (or an overflow of it) needs the entry test."""
    r = a.ravel()
    return math.isfinite(np.dot(r, r)) or bool(np.isfinite(a).all())


def _columns(values, k: int) -> np.ndarray:
    """The (len(values), k) array with each value along its row: an operand of the sigma points' rows (see the
    models, SwingEstimator._fx)."""
    c = np.empty((len(values), k))
    c.T[:] = values
    return c


class EstimatorError(ValueError):
    """Bad estimator configuration or measurement (NaN, wrong size, wrong call order)."""


class EstimatorDivergedError(RuntimeError):
    """The filter produced a non-finite state or covariance; the estimate must not be used."""


def _pos(x, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)) or not (
            math.isfinite(x) and x > 0.0):
        raise EstimatorError(f"{what} must be a positive finite number, got {x!r}")
    return float(x)


def _vec(x, n: int, what: str, positive: bool = False) -> tuple:
    """``x`` as ``n`` finite (optionally positive) floats, else EstimatorError."""
    a = check_vector(x, n, what, error=EstimatorError)
    if positive and not min(a) > 0.0:
        raise EstimatorError(f"{what} must be {n} positive numbers, got {x!r}")
    return a


@dataclass(frozen=True)
class MeasurementNoise:
    """Standard deviations of the measurement channels (include quantisation: resolution / sqrt(12))."""

    s: float = 1e-3          #: trolley position, m
    l: float = 1e-3          #: rope length, m
    rope_force: float = 1.0  #: rope force, N
    ds: float = 1e-2         #: trolley velocity, m/s
    dl: float = 1e-2         #: rope velocity, m/s
    swing: float = 2e-3      #: rope angle of a swing sensor (joint ``swing``), rad

    def __post_init__(self) -> None:
        for f in fields(self):
            _pos(getattr(self, f.name), f"MeasurementNoise.{f.name}")

    def with_rope_force_relative(self, fraction: float, weight: float) -> "MeasurementNoise":
        """A copy with the rope-force std ``fraction`` of the load's weight ``weight`` = m g in N."""
        return dataclasses.replace(self, rope_force=_pos(fraction, "rope-force noise fraction") * _pos(weight, "m g"))

    @classmethod
    def from_sensors(cls, sensors: SensorNoise) -> "MeasurementNoise":
        """Standard deviations matching ``sensors``: the larger of the noise and the quantisation noise
        (resolution / sqrt(12)); with the laboratory sensors the noise dominates."""
        q = lambda std, res: max(std, res / math.sqrt(12.0), 1e-9)  # noqa: E731
        return cls(s=q(sensors.s, sensors.s_resolution), l=q(sensors.l, sensors.l_resolution),
                   rope_force=q(sensors.rope_force, sensors.rope_force_resolution), ds=q(sensors.ds, 0.0),
                   dl=q(sensors.dl, 0.0), swing=q(sensors.swing, 0.0))


@dataclass(frozen=True)
class ProcessNoise:
    """White accelerations of the process model, in units that scale with the crane (module docstring)."""

    drive_accel: tuple = (0.005, 0.005)  #: m/s^2, (trolley, hoist)
    load_accel: float = 0.01             #: m/s^2, horizontal acceleration of the load; phi'' = load_accel / l
    mass_rate: float = 0.002             #: 1/sqrt(s), random walk of the mass ratio mu
    mass_std: float = 0.05               #: initial std of mu (the model's mass within about 5 %)
    #: m/s^2, stationary std of the estimated disturbance acceleration a_d (a Gauss-Markov state); 0: no a_d state
    disturbance_std: float = 0.0
    disturbance_time: float = 20.0       #: s, correlation time of a_d (the wind's mean changes over minutes)
    #: 1/sqrt(s), random walk of the drives' time constants over the model's (tracked on line); 0: not tracked
    tau_rate: float = 0.0
    tau_std: float = 0.3                 #: initial std of those ratios (the data sheet within about 30 %)

    def __post_init__(self) -> None:
        if isinstance(self.tau_rate, bool) or not isinstance(self.tau_rate, (int, float)) \
                or not (math.isfinite(self.tau_rate) and self.tau_rate >= 0.0):
            raise EstimatorError(f"ProcessNoise.tau_rate must be >= 0 /sqrt(s), got {self.tau_rate!r}")
        _pos(self.tau_std, "ProcessNoise.tau_std")
        if isinstance(self.disturbance_std, bool) or not isinstance(self.disturbance_std, (int, float)) \
                or not (math.isfinite(self.disturbance_std) and self.disturbance_std >= 0.0):
            raise EstimatorError(f"ProcessNoise.disturbance_std must be >= 0 m/s^2, got {self.disturbance_std!r}")
        _pos(self.disturbance_time, "ProcessNoise.disturbance_time")
        _vec(self.drive_accel, 2, "ProcessNoise.drive_accel", positive=True)
        _pos(self.load_accel, "ProcessNoise.load_accel")
        _pos(self.mass_rate, "ProcessNoise.mass_rate")
        _pos(self.mass_std, "ProcessNoise.mass_std")


def _unscented_transform(sigmas, Wm, Wc, noise_cov=None, mean_fn=None, residual_fn=None, weighted=None):
    """filterpy.kalman.unscented_transform for plain means and residuals (the filter's): x = Wm sigmas,
    P = y^T diag(Wc) y + noise_cov with y = sigmas - x. diag(Wc) y is applied as a row scaling, the same products
    without building and multiplying the (2n+1)^2 diagonal matrix; ``weighted(Wc, y)`` may do it (_BatchUKF's, with
    the weights broadcast once)."""
    if mean_fn is not None or residual_fn not in (None, np.subtract):
        return unscented_transform(sigmas, Wm, Wc, noise_cov, mean_fn, residual_fn)
    x = np.dot(Wm, sigmas)
    y = sigmas - x
    P = np.dot(y.T, y * Wc[:, np.newaxis] if weighted is None else weighted(Wc, y))
    if noise_cov is not None:
        P += noise_cov
    return x, P


class _SigmaPoints(MerweScaledSigmaPoints):
    """filterpy's Merwe scaled sigma points (its weights, order and square root U of (lambda + n) P) built with
    three array operations: x, then x + U[k], then x - U[k] for all rows k at once. filterpy loops over the 2n
    points in Python (x - (-U[k]), the same number); it draws sigma points twice a period, a fifth of the cost."""

    def __init__(self, n, alpha, beta, kappa, sqrt_method):
        super().__init__(n, alpha=alpha, beta=beta, kappa=kappa, sqrt_method=sqrt_method)
        lambda_ = self.alpha ** 2 * (n + self.kappa) - n   # as filterpy's sigma_points computes it
        self._scale = np.array(lambda_ + n)   # 0-d: numpy multiplies by it at 2/3 the cost of a Python float

    def sigma_points(self, x, P):
        """The (2n+1, n) sigma points of the mean x (n,) and covariance P (n, n)."""
        n = self.n
        if n != np.size(x):
            raise ValueError(f"expected size(x) {n}, but size is {np.size(x)}")
        U = self.sqrt(self._scale * P)
        sigmas = np.empty((2 * n + 1, n))
        sigmas[0] = x
        np.add(x, U, out=sigmas[1:n + 1])
        np.subtract(x, U, out=sigmas[n + 1:])
        return sigmas


class _BatchUKF(UnscentedKalmanFilter):
    """filterpy's UKF with the process and measurement models evaluated for all sigma points in one call (``fx``
    and ``hx`` take the (2n+1, n) array of sigma points and return (2n+1, n) and (2n+1, dim z)) and the cross
    covariance as one matrix product; filterpy loops over the sigma points in Python there (3x the cost of the
    whole filter step). Same equations; residuals are plain differences. Also:

    - the unscented transforms by _unscented_transform (filterpy's, without the diagonal weight matrix);
    - the gain K = Pxz S^-1 and S^-1 y (for the NIS) by one LU solve with S instead of filterpy's inv(S) and
      products (``SI`` = inv(S) is computed only if read);
    - the prior, posterior and measurement are kept as references, not copies: x and P are only ever replaced
      by new arrays (here and in SwingEstimator), never changed in place."""

    _SI = None

    def __init__(self, *args, **kwargs):
        self._wc_rows = {}   # see _weighted
        super().__init__(*args, **kwargs)

    @property
    def SI(self):
        """inv(S) of the last update (filterpy's attribute; computed on demand, the filter uses a solve)."""
        if self._SI is None:
            self._SI = np.linalg.inv(self.S)
        return self._SI

    @SI.setter
    def SI(self, value):
        self._SI = value

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = (self.fx if fx is None else fx)(sigmas, dt, **fx_args)

    def _weighted(self, Wc, y):
        """diag(Wc) y: each row of ``y`` times its weight, as an elementwise product with the weights broadcast to
        the shape of ``y`` once (numpy broadcasts a column at twice the cost of a same-shape product)."""
        rows = self._wc_rows.get(y.shape)
        if rows is None or rows[0] is not Wc:
            rows = self._wc_rows[y.shape] = (Wc, np.broadcast_to(Wc[:, np.newaxis], y.shape).copy())
        return rows[1] * y

    def cross_variance(self, x, z, sigmas_f, sigmas_h):
        return np.dot(self._weighted(self.Wc, sigmas_f - x).T, sigmas_h - z)

    def predict(self, dt=None, UT=None, fx=None, **fx_args):
        """filterpy's predict: sigma points of (x, P) through fx, their unscented transform plus Q, and the sigma
        points of the prediction for the update."""
        if dt is None:
            dt = self._dt
        self.compute_process_sigmas(dt, fx, **fx_args)
        if UT is None:
            self.x, self.P = _unscented_transform(self.sigmas_f, self.Wm, self.Wc, self.Q, self.x_mean, self.residual_x,
                                                 self._weighted)
        else:
            self.x, self.P = UT(self.sigmas_f, self.Wm, self.Wc, self.Q, self.x_mean, self.residual_x)
        self.sigmas_f = self.points_fn.sigma_points(self.x, self.P)
        self.x_prior, self.P_prior = self.x, self.P

    def update(self, z, R=None, UT=None, hx=None, **hx_args):
        """filterpy's update with a batched ``hx``: S = Pzz + R, K = Pxz S^-1, x += K y, P -= K S K^T; also
        ``SIy`` = S^-1 y for the normalised innovation squared y^T S^-1 y."""
        if z is None:
            self.z = np.array([[None] * self._dim_z]).T
            self.x_post, self.P_post = self.x, self.P
            return
        if hx is None:
            hx = self.hx
        if R is None:
            R = self.R
        elif np.isscalar(R):
            R = np.eye(self._dim_z) * R
        self.sigmas_h = np.atleast_2d(hx(self.sigmas_f, **hx_args))
        if UT is None:
            zp, self.S = _unscented_transform(self.sigmas_h, self.Wm, self.Wc, R, self.z_mean, self.residual_z,
                                              self._weighted)
        else:
            zp, self.S = UT(self.sigmas_h, self.Wm, self.Wc, R, self.z_mean, self.residual_z)
        Pxz = self.cross_variance(self.x, zp, self.sigmas_f, self.sigmas_h)
        self.y = y = self.residual_z(z, zp)
        n = Pxz.shape[0]
        rhs = np.empty((Pxz.shape[1], n + 1))
        rhs[:, :n] = Pxz.T
        rhs[:, n] = y
        # S^-1 [Pxz^T | y] from one LU factorisation (LAPACK gesv, as numpy's inv; singular S fails as there)
        _, _, sol, info = _gesv(self.S, rhs)
        if info > 0:
            raise np.linalg.LinAlgError("Singular matrix")
        if info < 0:
            raise ValueError(f"illegal value in argument {-info} of gesv")
        self.SI = None
        self.K = sol[:, :n].T   # Kalman gain
        self.SIy = sol[:, n]
        self.x = self.state_add(self.x, np.dot(self.K, y))
        self.P = self.P - np.dot(self.K, np.dot(self.S, self.K.T))
        self.z = z
        self.x_post, self.P_post = self.x, self.P
        self._log_likelihood = None
        self._likelihood = None
        self._mahalanobis = None


class SwingEstimator:
    """UKF (filterpy) estimating [s, l, phi, s', l', phi'] from s, l, F_S (and optionally s', l').

    Parameters
    ----------
    params : CraneParams
        Model parameters of Eq. 7 (tau_s, tau_l in s, g in m/s^2, load mass in kg).
    dt : float
        Filter period in s (one predict per control period).
    process_noise : ProcessNoise
        White accelerations of the drives and of the load (module docstring). The default trusts the swing model
        (load_accel 0.01 m/s^2, i.e. 0.002 rad/s^2 on a 5 m rope): near rest the swing is unobservable from the
        rope force (see above), and a filter that lets phi wander there feeds a phantom swing to the feedback,
        which then excites a real one. Raise load_accel when unmodelled swings (gusts, a swing at start) must be
        followed.
    measurement_noise : MeasurementNoise
        Standard deviations of the measurements (SI units).
    initial_std : 6 floats
        Default initial standard deviations of the state for ``reset`` (m, m, rad, m/s, m/s, rad/s); the
        default suits a start from rest (load hanging still). Pass ``std`` to ``reset`` otherwise.
    use_velocity : bool
        Also use s', l' when the measurement provides them.
    accel_limits : 2 floats or None
        Drive acceleration limits (|s''|, |l''|) in m/s^2 clipping (u - v) / tau in the process model, as the
        drives (and crane_sim) do; default Limits().accel. None: pure Eq. 7.
    substeps : int or None
        RK4 steps per predict; default: steps no longer than the fastest drive time constant (RK4 on the
        drive lag is unstable beyond 2.8 tau), so one step at 100 Hz (tau_l = 20 ms), five at 10 Hz. One 10 ms
        step follows the plant to 1e-7 rad over 10 s of trajectory 1 without measurements (test_ukf).
    alpha, beta, kappa : float
        Merwe scaled sigma-point parameters.
    swing_sensor : bool
        Also fuse the rope angle phi of a swing sensor when the measurement carries one (``swing``).
    """

    def __init__(self, params: CraneParams, dt: float, process_noise: ProcessNoise = ProcessNoise(),
                 measurement_noise: MeasurementNoise = MeasurementNoise(),
                 initial_std=(2e-3, 2e-3, 2e-3, 1e-3, 1e-3, 2e-3), use_velocity: bool = False,
                 accel_limits: Optional[tuple] = Limits().accel, substeps: Optional[int] = None,
                 alpha: float = 0.5, beta: float = 2.0, kappa: float = 0.0, swing_sensor: bool = False):
        if not isinstance(params, CraneParams):
            raise EstimatorError("params must be a CraneParams")
        if not isinstance(measurement_noise, MeasurementNoise):
            raise EstimatorError("measurement_noise must be a MeasurementNoise")
        self.p, self.dt = params, _pos(dt, "dt in s")
        if substeps is None:   # RK4 steps no longer than the fastest drive time constant (stable, accurate)
            substeps = max(1, math.ceil(self.dt / min(params.tau_s, params.tau_l) - 1e-9))
        if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 100:
            raise EstimatorError(f"substeps must be an integer in [1, 100], got {substeps!r}")
        self._initial_std = np.array(_vec(initial_std, 6, "initial_std", positive=True))
        self._alim = None if accel_limits is None else _vec(accel_limits, 2, "accel_limits", True)
        self.accel_limits = self._alim   #: (trolley, hoist) m/s^2 of the drive model, None: unlimited
        self.measurement_noise = measurement_noise
        self._substeps = substeps
        self._tau_floor = 0.5 * self.dt / substeps
        self.use_velocity, self.swing_sensor = bool(use_velocity), bool(swing_sensor)
        self._channels = MEASUREMENT_NAMES[:3] + (MEASUREMENT_NAMES[3:5] if self.use_velocity else ()) \
            + (("swing",) if self.swing_sensor else ())
        self._r = np.array([getattr(measurement_noise, n) for n in self._channels]) ** 2
        self._r_cache = {}
        self._hx_plans, self._columns_cache = {}, {}   # see _measured_rows, _drive_columns
        if not isinstance(process_noise, ProcessNoise):
            raise EstimatorError("process_noise must be a ProcessNoise")
        self.process_noise = process_noise
        self.disturbance = process_noise.disturbance_std > 0.0
        if self.disturbance and not self.swing_sensor:
            raise EstimatorError("a disturbance state (ProcessNoise.disturbance_std > 0) needs the swing sensor "
                                 "(swing_sensor=True): without it the force is not observable and its estimate "
                                 "would only wander in the controller's lean compensation")
        self.tracks_drives = process_noise.tau_rate > 0.0
        self.state_names = STATE + ((DISTURBANCE_STATE,) if self.disturbance else ()) \
            + (DRIVE_STATES if self.tracks_drives else ())
        _N = self._n = len(self.state_names)
        self._tau = _N - 2 if self.tracks_drives else None   # index of tau_ratio_s
        # the mirrored swing: phi, phi' and the lean (a_d) change sign
        self._mirror_signs = np.concatenate([_MIRROR, [-1.0] * self.disturbance, [1.0, 1.0] * self.tracks_drives])
        # Q = sum_i sigma_i^2 G_i with the unit blocks G_i (position, rate) of each coordinate; sigma_i per period
        self._q_unit = np.zeros((3, _N, _N))
        for i in range(3):
            self._q_unit[i][np.ix_([i, i + 3], [i, i + 3])] = Q_discrete_white_noise(2, self.dt, 1.0)
        self._q = np.zeros((_N, _N))
        self._q_fixed = (self._q_unit[0] * process_noise.drive_accel[0] ** 2
                         + self._q_unit[1] * process_noise.drive_accel[1] ** 2)
        self._q_fixed[6, 6] = process_noise.mass_rate ** 2 * self.dt
        if self.disturbance:   # the exact discretisation of the Gauss-Markov state over dt
            sd, tc = process_noise.disturbance_std, process_noise.disturbance_time
            self._q_fixed[_AD, _AD] = sd * sd * -math.expm1(-2.0 * self.dt / tc)
        if self.tracks_drives:
            for i in (self._tau, self._tau + 1):
                self._q_fixed[i, i] = process_noise.tau_rate ** 2 * self.dt
        self.recoveries = 0  #: how often a non-positive-definite covariance had to be repaired
        points = _SigmaPoints(_N, alpha=_pos(alpha, "alpha"), beta=float(beta), kappa=float(kappa),
                              sqrt_method=self._sqrt)
        self._ukf = _BatchUKF(dim_x=_N, dim_z=len(self._channels), dt=self.dt, hx=self._hx, fx=self._fx,
                              points=points)
        self._set_q()
        self._ukf.R = np.diag(self._r)
        self._u = None
        self._ready = self._predicted = self._corrected = False
        self._nis = self._ll = None
        self._last_idx = ()

    def _set_q(self) -> None:
        """The process noise of the coming period: the swing's scales with the estimated rope length."""
        l = float(self._ukf.x[1])
        l = l if l > 0.0 else 1.0   # (before reset: x = 0)
        q = self._q   # in place, every period: the constant part plus the swing's block
        np.multiply(self._q_unit[2], (self.process_noise.load_accel / l) ** 2, out=q)
        q += self._q_fixed
        self._ukf.Q = q

    # ------------------------------------------------------------------------------ model hooks
    # Both models take all 2n + 1 sigma points at once, as the rows of the transposed (n, k) array: one numpy
    # operation per term for all points. On 15 points an operation costs its call (about 0.5 us), not its
    # arithmetic, so the constants that combine with whole rows are (2, k) arrays (_columns, _drive_columns):
    # numpy broadcasts a (2, 1) column at twice the cost of a same-shape operand.
    def _fx(self, sigmas, dt, u):
        """Eq. 7 over dt with u held, for all sigma points at once (rows of ``sigmas``): classic RK4 substeps on
        the (n, k) transposed array, the drive accelerations clipped as the drives do."""
        x = sigmas.T.copy()
        # the command and the drives' time constants are constant over the period (the tracked ones random walks)
        u, drives = _columns(u, x.shape[1]), self._drives(x)
        h = dt / self._substeps
        for _ in range(self._substeps):
            k1 = self._rates(x, u, drives)
            k2 = self._rates(x + (0.5 * h) * k1, u, drives)
            k3 = self._rates(x + (0.5 * h) * k2, u, drives)
            k4 = self._rates(x + h * k3, u, drives)
            x += (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        return x.T

    def _rates(self, x, u, drives):
        """x' of the (n, k) state columns ``x`` for the (2, k) command ``u`` and the ``drives`` of _drives (Eq. 7):

        s'', l'' = (u - v) / tau, clipped (Eq. 3, 4);  phi'' = (-g sin(phi) - 2 phi' l' - cos(phi) s'') / l
        (model.swing_rhs), + a_d cos(phi) / l with the disturbance, whose Gauss-Markov decay is a_d' = -a_d / T."""
        d = np.zeros(x.shape)   # mu and the time-constant ratios: random walks (process noise only)
        d[0:3] = x[3:6]
        d[3:5] = self._drive_acc(x[3:5], u, drives)
        d[5] = model.swing_rhs(x[0:3], x[3:6], d[3], self.p)
        if self.disturbance:   # the horizontal force on the load (crane_sim.plant) and its Gauss-Markov decay
            d[5] += x[_AD] * np.cos(x[2]) / x[1]
            d[_AD] = -(1.0 / self.process_noise.disturbance_time) * x[_AD]
        return d

    def _hx(self, sigmas, u, idx=(0, 1, 2)):
        """Measurements of the channels ``idx`` (positions in the filter's channels) of all sigma points (rows of
        ``sigmas``) at once; the drive accelerations in F_S are clipped as in the process model."""
        x = sigmas.T
        rows, j = self._measured_rows(idx)
        z = x[rows]   # the channels that are states; the rope force's row is computed
        if j is not None:
            z[j] = self._rope_force(x, _columns(u, x.shape[1]))
        return z.T

    def _rope_force(self, x, u):
        """The rope force of the (n, k) state columns ``x`` for the (2, k) command ``u``:

        F_S = mu m (g cos(phi) - s'' sin(phi) - l'' + l phi'^2) (+ mu m a_d sin(phi)),

        the load's acceleration along the rope of model.rope_force_from_accelerations (Eq. 7, 8) without its terms
        that cancel (sin^2 + cos^2, phi''): the same value to round-off in a third of the operations."""
        m, g = self.p.load_mass, self.p.g
        dds, ddl = self._drive_acc(x[3:5], u, self._drives(x))
        sp, cp, l, dphi = np.sin(x[2]), np.cos(x[2]), x[1], x[5]
        force = m * (g * cp - dds * sp - ddl + l * dphi * dphi)
        if self.disturbance:   # the horizontal force m a_d on the load: its component along the rope
            force += m * x[_AD] * sp
        return x[6] * force

    def _measured_rows(self, idx):
        """(state rows of the channels ``idx``, the position of the rope force among them or None); cached."""
        plan = self._hx_plans.get(idx)
        if plan is None:
            names = [self._channels[i] for i in idx]
            rows = [_MEASURED_STATE.get(n, 0) for n in names]   # (row 0: a placeholder for the rope force)
            plan = self._hx_plans[idx] = (rows, names.index("rope_force") if "rope_force" in names else None)
        return plan

    @staticmethod
    def _drive_acc(v, u, drives):
        """(s'', l'') = (u - v) / tau of the drives (Eq. 3, 4; model.drive_accelerations) for the (2, k) rows ``v``
        of s', l' and the ``drives`` (tau, limits) of _drives, clipped to the limits as the drives do."""
        tau, limits = drives
        acc = (u - v) / tau
        return acc if limits is None else np.minimum(np.maximum(acc, limits[0]), limits[1])

    def _drives(self, x):
        """The drives' (tau, limits) for the (n, k) state columns ``x``: tau = (tau_s, tau_l) as (2, k) rows, the
        model's or the tracked ones; limits the (2, k) rows (-limit, +limit) of (s'', l''), or None (pure Eq. 7)."""
        tau, limits = self._drive_columns(x.shape[1])
        if self._tau is not None:
            # a sigma point's time constant no shorter than half an RK4 step (stable; a real drive is never that fast)
            tau = np.maximum(tau * x[self._tau:self._tau + 2], self._tau_floor)
        return tau, limits

    def _drive_columns(self, k):
        """The model's (tau_s, tau_l) and the limits (-, +) as (2, k) rows for k sigma points, read-only: built
        once per k and time constants rather than in every model call (4 us a period)."""
        key = (k, self.p.tau_s, self.p.tau_l)
        c = self._columns_cache.get(key)
        if c is None:
            tau = _columns((self.p.tau_s, self.p.tau_l), k)
            limits = None if self._alim is None else (-_columns(self._alim, k), _columns(self._alim, k))
            for a in (tau,) + (limits or ()):
                a.flags.writeable = False
            c = self._columns_cache[key] = (tau, limits)
        return c

    def _sqrt(self, a):
        """Matrix square root for the sigma points; a non-PD covariance is repaired, never propagated."""
        a = 0.5 * (a + a.T)
        if _all_finite(a):    # Cholesky does not check finiteness
            # LAPACK potrf directly: numpy's cholesky (the same lower factor) costs 5x its call overhead here
            c, info = _potrf(a, lower=1, clean=1)
            if info == 0:
                return c.T   # the upper factor, as filterpy's sigma points expect
            if info < 0:
                raise ValueError(f"illegal value in argument {-info} of potrf")
        return np.linalg.cholesky(self._repair(a)).T

    def _repair(self, a):
        if not np.all(np.isfinite(a)):
            raise EstimatorDivergedError("state covariance is not finite")
        w, v = np.linalg.eigh(a)
        self.recoveries += 1
        floor = 1e-12 * max(float(np.max(np.abs(w))), 1e-12)
        return (v * np.maximum(w, floor)) @ v.T

    # ------------------------------------------------------------------------------- public API
    def reset(self, y, v=None, std=None, mass=None) -> None:
        """Start from y = (s, l, phi), v = y' (default: at rest) with initial standard deviations ``std`` (6: of y
        and v); ``mass`` = (mu, its std) to keep what the filter knows of the mass (default: the model's, with
        ProcessNoise.mass_std)."""
        y = _vec(y, 3, "y = (s, l, phi)")
        v = (0.0, 0.0, 0.0) if v is None else _vec(v, 3, "v")
        if not y[1] > 0.0:
            raise EstimatorError(f"rope length must be > 0 m, got {y[1]!r}")
        if not abs(y[2]) < _MAX_SWING:
            raise EstimatorError(f"swing angle must be within +-pi/2 rad (load below the trolley), got {y[2]!r}")
        std = self._initial_std if std is None else np.array(_vec(std, 6, "std", positive=True))
        mu, mu_std = (1.0, self.process_noise.mass_std) if mass is None else mass
        pn = self.process_noise
        extra, stds = [float(mu)], [mu_std]
        if self.disturbance:
            extra.append(0.0)
            stds.append(pn.disturbance_std)
        if self.tracks_drives:   # a restart keeps what the filter learnt of the drives
            i = self._tau
            old = self._ukf.x[i:i + 2]
            if np.all(old > 0.0):   # (before the first reset filterpy's state is zero)
                extra += old.tolist()
                stds += np.sqrt(np.diag(self._ukf.P)[i:i + 2]).tolist()
            else:
                extra += [1.0, 1.0]
                stds += [pn.tau_std, pn.tau_std]
        self._ukf.x = np.array(y + v + tuple(extra))
        self._ukf.P = np.diag(np.append(std, stds) ** 2)
        self._u, self._predicted, self._nis, self._ll, self._ready = None, False, None, None, True
        self._corrected = False

    def predict(self, u) -> None:
        """Propagate over dt with the command u = (u_s, u_l) in m/s that is held over this period."""
        if not self._ready:
            raise EstimatorError("call reset() first")
        u = _vec(u, 2, "command u = (u_s, u_l) in m/s")
        # the last valid estimate for a failed step: references suffice, the filter's x and P are only ever replaced
        # by new arrays (_BatchUKF, _check, reset, set_load_mass, forget_swing, assign), never changed in place
        x0, p0 = self._ukf.x, self._ukf.P
        self._predicted = False  # a failed predict leaves no valid sigma points for update()
        self._set_q()
        self._guarded(x0, p0, lambda: self._ukf.predict(u=u))
        self._u, self._predicted, self._corrected = u, True, False

    def update(self, measurement=None, gate: float | None = None, gated=("s", "l"), gate_floor: float = 0.0) -> tuple:
        """Correct with a measurement at the end of the last predicted period; returns the names of the channels
        rejected by the gate (empty tuple: all fused).

        ``measurement``: None (missing: keep the prediction), an object with attributes s, l, rope_force
        (and ds, dl) such as crane_sim.Measurement, a mapping name -> value, or a sequence in the order of
        the filter's channels (MEASUREMENT_NAMES without ds, dl unless use_velocity, without swing unless
        swing_sensor). Entries that are None are missing.

        ``gate``: outlier gate on the normalised innovation |z_i - z^_i| / sqrt(S_ii) of the channels ``gated``:
        a channel beyond it and also more than ``gate_floor`` (its unit) from the prediction (a forged or glitched
        sample, e.g. s 0.3 m off = 600 sigma) is not fused; the update is redone from the prediction with the other
        channels. The floor keeps drives that differ from the model (persistent innovations of a few sigma, but
        millimetres) from being gated. Several updates of one period are allowed (channels
        arriving separately: the measurement noises are independent, so sequential updates equal a joint one).
        """
        if not self._predicted:
            raise EstimatorError("predict(u) must be called before update()")
        self._nis = self._ll = None
        z = self._select(measurement)
        if z is None:
            return ()
        idx, vals = z
        if self._corrected:
            # a second update of the period: filterpy's update uses sigmas_f, which must describe the current
            # (corrected) estimate, not the prediction, or the first measurement would be counted twice
            self._ukf.sigmas_f = self._ukf.points_fn.sigma_points(self._ukf.x, self._ukf.P)
        x0, p0 = self._ukf.x, self._ukf.P   # (references: see predict)
        self._correct(idx, vals, x0, p0)
        if gate is None:
            return ()
        s_diag = np.diag(self._ukf.S)
        out = [k for k, i in enumerate(idx) if self._channels[i] in gated
               and abs(self._ukf.y[k]) > max(gate * math.sqrt(s_diag[k]), gate_floor)]
        if not out:
            return ()
        rejected = tuple(self._channels[idx[k]] for k in out)
        self._ukf.x, self._ukf.P = x0, p0
        keep = [k for k in range(len(idx)) if k not in out]
        self._nis = self._ll = None
        if keep:
            self._correct(tuple(idx[k] for k in keep), vals[keep], x0, p0)
        return rejected

    def _correct(self, idx, vals, x0, p0) -> None:
        u, hx = self._u, self._hx   # _BatchUKF.update evaluates hx for all sigma points at once, inside the guard
        self._guarded(x0, p0, lambda: self._ukf.update(vals, R=self._noise(idx), hx=lambda s: hx(s, u, idx)))
        self._nis = float(self._ukf.y @ self._ukf.SIy)   # y^T S^-1 y
        self._corrected, self._last_idx = True, idx

    def innovation(self, name: str) -> float | None:
        """Measurement minus prediction of channel ``name`` in the last update (None if it was not fused)."""
        if name not in self._channels:
            raise EstimatorError(f"this filter has no measurement channel {name!r} (channels {self._channels})")
        if self._nis is None or self._channels.index(name) not in self._last_idx:
            return None
        return float(self._ukf.y[self._last_idx.index(self._channels.index(name))])

    def measurement_std(self, name: str) -> float:
        """The standard deviation the filter assumes for channel ``name`` (its unit)."""
        if name not in self._channels:
            raise EstimatorError(f"this filter has no measurement channel {name!r} (channels {self._channels})")
        return float(math.sqrt(self._r[self._channels.index(name)]))

    def log_likelihood(self) -> float | None:
        """log N(r; 0, S) of the innovation r of the last update (None if it had no measurement): the evidence of
        the measurement for this filter's hypothesis (crane_estimator.runtime compares mirrored swings with it)."""
        if self._nis is None:
            return None
        if self._ll is None:
            sign, logdet = np.linalg.slogdet(self._ukf.S)
            self._ll = -0.5 * (self._nis + logdet + len(self._ukf.y) * math.log(2.0 * math.pi))
        return self._ll

    def set_load_mass(self, mass: float, std: float = 0.01) -> None:
        """Use the load mass ``mass`` in kg from now on (weighed at rest: crane_estimator.weighing) as the model's:
        mu = 1 with the relative uncertainty ``std``; the rope-force noise stays (a load cell's noise does not
        change with the load)."""
        self.p = self.p.with_(load_mass=_pos(mass, "load mass in kg"))
        x, P = self._ukf.x.copy(), self._ukf.P.copy()
        x[6] = 1.0
        P[6, :] = P[:, 6] = 0.0
        P[6, 6] = _pos(std, "mass std") ** 2
        self._ukf.x, self._ukf.P = x, P

    @property
    def mass_ratio(self) -> tuple:
        """(mu, its std): the estimated mass over the model's (for ``reset(..., mass=...)`` after a gap)."""
        return float(self._ukf.x[6]), float(math.sqrt(self._ukf.P[6, 6]))

    @property
    def load_mass(self) -> float:
        """The estimated load mass in kg: the model's times mu."""
        return self.p.load_mass * float(self._ukf.x[6])

    def forget_swing(self, std=None) -> None:
        """The swing is no longer known (a foreign command moved the drives, a sensor fault): keep the estimate but
        reset the uncertainty of phi and phi' (and of the drive velocities, which the unknown command moved) to
        ``std`` (6 standard deviations; None: the initial ones), without correlations to the other states."""
        if not self._ready:
            raise EstimatorError("call reset() first")
        std = self._initial_std if std is None else np.array(_vec(std, 6, "std", positive=True))
        P = self._ukf.P.copy()
        for i in (2, 3, 4, 5):
            P[i, :] = P[:, i] = 0.0
            P[i, i] = std[i] ** 2
        self._ukf.P = P

    def assign(self, other: "SwingEstimator", mirrored: bool = False) -> None:
        """Take the state and covariance of ``other`` (same model), with the swing mirrored (phi, phi' negated)
        if ``mirrored``: the hypothesis that the load swings on the other side. Call between periods (after an
        update; a further update of the same period is allowed)."""
        x, P = other._ukf.x.copy(), other._ukf.P.copy()
        if mirrored:
            t = self._mirror_signs
            x, P = t * x, (t[:, None] * P) * t[None, :]
        self._ukf.x, self._ukf.P = x, P
        self._u, self._predicted, self._nis, self._ll, self._ready = other._u, other._predicted, None, None, \
            other._ready
        # a further update of this period must draw its sigma points from the assigned estimate
        self._corrected = other._predicted

    def _noise(self, idx):
        """Measurement covariance R of the channels ``idx`` (a few channel subsets occur: cached)."""
        R = self._r_cache.get(idx)
        if R is None:
            R = self._r_cache[idx] = np.diag(self._r[list(idx)])
            R.flags.writeable = False
        return R

    def _select(self, m):
        if m is None:
            return None
        if isinstance(m, Mapping):
            raw = [m.get(n) for n in self._channels]
        elif hasattr(m, "s") and hasattr(m, "rope_force"):
            raw = [getattr(m, n, None) for n in self._channels]
        else:
            try:
                raw = list(m)
            except TypeError:
                raise EstimatorError(f"unsupported measurement {m!r}") from None
            if len(raw) != len(self._channels):
                raise EstimatorError(f"measurement must have {len(self._channels)} values {self._channels}, "
                                     f"got {len(raw)}")
        idx, vals = [], []
        for i, val in enumerate(raw):
            if val is None:
                continue
            if (type(val) is not float and (isinstance(val, bool)
                                            or not isinstance(val, (int, float, np.floating, np.integer)))) \
                    or not math.isfinite(val):
                raise EstimatorError(f"measurement {self._channels[i]} must be a finite number, got {val!r}")
            idx.append(i)
            vals.append(float(val))
        return (tuple(idx), np.array(vals)) if idx else None

    def _guarded(self, x0, p0, filter_step) -> None:
        """Run a filterpy step; on any non-finite result restore the last valid estimate and raise."""
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # non-finite results are checked below
                filter_step()
        except (EstimatorDivergedError, np.linalg.LinAlgError, ValueError) as exc:
            self._ukf.x, self._ukf.P = x0, p0
            raise EstimatorDivergedError(f"UKF step failed ({exc}); last valid estimate kept") from exc
        self._check(x0, p0)

    def _check(self, x0, p0) -> None:
        """Finite state and covariance, l > 0, |phi| < pi/2, mu > 0 after a step, else restore (x0, p0) and raise.

        P is kept exactly symmetric (filterpy's sums leave rounding asymmetry). Its definiteness is _sqrt's
        business: filterpy factorises every covariance it draws sigma points from (the predicted one at the
        end of predict, the corrected one at the next predict), and _sqrt repairs it there."""
        f = self._ukf
        P = 0.5 * (f.P + f.P.T)
        x = f.x.tolist()
        if not (_all_finite(f.x) and _all_finite(P)) or not x[1] > 0.0 \
                or not abs(x[_PHI]) < _MAX_SWING or not x[6] > 0.0 \
                or (self._tau is not None and not all(r > 0.0 for r in x[self._tau:])):
            bad, f.x, f.P = f.x, x0, p0
            raise EstimatorDivergedError(f"UKF diverged (state {bad!r}; the last valid estimate is kept)")
        f.P = P

    @property
    def y(self) -> tuple:
        """Estimated (s, l, phi) in m, m, rad."""
        return tuple(self._ukf.x[0:3].tolist())

    @property
    def v(self) -> tuple:
        """Estimated (s', l', phi') in m/s, m/s, rad/s."""
        return tuple(self._ukf.x[3:6].tolist())

    @property
    def covariance(self) -> np.ndarray:
        """State covariance (a copy, n x n in the order of ``state_names``), SI units squared (mu: dimensionless)."""
        return self._ukf.P.copy()

    @property
    def std(self) -> np.ndarray:
        """Standard deviations of the state estimate (m, m, rad, m/s, m/s, rad/s, mu's, and a_d's in m/s^2)."""
        return np.sqrt(np.diag(self._ukf.P))

    @property
    def disturbance_force(self) -> tuple:
        """(F_d, its std) in N (+x): the estimated horizontal force on the load, the estimated mass times a_d;
        (0, 0) without a disturbance state."""
        if not self.disturbance:
            return 0.0, 0.0
        m = self.load_mass
        return m * float(self._ukf.x[_AD]), m * float(math.sqrt(self._ukf.P[_AD, _AD]))

    @property
    def time_constants(self) -> tuple:
        """(tau_s, tau_l, their stds) in s: tracked on line (ProcessNoise.tau_rate > 0), else the model's (std 0)."""
        p = self.p
        if self._tau is None:
            return p.tau_s, p.tau_l, 0.0, 0.0
        r, P, i = self._ukf.x, self._ukf.P, self._tau
        return (p.tau_s * float(r[i]), p.tau_l * float(r[i + 1]), p.tau_s * math.sqrt(P[i, i]),
                p.tau_l * math.sqrt(P[i + 1, i + 1]))

    def identified_time_constants(self, rel_std: float = 0.1) -> tuple:
        """(tau_s, tau_l) in s for a controller's drive model: each tracked one once its std is below ``rel_std`` of
        it (identified), else the model's (a drive that has not moved enough, e.g. the hoist of a pure transfer)."""
        tau_s, tau_l, sd_s, sd_l = self.time_constants
        return (tau_s if sd_s < rel_std * tau_s else self.p.tau_s, tau_l if sd_l < rel_std * tau_l else self.p.tau_l)

    @property
    def disturbance_accel(self) -> float:
        """The estimated a_d = F_d / m in m/s^2 (+x), 0 without a disturbance state."""
        return float(self._ukf.x[_AD]) if self.disturbance else 0.0

    @property
    def nis(self) -> Optional[float]:
        """Normalised innovation squared r^T S^-1 r of the last update (None if it had no measurement)."""
        return self._nis

    def load_position(self) -> tuple:
        """Estimated load position (x2, z2) = (s + l sin(phi), l cos(phi)) in m, z down (Eq. 50)."""
        return model.output(self._ukf.x[0:3].tolist())
