"""LQR feedback around the servo-constraint feedforward (Sect. 5, Eq. 37-39).

Linearisation of Eq. 7 around the rest state at the end of the trajectory (s_f, l_f, phi = 0, v = 0, u = 0)
with the state x = [s, l, phi, s', l', phi'] and the input u = [u_s, u_l]:

    s''   = (u_s - s') / tau_s
    l''   = (u_l - l') / tau_l
    phi'' = (-g phi - s'') / l_f                       (cos phi ~ 1, the term 2 phi' l' is of second order)

    A = [[0, 0,       0,            1,         0, 0],      B = [[0,                 0        ],
         [0, 0,       0,            0,         1, 0],           [0,                 0        ],
         [0, 0,       0,            0,         0, 1],           [0,                 0        ],
         [0, 0,       0,           -1/tau_s,   0, 0],           [1/tau_s,           0        ],
         [0, 0,       0,            0,  -1/tau_l, 0],           [0,                 1/tau_l  ],
         [0, 0, -g/l_f,  1/(tau_s l_f),        0, 0]]           [-1/(tau_s l_f),    0        ]]

A and B depend on l_f, tau_s, tau_l and g only (not on s_f), so :meth:`LQRController.set_operating_point`
takes the final rope length alone (and :meth:`LQRController.use_gain_grid` precomputes K over a range of rope
lengths for a schedule). The gain K minimises Eq. 37 (``control.lqr``; Table 3: Q = 1000 I6, R = 100 I2) and
is used for the whole trajectory, as in the paper.

Weights from allowed deviations (``Deviations``, Bryson's rule): Q = diag(1 / d_i^2), R = diag(1 / c_j^2) with the
deviations d of [s, l, phi, s', l', phi'] and the feedback corrections c of [u_s, u_l] one accepts; the swing's as
the load's sideways offset and speed (phi = sway / l, phi' = sway_speed / l), so that one intent holds on every
rope length and, with velocity-controlled drives, for every load mass (m enters neither A nor B). Table 3's
weights leave the pendulum mode lightly damped on long ropes (``pendulum_damping``: 0.15 at 3 m to 0.04 at 12 m
on the lab crane, 0.02 at 20 m on the industrial one); the default deviations give 0.38-0.39 on both
(0.05 m of position give 0.64-0.67 but follow a drive mismatch less: 40 mm of path error instead of 14 mm on the
industrial crane with its drives 50 % slow).

Sign convention (ours; the paper's Eq. 38 writes u_LQR = K [y~; v~] with its own sign): with the errors of
Eq. 39, y~ = y - y_d and v~ = v - v_d,

    u = u_d + u_LQR,    u_LQR = -K [y~; v~],

i.e. K is python-control's gain for u = -K x. The sum is limited by :class:`CommandLimiter`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import CraneParams, Limits
from .saturation import CommandLimiter, ControllerConfigError, ControllerInputError, check_dt, check_vector

__all__ = ["LQRController", "Deviations", "linearize_rest", "lqr_gain", "pendulum_damping", "DEFAULT_Q",
           "DEFAULT_R"]

#: Table 3 state weight (SI units of x: m, m, rad, m/s, m/s, rad/s).
DEFAULT_Q = 1000.0 * np.eye(6)
#: Table 3 input weight (u in m/s).
DEFAULT_R = 100.0 * np.eye(2)


def linearize_rest(l_f: float, p: CraneParams) -> tuple:
    """A (6, 6) and B (6, 2) of Eq. 7 linearised at rest with rope length ``l_f`` in m (module docstring)."""
    if isinstance(l_f, bool) or not isinstance(l_f, (int, float)) or not math.isfinite(l_f) or l_f <= 0.0:
        raise ControllerConfigError(f"operating-point rope length l_f must be a positive finite length in m, "
                                    f"got {l_f!r}")
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    A[0, 3] = A[1, 4] = A[2, 5] = 1.0
    A[3, 3] = -1.0 / p.tau_s
    A[4, 4] = -1.0 / p.tau_l
    A[5, 2] = -p.g / l_f
    A[5, 3] = 1.0 / (p.tau_s * l_f)
    B[3, 0] = 1.0 / p.tau_s
    B[4, 1] = 1.0 / p.tau_l
    B[5, 0] = -1.0 / (p.tau_s * l_f)
    return A, B


@dataclass(frozen=True)
class Deviations:
    """Allowed deviations of Bryson's rule (module docstring), SI units."""

    position: tuple = (0.01, 0.01)     #: m, of s and l
    speed: tuple = (0.1, 0.1)          #: m/s, of s' and l'
    sway: float = 0.01                 #: m, the load beside the rope's rest line: phi = sway / l
    sway_speed: float = 0.02           #: m/s: phi' = sway_speed / l
    correction: tuple = (0.1, 0.1)     #: m/s, of the feedback's u_s, u_l

    def __post_init__(self) -> None:
        vals = (*self.position, *self.speed, self.sway, self.sway_speed, *self.correction)
        if len(vals) != 8 or not all(isinstance(x, (int, float)) and math.isfinite(x) and x > 0.0 for x in vals):
            raise ControllerConfigError(f"LQR deviations must be positive finite numbers, got {self!r}")

    def weights(self, l: float) -> tuple:
        """(Q, R) at rope length ``l`` in m."""
        d = (self.position[0], self.position[1], self.sway / l, self.speed[0], self.speed[1], self.sway_speed / l)
        return np.diag([1.0 / x ** 2 for x in d]), np.diag([1.0 / c ** 2 for c in self.correction])


