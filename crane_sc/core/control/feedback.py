"""The feedback law of one control period, as the offline loop and the feedback_controller node both run it.

``FeedbackLaw(mode)`` turns the state estimate (y^, v^) and the feedforward for [t_k, t_k+1) (a
crane_sc.core.feedforward.FeedforwardSample or anything with y, v, dv, u) into the command:

- ``sc``:  u = u_d (pure servo-constraint feedforward), velocity- and rate-limited;
- ``lqr``: u = u_d - K [y^ - y_d; v^ - v_d] (Eq. 38, 39), K of Eq. 37 for the crane linearised at rest;
- ``smc``: the sliding-mode law Eq. 42 on the surface Eq. 40 with v_d' of Eq. 49 (it contains the feedforward).

LQR operating point: the paper linearises at the final state of the trajectory and keeps K for the whole motion.
K depends only on the rope length, so the law has its LQRController precompute K on a grid over the admissible
rope lengths (``use_gain_grid``; ``select`` is allocation free at run time) and either holds the gain of a given
final rope length (``set_operating_point``, the paper's choice, used offline where the plan is known) or, with
``schedule=True``, takes the gain of the current desired rope length each period (the node's choice: the
feedforward stream does not carry the plan's end; at the end of a motion both coincide).

Swing damping at rest (``damp_command``, the controller's damped hold and ~/damp): an LQR of its own, Eq. 37 with
the weights ``damp`` (Q, R), scheduled on the current rope length, in the lqr and the smc mode alike. The tracking
weights of Table 3 keep the trolley near its path and leave the swing mode lightly damped once the path is gone:
damping ratio 0.16 / 0.10 / 0.04 at l = 3 / 5 / 12 m, 20 / 42 / more than 120 s from a 22 deg swing to rest
(load slower than 1 cm/s); the default damping weights (DAMP_Q) give 0.75 / 0.68 / 0.48 and 7 / 6 / 14 s, the
trolley moving up to 0.6 / 1.2 / 2.6 m from where it stopped, as it must to take the load's energy (offline, true
state, drive limits). Without ``damp`` the tracking law damps.

The load, not the trolley, on the path (lqr and smc modes; ``command(..., a_d)``):

- lean compensation: a horizontal force F_d on the load (wind) leans it by atan(a_d / g), a_d = F_d / m (the
  estimator's disturbance state). The desired state for the load path z_d under that force follows from the
  load's equilibrium along the rope, tan(phi) = (a_d - x2'') / (g - z2''): with the nominal desired swing phi_d,
  tan(phi_d) = -x2'' / (g - z2''), and (g - z2'') taken as g cos(phi_d) (its value up to the load's vertical
  acceleration, a few per cent; the lean itself is a small correction),
      phi_r = atan2(a_d + g sin(phi_d), g cos(phi_d)),  l_r = l_d cos(phi_d) / cos(phi_r),
      s_r = s_d + l_d sin(phi_d) - l_r sin(phi_r)
  (the same load position x2 = s + l sin(phi), z2 = l cos(phi)), and the feedback regulates towards
  (s_r, l_r, phi_r) with v_d. For a constant a_d this is exact at rest and on the path up to the rate of the shift;
  the SMC also has a_d in its model of the swing (SlidingModeController.command);
- integral action on the load's horizontal position (``integral_gain`` k_i in 1/s, 0: off): the estimated load
  position error e = x2^ - x2_d is integrated and shifts the trolley's reference, s_r -= k_i int e dt; an offset the
  model does not explain (a lean the disturbance estimate misses, a drive off its data sheet) is removed at the
  rate k_i. Anti-windup: the integral does not grow while the command is limited (velocity, rate or travel
  guard) and its shift is held within ``integral_limit`` m.
"""
from __future__ import annotations

import math

from ..params import CraneParams, Limits

from .lqr import LQRController
from .saturation import CommandLimiter, ControllerConfigError, check_vector
from .smc import SlidingModeController

__all__ = ["MODES", "FeedbackLaw", "DAMP_Q", "DAMP_R"]

MODES = ("sc", "lqr", "smc")
#: state weights of the damping LQR on [s, l, phi, s', l', phi'] errors (SI units; module docstring)
DAMP_Q = (30.0, 1000.0, 3.0e4, 30.0, 1000.0, 3.0e3)
#: input weights of the damping LQR on [u_s, u_l] in m/s
DAMP_R = (100.0, 100.0)
#: rope-length spacing in m of the damping gains (they vary slowly with l; a coarse grid keeps rebuilds short)
DAMP_GRID_STEP = 0.25


