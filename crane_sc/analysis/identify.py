"""Actuator time constant from a recorded velocity step response (the tau_s, tau_l of Eq. 3, 4; Table 1).

Model: the drive follows its velocity command with first-order lag and an optional dead time T_d,

    v'(t) = (u(t - T_d) - v(t)) / tau,

with the command u held between samples (zero-order hold). Record convention (as LoopResult and
``crane-sc simulate``): row k holds the time t_k, the command applied over [t_k, t_k+1) and the velocity
measured at t_k. Sampling must be uniform (period h). With T_d = (n + f) h, 0 <= f < 1, the exact discrete
response is

    v_k+1 = a v_k + b2 u_k-n + b1 u_k-n-1,   a = exp(-h/tau), b2 = 1 - exp(-(1-f) h/tau), b1 = exp(-(1-f) h/tau) - a,

(``scipy.signal.lfilter``); before the record the command is taken as its first value. tau, T_d and the
initial velocity are fitted with ``scipy.optimize.least_squares``; their standard errors come from the Jacobian
at the optimum (covariance s^2 (J^T J)^-1, s^2 = residual sum of squares / (N - p)). A parameter that ends on a
bound (a dead time of 0) is left out of that covariance.

Keep the steps small: a drive that reaches its acceleration limit (|du| / tau > a_max, 3 m/s^2 by default) is no
longer first order and the fit is biased; ``DriveFit.warnings`` says so.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import f as f_dist
from scipy.signal import lfilter

__all__ = ["IdentificationError", "DriveFit", "load_step_csv", "simulate_drive", "fit_time_constant"]


class IdentificationError(ValueError):
    """Data that cannot identify a drive: bad columns or numbers, non-uniform sampling, no step."""


@dataclass(frozen=True)
class DriveFit:
    """Result of :func:`fit_time_constant` (SI units: s, m/s or rad/s as the data)."""

    tau: float              #: time constant, s
    tau_std: float          #: its standard error (1 sigma), s
    dead_time: float        #: dead time T_d, s (0 if not fitted)
    dead_time_std: float    #: its standard error, s (NaN if not fitted or on its bound 0)
    v0: float               #: fitted initial velocity
    rms_residual: float     #: RMS of measured - model velocity
    n_samples: int
    dt: float               #: sample period h, s
    peak_accel: float       #: largest |du| / tau of the record, velocity unit / s
    warnings: tuple = field(default=())

    def summary(self) -> str:
        td = (f"{1e3 * self.dead_time:.2f} ms" + (f" +/- {1e3 * self.dead_time_std:.2f} ms"
                                                 if math.isfinite(self.dead_time_std) else " (on its bound)"))
        lines = [f"tau = {1e3 * self.tau:.2f} ms +/- {1e3 * self.tau_std:.2f} ms (1 sigma, "
                 f"{100 * self.tau_std / self.tau:.1f} %)",
                 f"dead time = {td}",
                 f"RMS residual {self.rms_residual:.3g} over {self.n_samples} samples at h = {1e3 * self.dt:.3g} ms; "
                 f"peak |du|/tau = {self.peak_accel:.3g}"]
        return "\n".join(lines + [f"warning: {w}" for w in self.warnings])


def load_step_csv(path: str, t_col: str = "t", u_col: str = "command", v_col: str = "velocity"):
    """(t, u, v) arrays from a CSV file with a header row naming the three columns."""
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            names = reader.fieldnames or []
            missing = [c for c in (t_col, u_col, v_col) if c not in names]
            if missing:
                raise IdentificationError(f"{path}: missing column(s) {', '.join(missing)}; found {', '.join(names)}")
            rows = [(r[t_col], r[u_col], r[v_col]) for r in reader]
    except OSError as exc:
        raise IdentificationError(f"cannot read {path}: {exc}") from exc
    try:
        data = np.array(rows, dtype=float).reshape(-1, 3)
    except ValueError as exc:
        raise IdentificationError(f"{path}: non-numeric value ({exc})") from exc
    return data[:, 0], data[:, 1], data[:, 2]


def _check(t, u, v):
    t, u, v = (np.asarray(a, dtype=float).reshape(-1) for a in (t, u, v))
    if not (t.size == u.size == v.size) or t.size < 10:
        raise IdentificationError(f"need at least 10 samples of t, command and velocity of equal length, got "
                                  f"{t.size}, {u.size}, {v.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(u)) and np.all(np.isfinite(v))):
        raise IdentificationError("the record contains NaN or inf")
    dts = np.diff(t)
    h = float(np.median(dts))
    if not h > 0.0 or np.max(np.abs(dts - h)) > 0.01 * h:
        raise IdentificationError(f"sampling must be uniform (period varies from {dts.min():.6g} to "
                                  f"{dts.max():.6g} s); resample the record first")
    if np.ptp(u) <= 0.0:
        raise IdentificationError("the command never changes: a step is needed to identify the drive")
    return t, u, v, h


def simulate_drive(h: float, u, tau: float, dead_time: float = 0.0, v0: float = 0.0) -> np.ndarray:
    """Sampled velocities v_k of the model (module docstring) for commands u_k held over [t_k, t_k + h)."""
    u = np.asarray(u, dtype=float)
    if not (h > 0.0 and tau > 0.0 and dead_time >= 0.0):
        raise IdentificationError(f"need h > 0, tau > 0, dead time >= 0; got {h!r}, {tau!r}, {dead_time!r}")
    n = int(math.floor(dead_time / h))
    f = dead_time / h - n
    a = math.exp(-h / tau)
    e2 = math.exp(-(1.0 - f) * h / tau)
    b = np.zeros(n + 3)
    b[n + 1], b[n + 2] = 1.0 - e2, e2 - a
    # deviation from the command held before the record; the constant part decays from v0 to u_0
    w = u - u[0]
    k = np.arange(u.size)
    return u[0] + (v0 - u[0]) * a ** k + lfilter(b, [1.0, -a], w)


def fit_time_constant(t, u, v, dead_time: bool = True, accel_limit: float | None = 3.0,
                      max_dead_time: float | None = None) -> DriveFit:
    """Fit tau (and T_d, v0) of the first-order drive to a record (t in s, command u, velocity v)."""
    t, u, v, h = _check(t, u, v)
    td_max = max_dead_time if max_dead_time is not None else min(0.25 * (t[-1] - t[0]), 1.0)
    # start from the best tau of a coarse grid (T_d = 0): the cost is not convex far from the optimum
    grid = np.geomspace(0.2 * h, 0.2 * (t[-1] - t[0]), 40)
    costs = [np.sum((simulate_drive(h, u, g, 0.0, v[0]) - v) ** 2) for g in grid]
    tau0 = float(grid[int(np.argmin(costs))])

    def resid(p):
        return simulate_drive(h, u, p[0], p[1] if dead_time else 0.0, p[-1]) - v

    span, du = t[-1] - t[0], max(float(np.ptp(u)), 1e-9)
    # parameters p = [tau, (T_d,) v0]
    x0, lo, hi, scale = [tau0, v[0]], [1e-3 * h, -np.inf], [10.0 * span, np.inf], [tau0, du]
    if dead_time:
        x0.insert(1, min(0.5 * h, 0.5 * td_max))
        lo.insert(1, 0.0)
        hi.insert(1, td_max)
        scale.insert(1, h)
    sol = least_squares(resid, x0, bounds=(lo, hi), x_scale=scale, method="trf")
    if not sol.success:
        raise IdentificationError(f"the fit did not converge: {sol.message}")
    p = sol.x
    dof = max(t.size - len(p), 1)
    s2 = 2.0 * sol.cost / dof
    free = np.nonzero(sol.active_mask == 0)[0]
    std = np.full(len(p), np.nan)
    jf = sol.jac[:, free]
    try:
        cov = s2 * np.linalg.inv(jf.T @ jf)
        std[free] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        pass
    tau = float(p[0])
    peak = float(np.max(np.abs(np.diff(u))) / tau)
    warnings = []
    if accel_limit is not None and peak > accel_limit:
        warnings.append(f"the largest command step asks for {peak:.3g} /s^2 > the acceleration limit {accel_limit:g}: "
                        "a drive that saturates is not first order, the fit is biased; use smaller steps")
    if tau < h:
        warnings.append(f"tau = {1e3 * tau:.3g} ms is below the sample period {1e3 * h:.3g} ms: poorly resolved")
    fit = DriveFit(tau, float(std[0]), float(p[1]) if dead_time else 0.0, float(std[1]) if dead_time else math.nan,
                   float(p[-1]), float(np.sqrt(np.mean(sol.fun ** 2))), int(t.size), h, peak, tuple(warnings))
    if dead_time and fit.dead_time > 0.0:
        # keep T_d only if it explains the data significantly better than T_d = 0 (F test, 99 %): with smooth
        # excitation a lag and a delay look alike, only tau + T_d is identified, and noise alone was seen to move
        # tau by 15 % into an insignificant T_d of half a period
        plain = fit_time_constant(t, u, v, dead_time=False, accel_limit=accel_limit)
        rss, rss0 = 2.0 * sol.cost, plain.rms_residual ** 2 * t.size
        if (rss0 - rss) / max(rss / dof, 1e-300) < f_dist.ppf(0.99, 1, dof):
            return plain
    return fit
