"""LQR feedback of the bridge crane around its servo-constraint feedforward (Sect. 5, Eq. 37-39 in space).

State x = [y; v] = [s_x, s_y, l, phi_x, phi_y, s_x', s_y', l', phi_x', phi_y'], input u = [u_x, u_y, u_l]. A and B
are the spatial model (crane_sc.core.bridge.model.accelerations) linearised at rest on rope length l by complex
step - nothing derived by hand. At rest the linearisation splits into the two planar pendulums and the hoist (the
axes couple only through swing, second order), so on a gain grid over the rope length the schedule is the planar
one per axis; away from rest the feedback acts on the full spatial error of the servo-constraint solution.

Weights from allowed deviations (crane_sc.core.control.lqr.Deviations, Bryson's rule): both horizontal axes get the
position, speed and correction of the planar trolley, the hoist those of the planar rope, both swing angles the
sideways sway of the load (sway / l, sway_speed / l), so one intent holds on every rope length.

u = u_d - K [y - y_d; v - v_d] (our sign convention, as the planar LQRController), clipped to the drives' speed
limits and rate-limited to their accelerations (per period, accel * dt).
"""
from __future__ import annotations

import math

import numpy as np

from ..control.lqr import Deviations, lqr_gain
from ..control.saturation import ControllerConfigError, ControllerInputError
from ..params import Limits
from .feasibility import BridgeLimits
from .model import BridgeParams, accelerations, projected_angles

__all__ = ["linearize_bridge_rest", "bridge_weights", "BridgeLQR", "BridgeAxisSMC", "planar_limits"]

_H = 1e-30


