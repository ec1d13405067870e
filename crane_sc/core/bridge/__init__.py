"""The spatial (bridge) overhead crane: bridge, trolley and hoist with first-order velocity drives, a point-mass
load on a rigid rope swinging in two directions (issue 15; ROS-free, like the planar core it extends).

Conventions (crane_sc.core.bridge.model has the equations):

- axes: x along the runway (the bridge travels along it), y along the bridge girder (the trolley travels along it),
  z down; the trolley's rope point is at (s_x, s_y, 0);
- generalized coordinates y = [s_x, s_y, l, phi_x, phi_y] (BRIDGE_STATE_NAMES), v = y'; inputs
  u = [u_x, u_y, u_l], the drives' reference velocities (BRIDGE_INPUT_NAMES, joints ``bridge``, ``trolley``,
  ``hoist``);
- swing angles (Cardan): the rope's unit vector from the trolley to the load is
  n = (sin phi_x cos phi_y, sin phi_y, cos phi_x cos phi_y); phi_x tilts the rope in the x-z plane (the planar
  crane's phi when the crane moves along x), phi_y out of it;
- redundant coordinates y_r = [s_x, s_y, l, x2, y2, z2] with the rope constraint |r - s|^2 = l^2 and the rope force
  F_S = -2 m lambda l.

A motion in the x-z plane (s_y, phi_y at rest at 0) is the planar crane of crane_sc.core exactly, with tau_s = tau_x.
"""
from .feasibility import BridgeLimits, bridge_min_transition_time, check_bridge_trajectory
from .flatness import BridgeFlatState, bridge_flat_state
from .model import BRIDGE_INPUT_NAMES, BRIDGE_JOINT_NAMES, BRIDGE_STATE_NAMES, BridgeParams
from .planning import BridgeHold, plan_bridge_goal
from .solvers import BridgeGC3Solver, BridgeRC3Solver, BridgeStep, make_bridge_solver
from .trajectory import ArcPath3, LinePath3, PathTrajectory3, Polyline3, line3

__all__ = ["BRIDGE_STATE_NAMES", "BRIDGE_INPUT_NAMES", "BRIDGE_JOINT_NAMES", "BridgeParams", "BridgeFlatState",
           "bridge_flat_state", "BridgeGC3Solver", "BridgeRC3Solver", "BridgeStep", "make_bridge_solver",
           "LinePath3", "ArcPath3", "PathTrajectory3", "Polyline3", "line3", "BridgeLimits",
           "check_bridge_trajectory", "bridge_min_transition_time", "BridgeHold", "plan_bridge_goal"]
