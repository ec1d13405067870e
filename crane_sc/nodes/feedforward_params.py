"""The sc_feedforward node's parameters without ROS: the spec table and the solver they build.

``SPECS`` declares every parameter (crane_sc.nodes.sc_feedforward declares them with rclpy; crane_sc.embedded and
the tests read them without ROS); ``solver_from_params`` builds the node's servo-constraint solver.
"""
from __future__ import annotations

from ..core.solvers import make_solver
from .parameters import CRANE_SPECS, DIAGNOSTICS_SPEC, REALTIME_SPECS, ParamSpec, crane_params, dt_ns, topic_spec

__all__ = ["SPECS", "solver_from_params", "validate"]

SPECS = (
    ParamSpec("rate_hz", 100.0, "reference rate in Hz; dt = 1/rate_hz must equal the trajectory generator's "
              "(checked on every message)", (1.0, 1000.0), read_only=True),
    ParamSpec("formulation", "gc3", "servo-constraint formulation: gc3 or rc3 (index 3, real-time, Sect. 3); "
              "gc5 / rc5 (index 5) for experiments only", choices=("gc3", "rc3", "gc5", "rc5"), read_only=True),
    ParamSpec("newton_max", 1, "Newton iterations per step; 1 = linear implicit Euler (the paper's real-time "
              "scheme, Eq. 35)", (1, 100)),
    ParamSpec("tol", 1e-9, "Newton tolerance on ||F||_max (Eq. 35), unit of the residual rows", (1e-15, 1e-3)),
    ParamSpec("stamp_tolerance", 1e-6, "how far in s a reference stamp or time_from_start may lie off the dt grid",
              (0.0, 0.1), read_only=True),
    ParamSpec("reference_timeout", 0.05, "s without a reference before /diagnostics reports it stale",
              (0.001, 60.0)),
    DIAGNOSTICS_SPEC, *REALTIME_SPECS,
    *CRANE_SPECS,
    topic_spec("reference"), topic_spec("feedforward"), topic_spec("diagnostics"),
)

def validate(v: dict) -> None:
    crane_params(v)
    if not v["stamp_tolerance"] < 0.5 / v["rate_hz"]:
        raise ValueError(f"stamp_tolerance = {v['stamp_tolerance']:g} s must be below dt/2 = "
                         f"{0.5 / v['rate_hz']:g} s")


def solver_from_params(v: dict):
    """The servo-constraint solver (crane_sc.core.solvers) of parameter values ``v``, with step dt = 1/rate_hz."""
    return make_solver(v["formulation"], crane_params(v), dt_ns(v) * 1e-9, v["newton_max"], v["tol"])

