"""Input shaping, the industrial anti-sway standard (Singer & Seering 1990), pure numpy.

A shaper is a train of impulses (t_i, A_i), sum A_i = 1, convolved with a command: x_sh(t) = sum A_i x(t - t_i).
For an undamped oscillation of angular frequency omega the residual vibration after the last impulse, relative
to the unshaped command, is

    V(omega) = |sum_i A_i exp(j omega t_i)|          (zeta = 0; the damped form is in ``residual_vibration``)

- ZV  (zero vibration):            t = (0, T/2),    A = (1/2, 1/2):      V = |cos(pi omega / (2 omega_0))|
- ZVD (zero vibration, derivative): t = (0, T/2, T), A = (1/4, 1/2, 1/4): V = cos^2(pi omega / (2 omega_0)),

with T = 2 pi / omega_0 the design period. ZV cancels the design frequency exactly but leaves 31 % at a
frequency error of +/-20 %; ZVD leaves 9.5 % there, at the price of a delay of T instead of T/2. For a crane the
design period is the pendulum period T = 2 pi sqrt(l / g) (small swing, rope length l in m).

The convolution preserves the integral of the command (sum A_i = 1), so a velocity profile that moves an axis
by a distance still moves it by exactly that distance, and it never exceeds the peak of the unshaped command
(a convex combination). It lengthens the motion by the last impulse time.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["ShaperError", "Shaper", "pendulum_period", "zv_shaper", "zvd_shaper", "make_shaper",
           "residual_vibration", "shape_signal", "CausalShaper", "SHAPERS"]


class ShaperError(ValueError):
    """A shaper that cannot be built or applied (non-positive period, bad damping, bad samples)."""


class Shaper:
    """Impulse times ``times`` (s, ascending, first 0) and amplitudes ``amplitudes`` (sum 1)."""

    def __init__(self, times, amplitudes, name: str = "shaper"):
        t = np.asarray(times, dtype=float).reshape(-1)
        a = np.asarray(amplitudes, dtype=float).reshape(-1)
        if t.shape != a.shape or t.size == 0 or not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
            raise ShaperError("shaper times and amplitudes must be finite arrays of the same non-zero length")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0.0):
            raise ShaperError(f"impulse times must start at 0 s and increase, got {t!r}")
        if abs(a.sum() - 1.0) > 1e-12:
            raise ShaperError(f"impulse amplitudes must sum to 1, got {a.sum()!r}")
        self.times, self.amplitudes, self.name = t, a, name

    @property
    def duration(self) -> float:
        """Time by which the shaper lengthens a command (the last impulse time), s."""
        return float(self.times[-1])

    def __repr__(self) -> str:
        return f"Shaper({self.name}, times={self.times.tolist()}, amplitudes={self.amplitudes.tolist()})"


def pendulum_period(rope_length: float, g: float = 9.80665) -> float:
    """Small-swing period T = 2 pi sqrt(l / g) in s of a load on a rope of length ``rope_length`` m."""
    if not (math.isfinite(rope_length) and rope_length > 0.0 and math.isfinite(g) and g > 0.0):
        raise ShaperError(f"rope length and g must be positive, got l = {rope_length!r} m, g = {g!r} m/s^2")
    return 2.0 * math.pi * math.sqrt(rope_length / g)


def _damped(period: float, zeta: float):
    if not (math.isfinite(period) and period > 0.0):
        raise ShaperError(f"design period must be a positive time in s, got {period!r}")
    if not (math.isfinite(zeta) and 0.0 <= zeta < 1.0):
        raise ShaperError(f"damping ratio must be in [0, 1), got {zeta!r}")
    half = 0.5 * period / math.sqrt(1.0 - zeta * zeta)  # half of the damped period
    return half, math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))


def zv_shaper(period: float, zeta: float = 0.0) -> Shaper:
    """ZV shaper for an oscillation of (undamped) period ``period`` s and damping ratio ``zeta``."""
    half, k = _damped(period, zeta)
    return Shaper((0.0, half), (1.0 / (1.0 + k), k / (1.0 + k)), "ZV")


def zvd_shaper(period: float, zeta: float = 0.0) -> Shaper:
    """ZVD shaper: three impulses over one damped period; robust to frequency errors (module docstring)."""
    half, k = _damped(period, zeta)
    d = (1.0 + k) ** 2
    return Shaper((0.0, half, 2.0 * half), (1.0 / d, 2.0 * k / d, k * k / d), "ZVD")


SHAPERS = {"zv": zv_shaper, "zvd": zvd_shaper}


def make_shaper(kind: str, period: float, zeta: float = 0.0) -> Shaper:
    """'zv' or 'zvd' for the design period ``period`` s."""
    try:
        return SHAPERS[kind.lower()](period, zeta)
    except KeyError:
        raise ShaperError(f"unknown shaper {kind!r}; choose from {sorted(SHAPERS)}") from None


def residual_vibration(shaper: Shaper, omega, zeta: float = 0.0):
    """Residual vibration V (fraction of the unshaped one) of a mode omega (rad/s, scalar or array), damping zeta.

    V = exp(-zeta omega t_N) |sum A_i exp((zeta omega + j omega_d) t_i)|, omega_d = omega sqrt(1 - zeta^2).
    """
    w = np.asarray(omega, dtype=float)[..., None]
    wd = w * math.sqrt(1.0 - zeta * zeta)
    t, a = shaper.times, shaper.amplitudes
    env = np.exp(zeta * w * (t - t[-1]))
    return np.abs(np.sum(a * env * np.exp(1j * wd * t), axis=-1))


def shape_signal(t, x, shaper: Shaper) -> np.ndarray:
    """Shaped samples sum A_i x(t - t_i) of a signal sampled at times ``t`` (s); x = x(t[0]) before t[0] and
    linear interpolation between samples. ``x`` may be (N,) or (N, m)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.ndim != 1 or x.shape[0] != t.size or t.size < 2 or np.any(np.diff(t) <= 0.0):
        raise ShaperError("need increasing sample times t (N,) and samples x (N, ...)")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(x))):
        raise ShaperError("samples must be finite")
    cols = x.reshape(t.size, -1)
    out = np.zeros_like(cols)
    for ti, ai in zip(shaper.times, shaper.amplitudes):
        for j in range(cols.shape[1]):
            out[:, j] += ai * np.interp(t - ti, t, cols[:, j])
    return out.reshape(x.shape)


