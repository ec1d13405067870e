"""UKF of the bridge crane's two swing angles (issue 15): state [s_x, s_y, l, phi_x, phi_y] and its rates from the
bridge, trolley and rope positions, the rope force and, where the crane has one, a rope-angle sensor: a two-axis
gimbal reading phi_x, phi_y, or one encoder per direction reading the rope's angle in each vertical plane
(``swing_kind``; crane_sim.bridge_plant).

filterpy's unscented Kalman filter with the planar estimator's batched hooks (crane_estimator.ukf: all sigma points
through the model in one numpy evaluation, the gain from one LU solve). The process model is the spatial model of
crane_sc.core.bridge.model integrated with RK4 under the held command, the drives' accelerations clipped as theirs
are; its noise is white acceleration, per drive and of the load sideways (load_accel / l on each swing angle), so
the settings scale with the rope as the planar filter's do. The measurement model is the positions (and speeds),
the rope force F_S = m (g e_z - r'') . n of the model and the swing sensors.

What the rope force tells about the swing: F_S - m g ~ m (l |n'|^2 - g |phi|^2 / 2 - s'' . (horizontal n)), so an
accelerating bridge or trolley shows the swing's sign in its own direction and a swinging load its amplitude; at
rest without swing sensors the sign of a swing is not observable (the planar estimator's mirror filter and probing
are not carried over yet: this filter starts from rest and tracks from there).

Optionally (``tau_rate`` > 0) the three drives' time constants are tracked, as their ratios to the model's in
random-walk states (as the planar filter's ``ProcessNoise.tau_rate``): a drive off its data sheet otherwise leaves
the filter a position lag that it explains by a swing. A drive that does not move is not identified (its ratio
only wanders within ``tau_std``).
"""
from __future__ import annotations

import math

import numpy as np
from types import SimpleNamespace

from filterpy.common import Q_discrete_white_noise

from crane_sc.core.bridge.model import SWING_SENSOR_KINDS, BridgeParams, accelerations, rope_force, swing_reading
from crane_sc.core.bridge.records import BridgeMeasurement

from .ukf import EstimatorDivergedError, EstimatorError, _BatchUKF, _SigmaPoints

__all__ = ["BridgeNoise", "BridgeSwingEstimator"]


class BridgeNoise:
    """Standard deviations of the measurements and the white accelerations of the process (SI units)."""

    def __init__(self, position: float = 1e-3, rope: float = 1e-3, speed: float = 1e-2, rope_force: float = 1.0,
                 swing: float = 2e-3, drive_accel=(0.005, 0.005, 0.005), load_accel: float = 0.01,
                 tau_rate: float = 0.0, tau_std: float = 0.3):
        if not (isinstance(tau_rate, (int, float)) and math.isfinite(tau_rate) and tau_rate >= 0.0):
            raise EstimatorError(f"BridgeNoise.tau_rate must be >= 0 /sqrt(s), got {tau_rate!r}")
        self.tau_rate = float(tau_rate)   #: 1/sqrt(s): random walk of the drives' time-constant ratios; 0: not tracked
        vals = dict(position=position, rope=rope, speed=speed, rope_force=rope_force, swing=swing,
                    load_accel=load_accel, tau_std=tau_std)
        for k, x in vals.items():
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x > 0.0):
                raise EstimatorError(f"BridgeNoise.{k} must be a positive number, got {x!r}")
        if len(drive_accel) != 3 or not all(math.isfinite(a) and a > 0.0 for a in drive_accel):
            raise EstimatorError(f"BridgeNoise.drive_accel must be three positive m/s^2, got {drive_accel!r}")
        self.__dict__.update(vals, drive_accel=tuple(float(a) for a in drive_accel))


