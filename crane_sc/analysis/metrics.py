"""Performance metrics of a crane run, shared by the offline closed loop and the ROS graph's bringup.

All inputs are sampled arrays of one run (time in s, positions in m, angles in rad, commands in m/s).
"""
from __future__ import annotations

import math

import numpy as np

from ..core.params import Limits

__all__ = ["run_metrics", "settling_time", "format_metrics"]


def settling_time(t, err, phi, t_from: float, pos_tol: float = 0.01, swing_tol_deg: float = 0.5) -> float:
    """Time after ``t_from`` until the load error stays below pos_tol (m) and |phi| below swing_tol_deg.

    Returns 0 if already settled at t_from and NaN if the run ends unsettled.
    """
    t, err, phi = map(np.asarray, (t, err, phi))
    ok = (err < pos_tol) & (np.abs(np.degrees(phi)) < swing_tol_deg)
    after = t >= t_from - 1e-9
    if not np.any(after):
        return math.nan
    idx = np.nonzero(after)[0]
    bad = idx[~ok[idx]]
    if len(bad) == 0:
        return 0.0
    last_bad = bad[-1]
    if last_bad == idx[-1]:
        return math.nan
    return float(t[last_bad + 1] - t_from)


#: s at the end of a run over which final_mean_load_error_m averages (a few swing periods of turbulence)
FINAL_WINDOW_S = 5.0


def run_metrics(t, z_d, z, phi, u, y=None, tf: float | None = None, limits: Limits | None = None) -> dict:
    """Metrics of one run.

    Parameters
    ----------
    t : (N,) s;  z_d, z : (N, 2) desired and actual load position (x, z) in m (the bridge crane's: (N, 3));
    phi : (N,) true swing in rad (the bridge crane's: the rope's angle from the vertical);  u : (N, 2) applied
    command in m/s (the bridge crane's: (N, 3));  y : (N, 3) true (s, l, phi) for the planar limit checks;
    tf : end of the motion in s (default: end of the run).

    ``final_load_error_m`` is the error at the last sample; ``final_mean_load_error_m`` the distance of the load's
    mean position from the desired one over the last FINAL_WINDOW_S after the motion: under turbulence the load
    swings about where the controller holds it, and this is the offset of that point (a steady wind's lean).
    """
    t, z_d, z, phi, u = (np.asarray(a, dtype=float) for a in (t, z_d, z, phi, u))
    tf = float(t[-1]) if tf is None else float(tf)
    err = np.linalg.norm(z - z_d, axis=1)   # (np.hypot would take a third column for its output array)
    moving = t <= tf + 1e-9
    after = t >= tf - 1e-9
    out = {
        "max_load_error_m": float(err[moving].max()),
        "rms_load_error_m": float(np.sqrt(np.mean(err[moving] ** 2))),
        "final_load_error_m": float(err[-1]),
        "final_mean_load_error_m": _final_mean_error(t, z_d, z, tf),
        "peak_swing_deg": float(np.degrees(np.abs(phi)).max()),
        "residual_swing_deg": float(np.degrees(np.abs(phi[after])).max()) if np.any(after) else math.nan,
        "settling_time_s": settling_time(t, err, phi, tf),
        "peak_command_m_s": [float(np.abs(c).max()) for c in u.T],
        "command_total_variation_m_s": [float(np.abs(np.diff(c)).sum()) for c in u.T],
    }
    if limits is not None:
        viol = {}
        checks = [("u_s", u[:, 0], limits.ds), ("u_l", u[:, 1], limits.dl), ("phi", phi, limits.phi)]
        if y is not None:
            y = np.asarray(y, dtype=float)
            checks += [("s", y[:, 0], limits.s), ("l", y[:, 1], limits.l)]
        for name, vals, (lo, hi) in checks:
            n = int(np.count_nonzero((vals < lo - 1e-9) | (vals > hi + 1e-9)))
            if n:
                viol[name] = n
        out["limit_violations"] = viol
    return out


def _final_mean_error(t, z_d, z, tf: float) -> float:
    last = t >= max(tf, t[-1] - FINAL_WINDOW_S) - 1e-9
    return float(np.linalg.norm((z[last] - z_d[last]).mean(axis=0)))


def format_metrics(m: dict) -> str:
    """Human-readable multi-line summary of ``run_metrics``."""
    lines = [
        f"load error along the path: max {1e3 * m['max_load_error_m']:.2f} mm, "
        f"RMS {1e3 * m['rms_load_error_m']:.2f} mm; final {1e3 * m['final_load_error_m']:.2f} mm (mean over the "
        f"last {FINAL_WINDOW_S:g} s {1e3 * m['final_mean_load_error_m']:.2f} mm)",
        f"swing: peak {m['peak_swing_deg']:.2f} deg, residual after the motion {m['residual_swing_deg']:.3f} deg",
        "settling time after the motion (1 cm, 0.5 deg): " + ("not settled by the end of the run"
                                                              if math.isnan(m["settling_time_s"])
                                                              else f"{m['settling_time_s']:.2f} s"),
        f"peak command u_s {m['peak_command_m_s'][0]:.3f} m/s, u_l {m['peak_command_m_s'][1]:.3f} m/s; total "
        f"variation {m['command_total_variation_m_s'][0]:.3f}, {m['command_total_variation_m_s'][1]:.3f} m/s",
    ]
    if "limit_violations" in m:
        lines.append("limit violations: " + (", ".join(f"{k} x{v}" for k, v in m["limit_violations"].items())
                                             or "none"))
    return "\n".join(lines)
