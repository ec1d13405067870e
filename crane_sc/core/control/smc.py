"""Sliding mode control for the underactuated crane (Sect. 5, Eq. 40-49), derived from Eq. 6 / Eq. 7.

Partition of Eq. 6, M v' = f + B u with f = q - k, into actuated a = (s, l) and unactuated u = (phi):

    M_aa = diag(tau_s, tau_l),  M_au = 0,  M_ua = [cos(phi), 0],  M_uu = l,
    f_a = [-s', -l'],  f_u = -g sin(phi) - 2 phi' l'.

Hence v_a' = M_aa^-1 (f_a + u) and v_u' = (f_u - cos(phi) s'') / l. Sliding variable (Eq. 40, 41), with the
errors y~ = y - y_d, v~ = v - v_d of Eq. 39:

    s = Theta_a v~_a + Lambda_a y~_a + Theta_u v~_u + Lambda_u y~_u = Theta_a v_a + Theta_u v_u + s_p,
    s_p' = -Theta_a v_d,a' - Theta_u v_d,u' + Lambda_a v~_a + Lambda_u v~_u.

Differentiating and inserting the dynamics (this is Eq. 42-48 with M_au = 0, where the paper's printed
transposes must be read as inverses):

    s' = M_s u + f_s + s_p',
    G   = Theta_a - Theta_u [cos(phi), 0] / l                 (2 x 2)
    M_s = G M_aa^-1                                            (Eq. 43)
    f_s = G M_aa^-1 f_a + Theta_u f_u / l                      (Eq. 44; M'_aa = M_aa, f'_a = f_a,
                                                                M'_uu = M_uu, f'_u = f_u - M_ua M_aa^-1 f_a)

Demanding s' = -kappa * sat(Phi^-1 s) (element-wise product, sat clips to [-1, 1]) gives Eq. 42,
u = -M_s^-1 (f_s + s_p' + kappa sat(Phi^-1 s)), computed here as the actuated acceleration

    a* = -G^-1 (Theta_u f_u / l + s_p' + kappa sat(Phi^-1 s)),    u = v_a + M_aa a* = (s' + tau_s a*_s, l' + tau_l a*_l).

Zero-order hold (``zoh=True``, default): the law is evaluated every dt and held, while the drives react
within tau ~ dt (tau_s = 30 ms, tau_l = 20 ms at dt = 10 ms). u = v_a + tau a* then delivers only
(tau / dt)(1 - exp(-dt / tau)) of a* over the period (79 % for the hoist), and on trajectory 1 the load
drifts by about 9 cm. The exact ZOH inverse of the first-order drive, u = v_a + tau_eff a* with
tau_eff = dt / (1 - exp(-dt / tau)) (-> tau as dt -> 0), makes the actuated velocities change by exactly
a* dt per period; ``zoh=False`` gives the continuous law above verbatim.

On the desired trajectory (s = 0) this reproduces the feedforward u_d, so the SMC is a complete law: the
``u_d`` argument of :meth:`SlidingModeController.command` is accepted for a common signature with the LQR and
ignored. By the matrix determinant lemma det G = det(Theta_a) (1 - cos(phi) w / l) with w = (Theta_a^-1
Theta_u)_s: M_s is singular at the rope length l = w cos(phi) (1.5 cos(phi) m for Table 3).

Desired accelerations v_d' (Eq. 49) are by default the backward difference (v_d,k - v_d,k-1) / dt of the
v_d passed to successive calls (zero on the first call after :meth:`reset`); for the implicit-Euler solver
this is exactly the acceleration of the step that produced v_d. A caller may pass ``dv_d`` instead; a loop
that solves one step ahead (u_{k+1} held over [t_k, t_{k+1})) should pass y_d, v_d of step k with
dv_d = (v_d,k+1 - v_d,k) / dt (trajectory 1, exact model: 4.3 mm load error; 5.3 mm with the internal
difference one step late; 9.6 mm comparing the state at t_k with the desired state at t_{k+1}).
"""
from __future__ import annotations

import math

import numpy as np

from ..params import CraneParams, Limits
from .saturation import (CommandLimiter, ControllerConfigError, ControllerSingularError, check_dt,
                         check_vector)

