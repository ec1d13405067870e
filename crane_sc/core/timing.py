"""Timing law of Eq. 52, evaluated in a numerically stable form.

sigma(t) = sigma_t * P(r), r = t / t_f, P(r) = 126 r^5 - 420 r^6 + 540 r^7 - 315 r^8 + 70 r^9.

P is four times continuously differentiable at rest (P', P'', P''', P'''' vanish at r = 0 and r = 1), which is
what the flatness reference and the servo-constraint solvers need. The monomial sum cancels terms of size ~500
near r = 1, so P is evaluated as r^5 * (Horner form) for r <= 1/2 and as 1 - P(1 - r) above (P is point
symmetric about r = 1/2); the derivatives use their factored forms with w = r (1 - r):

    P' = 630 w^4, P'' = 2520 w^3 w', P''' = 2520 (3 w^2 w'^2 - 2 w^3), P'''' = 15120 w w' (w'^2 - 3 w),

with w' = 1 - 2 r.

Why the stable form: docs/numerics.md (traps).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["timing_law", "timing_law_unit", "timing_law_many", "TIMING_PEAK"]

#: max over r of P^(k)(r), k = 1..4 (used for a-priori bounds on velocities and accelerations)
TIMING_PEAK = (630.0 / 256.0, 9.3719763, 78.75, 622.5327356)


def _p_low(r: float) -> float:
    return r ** 5 * (126.0 + r * (-420.0 + r * (540.0 + r * (-315.0 + r * 70.0))))


def timing_law_unit(r: float):
    """(P, P', P'', P''', P'''') at normalised time r; clamped to rest outside [0, 1]."""
    if r <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if r >= 1.0:
        return 1.0, 0.0, 0.0, 0.0, 0.0
    p = _p_low(r) if r <= 0.5 else 1.0 - _p_low(1.0 - r)
    w = r * (1.0 - r)
    dw = 1.0 - 2.0 * r
    w2 = w * w
    return (p, 630.0 * w2 * w2, 2520.0 * w2 * w * dw, 2520.0 * (3.0 * w2 * dw * dw - 2.0 * w2 * w),
            15120.0 * w * dw * (dw * dw - 3.0 * w))


def timing_law(t: float, tf: float, sigma_t: float = 1.0):
    """(sigma, sigma', sigma'', sigma''', sigma'''') of Eq. 52 at time t in s, for transition time tf in s.

    ``sigma_t`` is the total arc length in m; derivatives are in m/s^k.
    """
    if not (tf > 0.0 and math.isfinite(tf)):
        raise ValueError(f"transition time tf must be a positive finite number of seconds, got {tf!r}")
    p0, p1, p2, p3, p4 = timing_law_unit(t / tf)
    itf = 1.0 / tf
    return (sigma_t * p0, sigma_t * p1 * itf, sigma_t * p2 * itf * itf, sigma_t * p3 * itf ** 3,
            sigma_t * p4 * itf ** 4)


def timing_law_many(t, tf: float, sigma_t: float = 1.0) -> np.ndarray:
    """timing_law for an array of times: (5, N) rows sigma and its derivatives 1..4; the same stable forms (the
    feasibility check samples whole plans at once)."""
    if not (tf > 0.0 and math.isfinite(tf)):
        raise ValueError(f"transition time tf must be a positive finite number of seconds, got {tf!r}")
    r = np.clip(np.asarray(t, dtype=float) / tf, 0.0, 1.0)
    low = lambda x: x ** 5 * (126.0 + x * (-420.0 + x * (540.0 + x * (-315.0 + x * 70.0))))  # noqa: E731
    p = np.where(r <= 0.5, low(r), 1.0 - low(1.0 - r))
    w = r * (1.0 - r)
    dw = 1.0 - 2.0 * r
    w2 = w * w
    itf = 1.0 / tf
    return np.stack([sigma_t * p, sigma_t * itf * 630.0 * w2 * w2, sigma_t * itf ** 2 * 2520.0 * w2 * w * dw,
                     sigma_t * itf ** 3 * 2520.0 * (3.0 * w2 * dw * dw - 2.0 * w2 * w),
                     sigma_t * itf ** 4 * 15120.0 * w * dw * (dw * dw - 3.0 * w)])