def pendulum_damping(params: CraneParams, l: float, Q, R) -> float:
    """Damping ratio of the pendulum mode of the crane at rest on rope length ``l`` in m under u = -K x with the
    weights Q, R: the closed-loop eigenvalue pair nearest sqrt(g / l) in magnitude (1.0 if it is not oscillatory)."""
    A, B = linearize_rest(l, params)
    ev = np.linalg.eigvals(A - B @ lqr_gain(A, B, Q, R))
    osc = [e for e in ev if abs(e.imag) > 1e-9]
    if not osc:
        return 1.0
    e = min(osc, key=lambda z: abs(abs(z) - math.sqrt(params.g / l)))
    return float(-e.real / abs(e))


def _weight(M, n: int, name: str, definite: bool) -> np.ndarray:
    try:
        M = np.array(M, dtype=float, ndmin=2)
    except (TypeError, ValueError) as exc:
        raise ControllerConfigError(f"{name} must be a numeric ({n}, {n}) matrix") from exc
    if M.shape != (n, n):
        raise ControllerConfigError(f"{name} must have shape ({n}, {n}), got {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ControllerConfigError(f"{name} contains NaN or inf")
    if not np.allclose(M, M.T, rtol=1e-12, atol=1e-12 * max(1.0, float(np.max(np.abs(M))))):
        raise ControllerConfigError(f"{name} must be symmetric")
    eig_min = float(np.min(np.linalg.eigvalsh(M)))
    scale = max(1.0, float(np.max(np.abs(M))))
    if definite and not eig_min > 1e-12 * scale:
        raise ControllerConfigError(f"{name} must be positive definite (smallest eigenvalue {eig_min:.3g})")
    if not definite and eig_min < -1e-12 * scale:
        raise ControllerConfigError(f"{name} must be positive semidefinite (smallest eigenvalue {eig_min:.3g})")
    return M


#: gains already designed in this process, by the bytes of (A, B, Q, R): a gain schedule is one Riccati solve per
#: grid point (about 0.16 s for the node's grid), designed again whenever a law is validated or rebuilt (a
#: parameter change in the controller's callback, every graph a test builds); the design is deterministic
_GAINS: dict = {}
_GAINS_MAX = 2048


def lqr_gain(A, B, Q, R) -> np.ndarray:
    """Gain K (2, 6) of ``control.lqr`` for u = -K x, after checking Q (PSD) and R (PD); read-only (it may be
    shared: designs are remembered per process).

    Raises :class:`ControllerConfigError` if the weights are unusable, the Riccati equation has no
    stabilising solution, or A - B K is not Hurwitz.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n, m = B.shape
    Q = _weight(Q, n, "Q", definite=False)
    R = _weight(R, m, "R", definite=True)
    key = (A.shape, B.shape, A.tobytes(), B.tobytes(), Q.tobytes(), R.tobytes())
    K = _GAINS.get(key)
    if K is None:
        K = _design_gain(A, B, Q, R)
        K.flags.writeable = False
        if len(_GAINS) >= _GAINS_MAX:
            _GAINS.clear()
        _GAINS[key] = K
    return K


def _design_gain(A, B, Q, R) -> np.ndarray:
    # imported here: python-control pulls in matplotlib and scipy.signal (about 2 s), which every process that
    # only imports the core (the CLI's argument errors, the nodes without a LQR law) would otherwise pay
    import control
    try:
        K, _, E = control.lqr(A, B, Q, R)
    except (ValueError, TypeError, np.linalg.LinAlgError, ArithmeticError) as exc:
        raise ControllerConfigError(f"LQR design failed: {exc}") from exc
    K = np.asarray(K, dtype=float)
    if not np.all(np.isfinite(K)) or not np.all(np.real(E) < 0.0):
        raise ControllerConfigError("LQR design gave no stabilising gain (closed loop not Hurwitz)")
    return K


class LQRController:
    """u = u_d - K [y - y_d; v - v_d] (Eq. 38, 39), velocity- and rate-limited.

    Parameters
    ----------
    params : CraneParams
        tau_s, tau_l (s) and g (m/s^2) of the linearisation.
    limits : Limits
        Output limits (``ds``, ``dl`` in m/s, ``accel`` in m/s^2) and the default operating point
        (rope length ``limits.l`` midpoint, m) until :meth:`set_operating_point` is called.
    dt : float
        Control period in s (for the rate limit).
    Q, R : array_like, optional
        Weights of Eq. 37, (6, 6) positive semidefinite and (2, 2) positive definite; Table 3 by default.
    deviations : Deviations, optional
        Weights from allowed deviations instead of Q, R (Bryson's rule; they depend on the rope length).
    rate_limit : bool
        Limit the command change per period to ``limits.accel * dt``.
    l_f : float, optional
        Initial operating-point rope length in m.
    """

    def __init__(self, params: CraneParams, limits: Limits, dt: float, Q=None, R=None, rate_limit: bool = True,
                 l_f: float | None = None, deviations: Deviations | None = None):
        if not isinstance(params, CraneParams):
            raise ControllerConfigError("params must be a crane_sc.core.params.CraneParams")
        self.p = params
        self.dt = check_dt(dt)
        self.limiter = CommandLimiter(limits, self.dt, rate_limit=rate_limit)
        if deviations is not None and not isinstance(deviations, Deviations):
            raise ControllerConfigError("deviations must be a crane_sc.core.control.lqr.Deviations")
        if deviations is not None and (Q is not None or R is not None):
            raise ControllerConfigError("give either Q, R or deviations")
        self.deviations = deviations
        self.Q = _weight(DEFAULT_Q if Q is None else Q, 6, "Q", definite=False)
        self.R = _weight(DEFAULT_R if R is None else R, 2, "R", definite=True)
        self.K = np.zeros((2, 6))
        self._K = ((0.0,) * 6, (0.0,) * 6)
        self.l_f = None
        self._table = None
        self.set_operating_point(0.5 * (limits.l[0] + limits.l[1]) if l_f is None else l_f)

    def weights(self, l: float) -> tuple:
        """(Q, R) in force at rope length ``l`` in m."""
        return (self.Q, self.R) if self.deviations is None else self.deviations.weights(l)

    def damping(self, l: float) -> float:
        """The pendulum mode's closed-loop damping ratio at rope length ``l`` (pendulum_damping)."""
        return pendulum_damping(self.p, l, *self.weights(l))

    def _design(self, l_f: float) -> tuple:
        """(l_f, K, K as nested tuples of Python floats for the numpy-free product of ``command``)."""
        K = lqr_gain(*linearize_rest(l_f, self.p), *self.weights(l_f))
        return float(l_f), K, (tuple(float(c) for c in K[0]), tuple(float(c) for c in K[1]))

    def set_operating_point(self, l_f: float) -> np.ndarray:
        """Re-linearise at rest with rope length ``l_f`` (m) and recompute K; returns K (2, 6).

        On failure the previous gain stays in force and :class:`ControllerConfigError` is raised.
        """
        self.l_f, self.K, self._K = self._design(l_f)
        return self.K

    def use_gain_grid(self, l_lo: float, l_hi: float, step: float) -> None:
        """Precompute K on an even grid of rope lengths from l_lo to l_hi (m), spacing at most ``step`` (m).

        K depends on the rope length only, so :meth:`select` can then switch the operating point every period
        without a Riccati solve or an allocation. The gain in force does not change here.
        """
        if not (math.isfinite(step) and step > 0.0):
            raise ControllerConfigError(f"gain grid step must be a positive length in m, got {step!r}")
        n = max(int(math.ceil((l_hi - l_lo) / step)), 1)
        self._table = [self._design(l_lo + (l_hi - l_lo) * i / n) for i in range(n + 1)]   # (K read-only)
        self._grid = (l_lo, (l_hi - l_lo) / n)

    def select(self, l: float) -> None:
        """Use the gridded gain nearest to rope length ``l`` (m), clamped to the grid; ``K`` and ``l_f`` then
        are those of the grid point. Needs :meth:`use_gain_grid`."""
        if self._table is None:
            raise ControllerConfigError("select needs a gain grid (use_gain_grid)")
        if not math.isfinite(l):
            raise ControllerInputError(f"rope length for the gain schedule must be finite, got {l!r}")
        lo, step = self._grid
        i = int(round((l - lo) / step))
        self.l_f, self.K, self._K = self._table[min(max(i, 0), len(self._table) - 1)]

    @property
    def gain(self) -> tuple:
        """The gain K in force as 2 x 6 nested tuples of floats."""
        return self._K

    def reset(self, u_prev=(0.0, 0.0)) -> None:
        """Forget the previous command; the rate limit starts from ``u_prev`` (m/s)."""
        self.limiter.reset(u_prev)

    def command(self, y, v, y_d, v_d, u_d=(0.0, 0.0)) -> tuple:
        """Command (u_s, u_l) in m/s from the estimate (y, v), the desired state (y_d, v_d) and u_d (m/s).

        Raises :class:`ControllerInputError` (a ValueError) on malformed or non-finite inputs.
        """
        y = check_vector(y, 3, "y")
        v = check_vector(v, 3, "v")
        y_d = check_vector(y_d, 3, "y_d")
        v_d = check_vector(v_d, 3, "v_d")
        u_d = check_vector((0.0, 0.0) if u_d is None else u_d, 2, "u_d")
        e = (y[0] - y_d[0], y[1] - y_d[1], y[2] - y_d[2], v[0] - v_d[0], v[1] - v_d[1], v[2] - v_d[2])
        k0, k1 = self._K
        return self.limiter.apply(u_d[0] - sum(k * x for k, x in zip(k0, e)),
                                  u_d[1] - sum(k * x for k, x in zip(k1, e)))