__all__ = ["SlidingModeController"]


def _mat(M, shape, name) -> np.ndarray:
    try:
        M = np.array(M, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControllerConfigError(f"{name} must be numeric with shape {shape}") from exc
    if M.shape != shape or not np.all(np.isfinite(M)):
        raise ControllerConfigError(f"{name} must be a finite array of shape {shape}, got {M!r}")
    return M


class SlidingModeController:
    """Sliding mode controller of Eq. 40-49, velocity- and rate-limited (see module docstring).

    Parameters
    ----------
    params : CraneParams
        tau_s, tau_l (s), g (m/s^2).
    limits : Limits
        Output limits (m/s, m/s^2); the rope-length and swing ranges are used to refuse a tuning whose M_s
        becomes singular or whose sliding surface is unstable inside the admissible workspace.
    dt : float
        Control period in s (rate limit, Eq. 49).
    theta_a, lambda_a : (2, 2) array_like
        Surface weights of the actuated velocity (dimensionless) and position errors (1/s). Table 3: I2, 0.5 I2.
    theta_u, lambda_u : (2,) array_like
        Weights of the swing-rate (m) and swing-angle (m/s) errors. Table 3: [1.5, 0], [-5.0, 0].
    kappa : (2,) array_like
        Reaching gains in m/s^2, > 0. Table 3: [1, 1].
    phi : (2,) or (2, 2) array_like
        Boundary-layer width in m/s (vector of widths or symmetric positive definite matrix). Table 3: I2.
    rate_limit : bool
        Limit the command change per period to ``limits.accel * dt``.
    singular_margin : float
        Refuse to act (ControllerSingularError) when |det G / det Theta_a| = |1 - w cos(phi) / l| is below it.
    zoh : bool
        Use the ZOH-exact drive inverse tau_eff instead of tau (see module docstring).
    """

    def __init__(self, params: CraneParams, limits: Limits, dt: float, theta_a=((1.0, 0.0), (0.0, 1.0)),
                 lambda_a=((0.5, 0.0), (0.0, 0.5)), theta_u=(1.5, 0.0), lambda_u=(-5.0, 0.0), kappa=(1.0, 1.0),
                 phi=((1.0, 0.0), (0.0, 1.0)), rate_limit: bool = True, singular_margin: float = 0.05,
                 zoh: bool = True):
        if not isinstance(params, CraneParams):
            raise ControllerConfigError("params must be a crane_sc.core.params.CraneParams")
        self.p = params
        self.dt = check_dt(dt)
        self.limiter = CommandLimiter(limits, self.dt, rate_limit=rate_limit)
        ta = _mat(theta_a, (2, 2), "theta_a")
        la = _mat(lambda_a, (2, 2), "lambda_a")
        tu = _mat(theta_u, (2,), "theta_u")
        lu = _mat(lambda_u, (2,), "lambda_u")
        ka = _mat(kappa, (2,), "kappa")
        ph = np.array(phi, dtype=float) if np.ndim(phi) != 1 else np.diag(_mat(phi, (2,), "phi"))
        ph = _mat(ph, (2, 2), "phi")
        det_ta = float(np.linalg.det(ta))
        if not abs(det_ta) > 1e-9 * max(1.0, float(np.max(np.abs(ta)))) ** 2:
            raise ControllerConfigError(f"theta_a must be non-singular (det = {det_ta:.3g}): M_s would be singular")
        if not np.all(ka > 0.0):
            raise ControllerConfigError(f"kappa must be positive reaching gains, got {ka!r}")
        if not np.allclose(ph, ph.T) or not np.min(np.linalg.eigvalsh(0.5 * (ph + ph.T))) > 0.0:
            raise ControllerConfigError(f"phi (boundary layer) must be symmetric positive definite, got {ph!r}")
        if not (math.isfinite(singular_margin) and 0.0 < singular_margin < 1.0):
            raise ControllerConfigError(f"singular_margin must be in (0, 1), got {singular_margin!r}")
        self.theta_a, self.lambda_a, self.theta_u, self.lambda_u = ta, la, tu, lu
        self.kappa, self.phi, self.singular_margin = ka, ph, float(singular_margin)
        #: w of the module docstring in m: M_s is singular at l = w cos(phi)
        self.singular_length = float(np.linalg.solve(ta, tu)[0])
        self._check_workspace(limits)
        # Per-call constants as Python floats (100 Hz, no numpy on the hot path).
        self._ta = tuple(map(float, ta.ravel()))
        self._la = tuple(map(float, la.ravel()))
        self._tu = tuple(map(float, tu))
        self._lu = tuple(map(float, lu))
        self._ka = tuple(map(float, ka))
        self._phi_inv = tuple(map(float, np.linalg.inv(ph).ravel()))
        self._det_ta = det_ta
        self.zoh = bool(zoh)
        self.set_time_constants(params.tau_s, params.tau_l)
        self.reset()

    def set_time_constants(self, tau_s: float, tau_l: float) -> None:
        """Use the drive time constants tau_s, tau_l in s in the drive inverse u = v_a + tau a* (e.g. the ones the
        estimator tracks: the law holds the drive model, the rest of it does not depend on tau)."""
        for t, name in ((tau_s, "tau_s"), (tau_l, "tau_l")):
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and t > 0.0):
                raise ControllerConfigError(f"{name} must be a positive time constant in s, got {t!r}")
        if self.zoh:
            # ZOH-exact inverse of the first-order drive: holding u over dt changes v_a by exactly a* dt.
            self._tau = tuple(self.dt / -math.expm1(-self.dt / t) for t in (tau_s, tau_l))
        else:
            self._tau = (float(tau_s), float(tau_l))
        self.time_constants = (float(tau_s), float(tau_l))

    # ------------------------------------------------------------------------------------ set-up
    def _check_workspace(self, limits: Limits) -> None:
        w = self.singular_length
        l_lo, l_hi = limits.l
        c_min = math.cos(max(abs(limits.phi[0]), abs(limits.phi[1])))
        m = self.singular_margin
        # Singular band of rope lengths (widened by the margin) must not meet the admissible range.
        if w > 0.0 and w * c_min / (1.0 + m) <= l_hi and w / (1.0 - m) >= l_lo:
            raise ControllerConfigError(
                f"M_s is singular at rope lengths {w * c_min:.3g}..{w:.3g} m, inside the admissible range "
                f"{l_lo:.3g}..{l_hi:.3g} m: choose theta_u / theta_a differently")
        for l in np.linspace(l_lo, l_hi, 12):
            poles = self.surface_poles(float(l))
            if not np.all(poles.real < 0.0):
                raise ControllerConfigError(
                    f"sliding surface is not stable at rope length {l:.3g} m (poles {np.round(poles, 4)})")

    def surface_poles(self, l: float) -> np.ndarray:
        """Poles (1/s) of the motion on s = 0, linearised at rest with rope length ``l`` (m).

        State [y~_s, y~_l, phi, phi']: on s = 0, v~_a = -Theta_a^-1 (Lambda_a y~_a + Theta_u phi' +
        Lambda_u phi), and the swing row of Eq. 7, l phi'' = -g phi - s'', closes the loop.
        """
        W = np.linalg.inv(self.theta_a)
        P = -W @ np.column_stack([self.lambda_a, self.lambda_u, self.theta_u])  # v~_a = P z
        w = self.singular_length
        Z = np.zeros((4, 4))
        Z[0:2, :] = P
        Z[2, 3] = 1.0
        # s'' = (dv~_a/dt)_s = -[W (Lambda_a v~_a + Theta_u phi'' + Lambda_u phi')]_s; solve for phi''.
        row = (W @ self.lambda_a @ P)[0].copy()
        row[2] -= self.p.g
        row[3] += (W @ self.lambda_u)[0]
        Z[3, :] = row / (l - w)
        return np.linalg.eigvals(Z)

    def reset(self, u_prev=(0.0, 0.0)) -> None:
        """Forget the previous v_d (Eq. 49) and command; the rate limit starts from ``u_prev`` (m/s)."""
        self.limiter.reset(u_prev)
        self._vd_prev = None
        #: last sliding variable s (m/s), for diagnostics
        self.last_surface = (0.0, 0.0)

    # ------------------------------------------------------------------------------------ control
    def command(self, y, v, y_d, v_d, u_d=None, dv_d=None, a_d: float = 0.0) -> tuple:
        """Command (u_s, u_l) in m/s (Eq. 42) from the estimate (y, v) and desired state (y_d, v_d).

        ``u_d`` is ignored (see module docstring). ``dv_d`` (m/s^2, rad/s^2) overrides the finite difference
        of Eq. 49. ``a_d`` (m/s^2, +x): an estimated horizontal disturbance acceleration of the load, which adds
        a_d cos(phi) to f_u (the force on the load, as crane_sim.plant has it): the law then holds a leaned swing
        without accelerating the trolley. Raises ControllerInputError on bad inputs, ControllerSingularError near
        det M_s = 0.
        """
        y = check_vector(y, 3, "y")
        v = check_vector(v, 3, "v")
        y_d = check_vector(y_d, 3, "y_d")
        v_d = check_vector(v_d, 3, "v_d")
        if dv_d is not None:
            dv_d = check_vector(dv_d, 3, "dv_d")
        elif self._vd_prev is None:
            dv_d = (0.0, 0.0, 0.0)
        else:
            vp, h = self._vd_prev, self.dt
            dv_d = ((v_d[0] - vp[0]) / h, (v_d[1] - vp[1]) / h, (v_d[2] - vp[2]) / h)
        l, phi = y[1], y[2]
        if not l > 0.0:
            raise ControllerSingularError(f"rope length must be positive, got {l!r} m")
        c = math.cos(phi)
        w_ratio = 1.0 - c * self.singular_length / l  # det G / det Theta_a
        if abs(w_ratio) < self.singular_margin:
            raise ControllerSingularError(
                f"M_s (Eq. 43) is near-singular at l = {l:.4g} m, phi = {phi:.4g} rad "
                f"(singular at l = {self.singular_length * c:.4g} m)")

        ta00, ta01, ta10, ta11 = self._ta
        la00, la01, la10, la11 = self._la
        tu0, tu1 = self._tu
        lu0, lu1 = self._lu
        ey0, ey1, eu = y[0] - y_d[0], y[1] - y_d[1], y[2] - y_d[2]
        ev0, ev1, evu = v[0] - v_d[0], v[1] - v_d[1], v[2] - v_d[2]
        # Eq. 40 and the derivative of s_p (Eq. 41).
        s0 = ta00 * ev0 + ta01 * ev1 + la00 * ey0 + la01 * ey1 + tu0 * evu + lu0 * eu
        s1 = ta10 * ev0 + ta11 * ev1 + la10 * ey0 + la11 * ey1 + tu1 * evu + lu1 * eu
        dsp0 = -(ta00 * dv_d[0] + ta01 * dv_d[1]) - tu0 * dv_d[2] + la00 * ev0 + la01 * ev1 + lu0 * evu
        dsp1 = -(ta10 * dv_d[0] + ta11 * dv_d[1]) - tu1 * dv_d[2] + la10 * ev0 + la11 * ev1 + lu1 * evu
        pi00, pi01, pi10, pi11 = self._phi_inv
        r0, r1 = pi00 * s0 + pi01 * s1, pi10 * s0 + pi11 * s1
        r0 = -1.0 if r0 < -1.0 else (1.0 if r0 > 1.0 else r0)
        r1 = -1.0 if r1 < -1.0 else (1.0 if r1 > 1.0 else r1)
        f_u_l = (-self.p.g * math.sin(phi) + a_d * c - 2.0 * v[2] * v[1]) / l
        b0 = tu0 * f_u_l + dsp0 + self._ka[0] * r0
        b1 = tu1 * f_u_l + dsp1 + self._ka[1] * r1
        # G = Theta_a - Theta_u [cos(phi), 0] / l; a* = -G^-1 b (2 x 2 inverse by hand).
        g00, g01 = ta00 - tu0 * c / l, ta01
        g10, g11 = ta10 - tu1 * c / l, ta11
        det = self._det_ta * w_ratio
        a0 = -(g11 * b0 - g01 * b1) / det
        a1 = -(-g10 * b0 + g00 * b1) / det
        self._vd_prev = v_d
        self.last_surface = (s0, s1)
        return self.limiter.apply(v[0] + self._tau[0] * a0, v[1] + self._tau[1] * a1)
