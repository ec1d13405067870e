"""Goals for the bridge crane: the load from where its reference is - at rest or moving - to rest at a goal
(x, y, z), as fast as the limits allow (the spatial form of what the planar trajectory generator plans).

From rest the path is the straight line with the timing law (crane_sc.core.bridge.trajectory.line3); from motion
the degree-9 polynomial per axis of crane_sc.core.trajectory.ReplanTrajectory, C4-continuous with the reference it
replaces, so the feedforward stays smooth through the change. Either is timed by bridge_min_transition_time and
stretched by ``time_margin`` (room for the feedback within the limits); a goal where the load already rests is a
hold.
"""
from __future__ import annotations

import math

import numpy as np

from ..trajectory import ReplanTrajectory, TrajectoryError, point_array
from .feasibility import BridgeLimits, bridge_min_transition_time
from .model import BridgeParams
from .trajectory import line3

__all__ = ["BridgeHold", "plan_bridge_goal"]


class BridgeHold:
    """The load at rest at ``point`` (x, y, z) in m for all times (tf = 0)."""

    def __init__(self, point, name: str = "hold"):
        self.start = self.goal = tuple(map(float, point_array(point, "point", "x, y, z")))
        self.tf, self.name = 0.0, name
        self._sample = np.zeros((5, 3))
        self._sample[0] = self.start

    def sample(self, t: float) -> np.ndarray:
        return self._sample.copy()


def plan_bridge_goal(current, goal, params: BridgeParams, limits: BridgeLimits, dt: float = 0.01,
                     time_margin: float = 1.0, rest_tol: float = 1e-9):
    """The trajectory from the reference state ``current`` ((5, 3): r and its first four derivatives) to rest at
    ``goal`` (module docstring). TrajectoryError for bad input; InfeasibleTrajectoryError (with the report) when
    no transition time is feasible (a goal out of the crane's reach)."""
    cur = np.asarray(current, dtype=float)
    if cur.shape != (5, 3) or not np.all(np.isfinite(cur)):
        raise TrajectoryError(f"the current reference must be a finite (5, 3) array, got shape {cur.shape}")
    end = tuple(map(float, point_array(goal, "goal", "x, y, z")))
    if not (math.isfinite(time_margin) and time_margin >= 1.0):
        raise TrajectoryError(f"time_margin must be >= 1, got {time_margin!r}")
    at_rest = float(np.max(np.abs(cur[1:]))) <= rest_tol
    if at_rest and float(np.linalg.norm(cur[0] - end)) < 1e-9:
        return BridgeHold(end)
    if at_rest:
        def make(tf):
            return line3(cur[0], end, tf, name="goal")
    else:
        def make(tf):
            return ReplanTrajectory(cur, end, tf, name="replan")
    tf, _ = bridge_min_transition_time(make, params, limits, dt)
    return make(round(math.ceil(tf * time_margin / dt - 1e-9) * dt, 9))
