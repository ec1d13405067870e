"""The trajectory_generator node's parameters without ROS: the spec table and the planning options they give.

``SPECS`` declares every parameter (crane_sc.nodes.trajectory_generator declares them with rclpy; crane_sc.embedded
and the tests read them without ROS); ``planning_options`` gives the reference_planner's options of a set of values.
"""
from __future__ import annotations

from .parameters import (CRANE_SPECS, DIAGNOSTICS_SPEC, LIMIT_SPECS, REALTIME_SPECS, ParamSpec, crane_params,
                         limits, topic_spec)
from .reference_planner import PlanningOptions, goal_range_reason

__all__ = ["SPECS", "planning_options", "validate"]

_PLAN = PlanningOptions()   # the defaults are the planner's own (one place for each)
SPECS = (
    ParamSpec("rate_hz", 100.0, "reference rate in Hz; dt = 1/rate_hz is the servo-constraint step (Sect. 4)",
              (1.0, 1000.0), read_only=True),
    ParamSpec("initial_load.x", 15.0, "load position x2 in m held at rest until the first goal", (-100.0, 100.0),
              read_only=True),
    ParamSpec("initial_load.z", 4.0, "load position z2 in m (down) held at rest until the first goal",
              (0.1, 100.0), read_only=True),
    ParamSpec("planning.mode", _PLAN.mode, "transition time: 'min_time' (shortest feasible tf times "
              "planning.time_margin) or 'mean_speed' (path length / planning.mean_speed)",
              choices=("min_time", "mean_speed")),
    ParamSpec("planning.mean_speed", _PLAN.mean_speed, "mean load speed in m/s in 'mean_speed' mode", (0.01, 5.0)),
    ParamSpec("planning.tf_min", _PLAN.tf_min, "shortest transition time of a plan in s", (0.05, 600.0)),
    ParamSpec("planning.tf_max", _PLAN.tf_max, "longest transition time of a plan in s", (0.1, 3600.0)),
    ParamSpec("planning.time_margin", _PLAN.time_margin,
              "factor (>= 1) on the minimum feasible transition time", (1.0, 10.0)),
    ParamSpec("planning.check_dt", _PLAN.check_dt, "sampling step of the min-time search in s (the chosen plan is "
              "checked again on the control grid dt)", (0.001, 1.0)),
    ParamSpec("planning.lead_time", 0.3, "a re-plan while moving starts this many s ahead (planning budget)",
              (0.0, 5.0)),
    ParamSpec("max_catch_up", 10, "periods a late tick publishes the samples of (the stream keeps its stamps "
              "contiguous); a longer stall leaves a gap that restarts the feedforward", (0, 1000)),
    ParamSpec("planning.start_tolerance", _PLAN.start_tolerance,
              "distance in m beyond which a paper trajectory gets an approach "
              "line from the current load position", (1e-6, 1.0)),
    ParamSpec("resync.max_speed", 0.02, "~/resync only when the estimated load speed and the peak speed of its "
              "swing are below this, m/s", (1e-4, 1.0)),
    ParamSpec("resync.estimate_timeout", 0.5, "~/resync needs a state estimate younger than this, s",
              (0.01, 60.0)),
    ParamSpec("resync.max_swing_std", 0.01, "~/resync only when the std of the estimated swing angle is below this, "
              "rad (an unknown swing is no rest)", (1e-6, 10.0)),
    ParamSpec("planning.goal_tolerance", 0.05, "m: a plan is reported finished when the estimated load is this "
              "close to its goal at the end, else failed", (1e-4, 10.0)),
    ParamSpec("planning.hold_time", 2.0, "s a goal or request waits while the feedback controller does not track "
              "(/crane/controller_state; an ~/enable whose state is on its way) before it is refused",
              (0.0, 60.0)),
    DIAGNOSTICS_SPEC, *REALTIME_SPECS,
    *CRANE_SPECS, *LIMIT_SPECS,
    topic_spec("reference"), topic_spec("planned_path"), topic_spec("goal"), topic_spec("trajectory_request"),
    topic_spec("plan_status"),
    topic_spec("state_estimate"), topic_spec("limits"), topic_spec("diagnostics"), topic_spec("controller_state"),
)

def planning_options(v: dict) -> PlanningOptions:
    """The planning options of parameter values ``v`` (ValueError with the reason)."""
    return PlanningOptions(mode=v["planning.mode"], mean_speed=v["planning.mean_speed"],
                           tf_min=v["planning.tf_min"], tf_max=v["planning.tf_max"],
                           time_margin=v["planning.time_margin"], check_dt=v["planning.check_dt"],
                           start_tolerance=v["planning.start_tolerance"])


def validate(v: dict) -> None:
    crane_params(v)
    lim = limits(v)
    planning_options(v)
    reason = goal_range_reason((v["initial_load.x"], v["initial_load.z"]), lim, margin=0.0)
    if reason:
        raise ValueError("initial_load: " + reason)
