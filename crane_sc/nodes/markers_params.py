"""The crane_markers node's parameters without ROS: the spec table and the scene settings they give.

The node reads the same parameters file as the control nodes: the ``/**`` section's ``limits.*`` and
``hardware.*`` (the rail's travel limits and end stops) and topic names; ``rate_hz`` there is the control rate,
so the markers' own rate is ``publish_rate``.
"""
from __future__ import annotations

from .parameters import DIAGNOSTICS_SPEC, LIMIT_SPECS, ParamSpec, limits, read_only, topic_spec

__all__ = ["SPECS", "validate", "scene_settings"]

SPECS = (
    ParamSpec("publish_rate", 5.0, "MarkerArray rate in Hz (a viewer needs a few; the scene is built per "
              "publication, not per control period)", (0.1, 50.0), read_only=True),
    ParamSpec("size", 0.02, "load marker diameter as a fraction of the crane's extent (the larger of the rail "
              "span and the longest rope); the other shapes scale with it", (0.001, 0.2), read_only=True),
    ParamSpec("stale_after", 0.5, "s (node clock) after which an input is no longer drawn", (0.01, 60.0)),
    DIAGNOSTICS_SPEC, *read_only(LIMIT_SPECS),
    topic_spec("joint_states"), topic_spec("state_estimate"), topic_spec("true_state"), topic_spec("reference"),
    topic_spec("planned_path"), topic_spec("markers"), topic_spec("diagnostics"),
)


def validate(v: dict) -> None:
    limits(v)


def scene_settings(v: dict) -> tuple:
    """(Limits, end stops (s_min, s_max) in m, size fraction) of parameter values ``v``."""
    return limits(v), (v["hardware.s_min"], v["hardware.s_max"]), v["size"]