class BridgeSwingEstimator:
    """``reset`` at a known state, then per period ``predict(u)`` with the command held over it and ``update(m)``
    with the measurement at its end; ``y``, ``v`` are the estimate."""

    def __init__(self, params: BridgeParams, dt: float, noise: BridgeNoise = BridgeNoise(), use_velocity: bool = False,
                 swing_sensor: bool = False, accel_limits=(3.0, 3.0, 5.0), alpha: float = 0.5, beta: float = 2.0,
                 kappa: float = 0.0, swing_kind: str = "cardan"):
        if not isinstance(params, BridgeParams):
            raise EstimatorError("params must be a BridgeParams")
        if not (math.isfinite(dt) and 0.0 < dt <= 1.0):
            raise EstimatorError(f"dt must be in (0, 1] s, got {dt!r}")
        self.p, self.dt, self.noise = params, float(dt), noise
        self.accel_limits = None if accel_limits is None else tuple(float(a) for a in accel_limits)
        self.use_velocity, self.swing_sensor = bool(use_velocity), bool(swing_sensor)
        if swing_kind not in SWING_SENSOR_KINDS:
            raise EstimatorError(f"swing_kind must be one of {SWING_SENSOR_KINDS}, got {swing_kind!r}")
        self.swing_kind = swing_kind   #: what the rope-angle sensor reads (crane_sc.core.bridge.model)
        self._substeps = max(1, math.ceil(self.dt / min(params.tau_x, params.tau_y, params.tau_l) - 1e-9))
        self.tracks_drives = noise.tau_rate > 0.0
        self._n = 13 if self.tracks_drives else 10
        self._tau_floor = 0.5 * self.dt / self._substeps   # a sigma point's drive no faster than half an RK4 step
        r = [noise.position, noise.position, noise.rope]
        if self.use_velocity:
            r += [noise.speed] * 3
        r += [noise.rope_force] + ([noise.swing] * 2 if self.swing_sensor else [])
        self._ukf = _BatchUKF(dim_x=self._n, dim_z=len(r), dt=self.dt, hx=self._hx, fx=self._fx,
                              points=_SigmaPoints(self._n, alpha=alpha, beta=beta, kappa=kappa,
                                                  sqrt_method=self._sqrt))
        self._ukf.R = np.diag(np.square(r))
        self._unit = Q_discrete_white_noise(2, self.dt, 1.0)
        self._u, self._ready = (0.0, 0.0, 0.0), False

    # --------------------------------------------------------------------------------- model hooks
    def _fx(self, sigmas, dt, u):
        """RK4 of the spatial model over dt with u held, for all sigma points (the rows of ``sigmas``)."""
        x = sigmas.T.copy()
        h = dt / self._substeps
        p, lim = self._model(x), self.accel_limits

        def f(z):
            return np.vstack([z[5:10], np.array(accelerations(z[0:5], z[5:10], u, p, lim))])
        y = x[0:10]
        for _ in range(self._substeps):
            k1 = f(y)
            k2 = f(y + 0.5 * h * k1)
            k3 = f(y + 0.5 * h * k2)
            k4 = f(y + h * k3)
            y = y + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        x[0:10] = y
        return x.T

    def _model(self, x):
        """The model for the state columns ``x``: the parameters, with each sigma point's drive time constants
        where they are tracked (the model functions take rows of them as they take rows of states)."""
        if not self.tracks_drives:
            return self.p
        p, floor = self.p, self._tau_floor
        return SimpleNamespace(tau_x=np.maximum(p.tau_x * x[10], floor), tau_y=np.maximum(p.tau_y * x[11], floor),
                               tau_l=np.maximum(p.tau_l * x[12], floor), g=p.g, load_mass=p.load_mass)

    def _hx(self, sigmas, u=None):
        x = sigmas.T
        rows = [x[0], x[1], x[2]]
        if self.use_velocity:
            rows += [x[5], x[6], x[7]]
        rows.append(rope_force(x[0:5], x[5:10], self._u if u is None else u, self._model(x), self.accel_limits))
        if self.swing_sensor:
            rows += list(swing_reading(x[3], x[4], self.swing_kind))
        return np.vstack(rows).T

    @staticmethod
    def _sqrt(a):
        try:
            return np.linalg.cholesky(a).T
        except np.linalg.LinAlgError as exc:
            raise EstimatorDivergedError(f"covariance not positive definite: {exc}") from None

    def _q(self) -> np.ndarray:
        """White accelerations of the three drives and of the load sideways (load_accel / l per swing angle)."""
        n, l = self.noise, max(float(self._ukf.x[2]), 0.1)
        Q = np.zeros((self._n, self._n))
        for i, sd in enumerate((*n.drive_accel, n.load_accel / l, n.load_accel / l)):
            Q[np.ix_([i, i + 5], [i, i + 5])] = self._unit * sd * sd
        if self.tracks_drives:
            Q[10:13, 10:13] = np.eye(3) * n.tau_rate ** 2 * self.dt
        return Q

    # ------------------------------------------------------------------------------------- filter
    def reset(self, y, v=(0.0,) * 5, std=(2e-3, 2e-3, 2e-3, 2e-3, 2e-3, 1e-3, 1e-3, 1e-3, 2e-3, 2e-3)) -> None:
        """Start at the state (y, v) with the standard deviations ``std`` (of [y; v], SI units)."""
        x = np.array([*y, *v], dtype=float)
        s = np.asarray(std, dtype=float)
        if x.shape != (10,) or s.shape != (10,) or not (np.all(np.isfinite(x)) and np.all(s > 0.0)):
            raise EstimatorError("reset needs a finite state (5 + 5) and ten positive standard deviations")
        if self.tracks_drives:   # the drives as the data sheet has them, within tau_std
            x = np.concatenate([x, np.ones(3)])
            s = np.concatenate([s, np.full(3, self.noise.tau_std)])
        self._ukf.x, self._ukf.P = x, np.diag(s * s)
        self._ready = True

    def predict(self, u) -> None:
        """The command (u_x, u_y, u_l) in m/s held over the coming period."""
        u = tuple(float(c) for c in u)
        if not self._ready or len(u) != 3 or not all(map(math.isfinite, u)):
            raise EstimatorError("predict needs a reset filter and a finite 3-vector command")
        self._u = u
        self._guarded(lambda: (setattr(self._ukf, "Q", self._q()), self._ukf.predict(u=u)))

    def update(self, m: BridgeMeasurement) -> None:
        """Fuse the measurement at the end of the period (after ``predict``)."""
        z = [m.s[0], m.s[1], m.l]
        if self.use_velocity:
            z += [m.ds[0], m.ds[1], m.dl]
        z.append(m.rope_force)
        if self.swing_sensor:
            if m.swing is None:
                raise EstimatorError("the filter fuses swing sensors but the measurement has none")
            z += list(m.swing)
        z = np.array(z, dtype=float)
        if not np.all(np.isfinite(z)):
            raise EstimatorError(f"measurement with a non-finite value: {z.tolist()!r}")
        self._guarded(lambda: self._ukf.update(z, u=self._u))

    def _guarded(self, step) -> None:
        x0, p0 = self._ukf.x, self._ukf.P
        try:
            step()
        except (np.linalg.LinAlgError, EstimatorDivergedError, FloatingPointError) as exc:
            self._ukf.x, self._ukf.P = x0, p0
            raise EstimatorDivergedError(f"bridge filter step failed: {exc}") from None
        if not (np.all(np.isfinite(self._ukf.x)) and np.all(np.isfinite(self._ukf.P))) or not self._ukf.x[2] > 0.0 \
                or not np.all(self._ukf.x[10:] > 0.0):
            self._ukf.x, self._ukf.P = x0, p0
            raise EstimatorDivergedError("bridge filter diverged (non-finite or a rope of no length): the last "
                                         "estimate kept")
        self._ukf.P = 0.5 * (self._ukf.P + self._ukf.P.T)

    @property
    def y(self) -> tuple:
        return tuple(float(c) for c in self._ukf.x[0:5])

    @property
    def v(self) -> tuple:
        return tuple(float(c) for c in self._ukf.x[5:10])

    @property
    def time_constants(self) -> tuple:
        """(tau_x, tau_y, tau_l) in s: tracked on line, else the model's."""
        r = self._ukf.x[10:13] if self.tracks_drives else (1.0, 1.0, 1.0)
        return tuple(float(t * c) for t, c in zip((self.p.tau_x, self.p.tau_y, self.p.tau_l), r))

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.diag(self._ukf.P))