class CausalShaper:
    """The shaper applied on line to a command sampled every ``dt`` s (rest before the first sample).

    Each sample is scattered forward onto the impulse times t_i; a delay that is not a multiple of dt is split
    linearly between the two neighbouring samples, so the design frequency is not rounded to the control grid.
    Every sample's weights sum to 1, so the shaped command has exactly the sum (integral) of the unshaped one.
    """

    def __init__(self, shaper: Shaper, dt: float, width: int = 2):
        if not (math.isfinite(dt) and dt > 0.0):
            raise ShaperError(f"sample period dt must be positive, got {dt!r}")
        self.shaper, self.dt, self.width = shaper, float(dt), int(width)
        self.reset()

    def reset(self) -> None:
        self._future = [np.zeros(self.width)]  # _future[i]: shaped value i samples from now

    @property
    def pending(self) -> float:
        """Sum of |command| still to be released (0 once the shaped motion is over), command unit x samples."""
        return float(sum(np.abs(f).sum() for f in self._future))

    def push(self, x) -> np.ndarray:
        """Add the newest sample x (width,) and return the shaped value for the same instant."""
        x = np.asarray(x, dtype=float).reshape(self.width)
        if not np.all(np.isfinite(x)):
            raise ShaperError(f"command sample must be finite, got {x!r}")
        fut = self._future
        for ti, a in zip(self.shaper.times, self.shaper.amplitudes):
            d = ti / self.dt
            i = int(math.floor(d))
            f = d - i
            while len(fut) < i + 2:
                fut.append(np.zeros(self.width))
            fut[i] += (a * (1.0 - f)) * x
            fut[i + 1] += (a * f) * x
        out = fut.pop(0)
        if not fut:
            fut.append(np.zeros(self.width))
        return out