def linearize_bridge_rest(l: float, p: BridgeParams) -> tuple:
    """A (10, 10) and B (10, 3) of the spatial model at rest with rope length ``l`` in m (complex step)."""
    if isinstance(l, bool) or not isinstance(l, (int, float)) or not math.isfinite(l) or l <= 0.0:
        raise ControllerConfigError(f"operating-point rope length must be a positive finite length in m, got {l!r}")
    x0, u0 = np.array([0.0, 0.0, float(l), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(3)
    A, B = np.zeros((10, 10)), np.zeros((10, 3))
    A[0:5, 5:10] = np.eye(5)
    for j in range(10):
        x = x0 + 1j * _H * np.eye(10)[j]
        A[5:10, j] = np.array(accelerations(x[0:5], x[5:10], u0, p)).imag / _H
    for j in range(3):
        u = u0 + 1j * _H * np.eye(3)[j]
        B[5:10, j] = np.array(accelerations(x0[0:5], x0[5:10], u, p)).imag / _H
    return A, B


def bridge_weights(dev: Deviations, l: float) -> tuple:
    """(Q (10, 10), R (3, 3)) at rope length ``l`` from the planar crane's allowed deviations (module docstring)."""
    (ps, pl), (vs, vl), (cs, cl) = dev.position, dev.speed, dev.correction
    d = (ps, ps, pl, dev.sway / l, dev.sway / l, vs, vs, vl, dev.sway_speed / l, dev.sway_speed / l)
    return np.diag([1.0 / x ** 2 for x in d]), np.diag([1.0 / c ** 2 for c in (cs, cs, cl)])


class BridgeLQR:
    """u = u_d - K(l_d) [y - y_d; v - v_d] with K scheduled over the desired rope length (module docstring).

    ``rope_range`` (l min, l max) in m spans the gain grid, ``grid_step`` its spacing; ``velocity_limits`` and
    ``accel_limits`` are per drive (bridge, trolley, hoist) in m/s and m/s^2."""

    def __init__(self, params: BridgeParams, dt: float, rope_range=(1.0, 20.0), deviations: Deviations = Deviations(),
                 velocity_limits=(2.0, 2.0, 2.0), accel_limits=(3.0, 3.0, 5.0), grid_step: float = 0.5):
        if not isinstance(params, BridgeParams):
            raise ControllerConfigError("params must be a BridgeParams")
        if not (math.isfinite(dt) and 0.0 < dt <= 1.0):
            raise ControllerConfigError(f"control period must be in (0, 1] s, got {dt!r}")
        lo, hi = (float(c) for c in rope_range)
        if not (0.0 < lo < hi and math.isfinite(hi)) or not (math.isfinite(grid_step) and grid_step > 0.0):
            raise ControllerConfigError(f"rope range {rope_range!r} / grid step {grid_step!r} unusable")
        self.p, self.dt, self.dev = params, float(dt), deviations
        n = max(int(math.ceil((hi - lo) / grid_step)), 1)
        self._grid = (lo, (hi - lo) / n)
        self._table = [lqr_gain(*linearize_bridge_rest(lo + (hi - lo) * i / n, params),
                                *bridge_weights(deviations, lo + (hi - lo) * i / n)) for i in range(n + 1)]
        vlim, alim = tuple(velocity_limits), tuple(accel_limits)
        if len(vlim) != 3 or len(alim) != 3 or not all(math.isfinite(c) and c > 0.0 for c in vlim + alim):
            raise ControllerConfigError(f"velocity and acceleration limits must be three positive numbers each, "
                                        f"got {velocity_limits!r}, {accel_limits!r}")
        self._vlim, self._step = vlim, tuple(a * self.dt for a in alim)
        self._prev = None

    def gain(self, l: float) -> np.ndarray:
        """K (3, 10) at the grid point nearest to rope length ``l`` (clamped to the grid)."""
        lo, step = self._grid
        return self._table[min(max(int(round((l - lo) / step)), 0), len(self._table) - 1)]

    def reset(self, u_prev=(0.0, 0.0, 0.0)) -> None:
        """The rate limit starts from ``u_prev`` (m/s)."""
        self._prev = tuple(float(c) for c in u_prev)

    def command(self, y, v, y_d, v_d, u_d) -> tuple:
        """(u_x, u_y, u_l) in m/s from the state (y, v), the desired state (y_d, v_d) and the feedforward u_d."""
        if not (len(y) == len(y_d) == len(v) == len(v_d) == 5 and len(u_d) == 3):
            raise ControllerInputError("state and desired state must be 5-vectors, the feedforward a 3-vector")
        e = np.concatenate([np.subtract(y, y_d), np.subtract(v, v_d)])
        if not (np.all(np.isfinite(e)) and all(map(math.isfinite, u_d))):
            raise ControllerInputError("state, desired state and feedforward must be finite")
        u = np.asarray(u_d, dtype=float) - self.gain(float(y_d[2])) @ e
        out = []
        for i in range(3):
            c = min(max(float(u[i]), -self._vlim[i]), self._vlim[i])
            if self._prev is not None:
                c = min(max(c, self._prev[i] - self._step[i]), self._prev[i] + self._step[i])
            out.append(c)
        self._prev = tuple(out)
        return self._prev


def planar_limits(limits: BridgeLimits, axis: int) -> Limits:
    """The planar crane's limits of one horizontal axis (0: the bridge on the runway, 1: the trolley on the girder)
    and the hoist, from the bridge crane's."""
    sw, rate = limits.swing, limits.swing_rate
    return Limits(phi=(-sw, sw), dphi=(-rate, rate), l=tuple(limits.rope), dl=(-limits.speed[2], limits.speed[2]),
                  s=tuple(limits.runway if axis == 0 else limits.girder),
                  ds=(-limits.speed[axis], limits.speed[axis]), min_rope_force=limits.min_rope_force,
                  accel=(limits.accel[axis], limits.accel[2]))


class BridgeAxisSMC:
    """Sliding mode control per axis (Eq. 40-49 in each vertical plane; crane_sc.core.control.smc): the planar SMC
    of the bridge on (s_x, l, the rope's angle in the x-z plane) and of the trolley on (s_y, l, the angle in the
    y-z plane), both around the spatial servo-constraint solution's desired state; the hoist follows the bridge
    axis' law. ``smc`` keyword arguments go to both planar controllers (Table 3's tuning by default)."""

    def __init__(self, params: BridgeParams, dt: float, limits: BridgeLimits = BridgeLimits(), **smc):
        from ..control.smc import SlidingModeController
        self.dt = float(dt)
        self._smc = [SlidingModeController(params.planar(ax), planar_limits(limits, i), dt, **smc)
                     for i, ax in enumerate(("x", "y"))]

    def reset(self, u_prev=(0.0, 0.0, 0.0)) -> None:
        for i, c in enumerate(self._smc):
            c.reset((u_prev[i], u_prev[2]))

    def command(self, y, v, y_d, v_d, dv_d) -> tuple:
        """(u_x, u_y, u_l) from the state (y, v), the desired state (y_d, v_d) and the desired accelerations
        ``dv_d`` over the period (Eq. 49: crane_sc.core.feedforward.FeedforwardSample.dv). The rope angle's in the
        y-z plane is the difference of its rates at (y_d, v_d) and one backward-Euler step on."""
        th, dth = projected_angles(y, v)
        th_d, dth_d = projected_angles(y_d, v_d)
        v_next = [a + self.dt * b for a, b in zip(v_d, dv_d)]
        dth_n = projected_angles([a + self.dt * b for a, b in zip(y_d, v_next)], v_next)[1]
        u = [0.0, 0.0, 0.0]
        for i, c in enumerate(self._smc):
            acc = (dv_d[i], dv_d[2], (dth_n[i] - dth_d[i]) / self.dt)
            cmd = c.command((y[i], y[2], th[i]), (v[i], v[2], dth[i]), (y_d[i], y_d[2], th_d[i]),
                            (v_d[i], v_d[2], dth_d[i]), dv_d=acc)
            u[i] = cmd[0]
            if i == 0:
                u[2] = cmd[1]
        return tuple(u)