class FeedbackLaw:
    """Command (u_s, u_l) in m/s for one period; see the module docstring.

    ``lqr`` and ``smc`` are keyword dicts for LQRController (Q, R) and SlidingModeController (Table 3 names).
    ``grid_step`` is the rope-length spacing (m) of the precomputed LQR gains; ``stop_lag`` (s) the travel guard's
    delay before braking (CommandLimiter.set_stop_lag; default one period plus the drive lag). ``limiter`` is the
    CommandLimiter that emits every command of the mode (the controller's own for lqr and smc). ``damp`` (Q, R
    keywords of LQRController; e.g. DAMP_Q, DAMP_R as diagonals) builds the damping law of ``damp_command``.
    """

    def __init__(self, mode: str, params: CraneParams, limits: Limits, dt: float, lqr: dict | None = None,
                 smc: dict | None = None, schedule: bool = False, grid_step: float = 0.1, rate_limit: bool = True,
                 stop_lag: float | None = None, damp: dict | None = None, integral_gain: float = 0.0,
                 integral_limit: float = 0.5):
        if mode not in MODES:
            raise ControllerConfigError(f"unknown feedback mode {mode!r}; choose from {MODES}")
        self.mode, self.schedule = mode, bool(schedule)
        self.params, self.limits, self.dt = params, limits, dt   # what the law was built for (stop planning)
        self._lqr = self._smc = None
        if mode == "lqr":
            self._lqr = LQRController(params, limits, dt, rate_limit=rate_limit, **(lqr or {}))
            self._lqr.use_gain_grid(limits.l[0], limits.l[1], grid_step)
            self.set_operating_point(0.5 * (limits.l[0] + limits.l[1]))
        elif mode == "smc":
            self._smc = SlidingModeController(params, limits, dt, rate_limit=rate_limit, **(smc or {}))
        ctrl = self._lqr or self._smc
        self.limiter = CommandLimiter(limits, dt, rate_limit=rate_limit) if ctrl is None else ctrl.limiter
        if stop_lag is not None:
            self.limiter.set_stop_lag(stop_lag)
        for x, what in ((integral_gain, "integral_gain in 1/s"), (integral_limit, "integral_limit in m")):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not (math.isfinite(x) and x >= 0.0):
                raise ControllerConfigError(f"{what} must be a finite number >= 0, got {x!r}")
        self._ki, self._i_limit = float(integral_gain), float(integral_limit)
        self._integral = 0.0   # int (x2^ - x2_d) dt in m s
        self._damper = None
        if damp is not None and mode != "sc":
            self._damper = LQRController(params, limits, dt, rate_limit=rate_limit, **damp)
            self._damper.use_gain_grid(limits.l[0], limits.l[1], DAMP_GRID_STEP)
            self._damper.limiter = self.limiter   # one limiter: rate limit and travel guard continue across modes

    def set_operating_point(self, l_f: float) -> None:
        """LQR: use the gain for the rope length l_f in m (the final state of the plan, Sect. 5)."""
        if self._lqr is not None:
            if not math.isfinite(l_f):
                raise ControllerConfigError(f"operating-point rope length must be finite, got {l_f!r}")
            self._lqr.select(l_f)

    @property
    def gain(self):
        """The LQR gain in use (2 x 6 nested tuples), or None."""
        return None if self._lqr is None else self._lqr.gain

    def reset(self, u_prev=(0.0, 0.0)) -> None:
        """Start (again) from the drives' current command u_prev in m/s (the rate limit refers to it); the integral
        of the load position error restarts from zero."""
        (self._lqr or self._smc or self.limiter).reset(u_prev)
        self._integral = 0.0

    def set_drive_time_constants(self, tau_s: float, tau_l: float) -> None:
        """The drives' time constants in s as tracked by the estimator: the SMC's drive inverse uses them (its
        law holds the drive model: with the model's tau it left 93-96 mm of path error on trajectory 1 with drives
        x0.5 / x1.5, 1.9-2.2 mm with the true ones). Each is held within 0.25-4 x the model's. The LQR keeps
        the gains of the model (it is insensitive to the time constants: 0.3 / 2.1 mm there)."""
        if self._smc is None:
            return
        p = self.params
        self._smc.set_time_constants(min(max(tau_s, 0.25 * p.tau_s), 4.0 * p.tau_s),
                                     min(max(tau_l, 0.25 * p.tau_l), 4.0 * p.tau_l))

    @property
    def drive_time_constants(self) -> tuple:
        """(tau_s, tau_l) in s of the law's drive model (the SMC's; the model's in the other modes)."""
        return self._smc.time_constants if self._smc is not None else (self.params.tau_s, self.params.tau_l)

    @property
    def integral_shift(self) -> float:
        """The trolley reference shift of the integral action in m (module docstring)."""
        return -self._ki * self._integral

    def _reference(self, y, y_d, a_d: float) -> tuple:
        """The desired (s, l, phi) for the load on its path under the disturbance a_d, with the integral's shift
        (module docstring); ``y_d`` itself when neither applies."""
        ki = self._ki
        if a_d == 0.0 and ki == 0.0:
            return y_d
        s_r, l_r, phi_r = self.leaned(y_d, a_d)
        if ki > 0.0:
            x2_d = float(y_d[0]) + float(y_d[1]) * math.sin(float(y_d[2]))
            if not self.limiter.saturated:   # anti-windup: no growth while the command is limited
                self._integral += (float(y[0]) + float(y[1]) * math.sin(float(y[2])) - x2_d) * self.dt
            bound = self._i_limit / ki
            self._integral = min(max(self._integral, -bound), bound)
            s_r -= ki * self._integral
        return s_r, l_r, phi_r

    @property
    def saturated(self) -> bool:
        return self.limiter.saturated

    def command(self, y, v, ff, a_d: float = 0.0) -> tuple:
        """(u_s, u_l) in m/s from the estimate (y, v) and the feedforward sample ``ff`` for this period; ``a_d`` the
        estimated disturbance acceleration of the load in m/s^2 (+x) for the lean compensation (module docstring).

        Every command is velocity-, rate- and travel-limited: towards an end of the rail or the rope range it is
        capped so that the axis can still stop before it (CommandLimiter.set_position).
        """
        self.limiter.set_position(float(y[0]), float(y[1]))
        if self.mode == "sc":
            u = check_vector(ff.u, 2, "u_d")
            return self.limiter.apply(u[0], u[1])
        y_r = self._reference(y, ff.y, a_d)
        if self.mode == "lqr":
            if self.schedule:
                self._lqr.select(float(ff.y[1]))
            return self._lqr.command(y, v, y_r, ff.v, ff.u)
        return self._smc.command(y, v, y_r, ff.v, dv_d=ff.dv, a_d=a_d)

    def pendulum_damping(self, ls) -> dict:
        """Closed-loop damping ratio of the pendulum mode at the rope lengths ``ls`` (m): {"track": [...], "damp":
        [...]} for the tracking LQR (lqr mode) and the damping law (when built); the SMC is not linear-quadratic
        and reports none."""
        out = {}
        if self._lqr is not None:
            out["track"] = [self._lqr.damping(float(l)) for l in ls]
        if self._damper is not None:
            out["damp"] = [self._damper.damping(float(l)) for l in ls]
        return out

    def damp_command(self, y, v, rest, a_d: float = 0.0) -> tuple:
        """(u_s, u_l) in m/s that damps the swing and brings trolley and hoist back to ``rest`` (anything with y, v,
        dv, u: the rest state, v = 0), with the damping law (module docstring) or, without one, the tracking law;
        under the disturbance ``a_d`` (m/s^2) the load leans and the damped swing ends on that lean."""
        if self._damper is None:
            return self.command(y, v, rest, a_d)
        self.limiter.set_position(float(y[0]), float(y[1]))
        self._damper.select(float(y[1]))
        y_r = rest.y if a_d == 0.0 else self.leaned(rest.y, a_d)
        return self._damper.command(y, v, y_r, rest.v, rest.u)

    def leaned(self, y_d, a_d: float) -> tuple:
        """(s_r, l_r, phi_r): y_d with the same load position, leaned by the disturbance a_d (module docstring)."""
        s_d, l_d, phi_d = float(y_d[0]), float(y_d[1]), float(y_d[2])
        if a_d == 0.0:
            return s_d, l_d, phi_d
        if not math.isfinite(a_d):
            raise ControllerConfigError(f"disturbance acceleration must be finite, got {a_d!r}")
        g = self.params.g
        sp, cp = math.sin(phi_d), math.cos(phi_d)
        phi_r = math.atan2(a_d + g * sp, g * cp)
        l_r = l_d * cp / math.cos(phi_r)
        return s_d + l_d * sp - l_r * math.sin(phi_r), l_r, phi_r
