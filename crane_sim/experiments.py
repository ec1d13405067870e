"""Open-loop experiments on the simulated crane: the paper's disturbance experiment (Fig. 4) and a runner.

Fig. 4 of the paper: from rest, the trolley is driven at u_s = -0.5 m/s for 3 s, then u = 0 for 3 s; the swing
amplitude is then about 5.2 deg, and the feedback is switched on. For the model of Eq. 7 the amplitude after the
two velocity steps is close to 2 |u_s| / sqrt(g l) |sin(omega T / 2)| with omega = sqrt(g / l), T = 3 s, so it
depends on the rope length: l = 3.26 m gives 5.2 deg (measured on CranePlant, 3 m/s^2 drive limit; l = 5 m
gives 7.0 deg, l = 11.84 m gives 5.2 deg again).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .plant import CranePlant, PlantError

__all__ = ["FIG4_SPEED", "FIG4_DRIVE_TIME", "FIG4_WAIT_TIME", "FIG4_SWING_DEG", "FIG4_ROPE_LENGTH",
           "FIG4_START", "disturbance_experiment_inputs", "OpenLoopRun", "run_open_loop"]

FIG4_SPEED = -0.5         #: trolley command during the disturbance, m/s
FIG4_DRIVE_TIME = 3.0     #: duration of the disturbance, s
FIG4_WAIT_TIME = 3.0      #: free swing before the feedback is switched on, s
FIG4_SWING_DEG = 5.2      #: swing amplitude the paper reports, deg
FIG4_ROPE_LENGTH = 3.26   #: rope length in m for which Eq. 7 gives the paper's 5.2 deg
#: initial state y = (s, l, phi) in m, m, rad (at rest) for the Fig. 4 experiment
FIG4_START = (10.0, FIG4_ROPE_LENGTH, 0.0)


def disturbance_experiment_inputs(t: float, t_start: float = 0.0, speed: float = FIG4_SPEED,
                                  duration: float = FIG4_DRIVE_TIME) -> tuple:
    """Open-loop command (u_s, u_l) in m/s of the Fig. 4 disturbance at time t (s).

    u_s = speed on [t_start, t_start + duration), else 0; u_l = 0. The feedback of the paper takes over at
    t_start + duration + FIG4_WAIT_TIME.
    """
    if not math.isfinite(t):
        raise ValueError(f"time must be finite, got {t!r}")
    # A small tolerance so that t_k = k * dt sampled in floating point switches on the intended period.
    on = t_start - 1e-9 <= t < t_start + duration - 1e-9
    return (speed if on else 0.0, 0.0)


@dataclass
class OpenLoopRun:
    """Samples of an open-loop run; row k is at t[k] (row 0: the reset state). SI units."""

    t: np.ndarray            #: (N,) s
    u: np.ndarray            #: (N, 2) command held over [t[k-1], t[k]) (row 0: zeros), m/s
    y: np.ndarray            #: (N, 3) true (s, l, phi)
    v: np.ndarray            #: (N, 3) true (s', l', phi')
    load: np.ndarray         #: (N, 2) true load position (x2, z2), m
    rope_force: np.ndarray   #: (N,) true rope force, N
    measured: np.ndarray     #: (N, 5) measured (s, l, s', l', F_S)
    measurements: list       #: the Measurement objects


def run_open_loop(plant: CranePlant, inputs: Callable[[float], tuple], t_end: float, y0, v0=(0.0, 0.0, 0.0),
                  t0: float = 0.0) -> OpenLoopRun:
    """Reset ``plant`` to (y0, v0) at t0 and hold ``inputs(t_k)`` over each period [t_k, t_k + dt) up to t_end.

    For a servo-constraint solution pass ``sol.zoh_input`` (it returns u_{k+1} at t_k, see solvers.base).
    """
    if not (math.isfinite(t_end) and t_end > t0):
        raise PlantError(f"t_end must be finite and > t0, got {t_end!r}")
    dt = plant.config.dt
    n = int(round((t_end - t0) / dt))
    meas = [plant.reset(y0, v0, t0)]
    rows = [(plant.true_state, (0.0, 0.0), plant.load_position(), plant.true_rope_force)]
    for k in range(n):
        meas.append(plant.step(inputs(t0 + k * dt)))
        rows.append((plant.true_state, plant.applied_command, plant.load_position(), plant.true_rope_force))
    return OpenLoopRun(
        t=np.array([r[0][0] for r in rows]), u=np.array([r[1] for r in rows]),
        y=np.array([r[0][1] for r in rows]), v=np.array([r[0][2] for r in rows]),
        load=np.array([r[2] for r in rows]), rope_force=np.array([r[3] for r in rows]),
        measured=np.array([(m.s, m.l, m.ds, m.dl, m.rope_force) for m in meas]), measurements=meas)
