"""The records of the interfaces between the parts of one control period, each defined once (SI units).

A record is what one part hands the next, from the driver to the drives: the node adapters convert them to and
from messages (crane_sc.nodes.conversions), the runtimes, crane_sc.embedded and the offline loops pass them on.

- ``ReferenceSample``: the desired load motion of one period (trajectory generator -> feedforward);
- ``FeedforwardSample`` (crane_sc.core.feedforward): the servo-constraint feedforward of one period;
- ``Measurement``: the driver's whole sample (crane_sim's plant makes them, EmbeddedController takes them); on the
  wire it is two records, as a ros2_control driver publishes it: ``JointSample`` (/joint_states) and
  ``ForceSample`` (the load cell), which the estimator's runtime takes;
- ``Estimate``: the swing estimator's state estimate with its standard deviations;
- ``Command``: the feedback controller's velocity command and how it came about.

Every stamp is an integer in ns (``t_ns``): the nodes' clocks, the grids and the messages are in ns, and a float
second loses the ns of a long run.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .feedforward import FeedforwardSample

__all__ = ["ReferenceSample", "FeedforwardSample", "Measurement", "JointSample", "ForceSample", "Estimate",
           "Command"]


@dataclass(frozen=True, slots=True)
class ReferenceSample:
    """The desired load position z_d = (x, z) at t_ns and the periods after it: ``points[j, r]`` is the r-th time
    derivative of z_d at t_ns + j dt (m, m/s, m/s^2, ...; j = 0, 1, 2; r = 0..2 on the wire, the generator's
    samples also carry r = 3, 4 of the flat output). A read-only array: the record is immutable."""

    t_ns: int
    points: np.ndarray

    def __post_init__(self):
        points = np.asarray(self.points, dtype=float)
        if points.flags.writeable:
            points = points.view()
            points.flags.writeable = False
        object.__setattr__(self, "points", points)


@dataclass(frozen=True, slots=True)
class Measurement:
    """One sample of the crane's sensors (noisy, quantised where the driver's are): trolley position s and rope
    length l in m, their velocities ds, dl in m/s, the rope force in N (load cell), the swing sensor's rope angle in
    rad (None: the crane has none), stamped t_ns (the plant's time; the caller's clock decides elsewhere)."""

    s: float
    l: float  # noqa: E741 - the paper's name of the rope length
    ds: float
    dl: float
    rope_force: float
    swing: float | None = None
    t_ns: int = 0


@dataclass(frozen=True, slots=True)
class JointSample:
    """A /joint_states sample stamped t_ns: position (s, l) in m, velocity (ds, dl) in m/s or None (a driver that
    reports none), the swing sensor's rope angle in rad (None: none in the sample; may be non-finite - the
    estimator counts it and fuses the sample without it)."""

    t_ns: int
    position: tuple
    velocity: tuple | None
    swing: float | None = None


@dataclass(frozen=True, slots=True)
class ForceSample:
    """A load-cell sample stamped t_ns: the rope force F_S in N."""

    t_ns: int
    force: float


@dataclass(frozen=True, slots=True)
class Estimate:
    """The state estimate at t_ns: y = (s, l, phi), v = y', the standard deviations (s, l, phi) in m, m, rad
    (None: not known - the simulator's truth, an estimator that does not report them); ``predicted``: from a
    prediction through a late or lost measurement."""

    t_ns: int
    y: tuple
    v: tuple
    std: tuple | None = None
    predicted: bool = False


@dataclass(frozen=True, slots=True)
class Command:
    """A velocity command u = (u_s, u_l) in m/s; ``kind`` one of track, stop, coast, ramp, damp, probe (hold: the
    drives keep the last one); ``t_ns`` the estimate stamp it answers (None for a tick); ``saturated``: limited."""

    u: tuple
    kind: str
    t_ns: int | None
    saturated: bool
