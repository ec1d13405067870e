"""The records of the interfaces between the parts of one control period, each defined once (SI units).

A record is what one part hands the next, from the driver to the drives: the node adapters convert them to and
from messages (crane_sc.nodes.conversions), the runtimes, crane_sc.embedded and the offline loops pass them on.

- ``Measurement``: the driver's sample (crane_sim's plant makes them, the estimator and EmbeddedController take them);
- ``FeedforwardSample`` (crane_sc.core.feedforward): the servo-constraint feedforward of one period;
- ``Estimate``: the swing estimator's state estimate with its standard deviations;
- ``Command``: the feedback controller's velocity command and how it came about.
"""
from __future__ import annotations

from dataclasses import dataclass

from .feedforward import FeedforwardSample

__all__ = ["Measurement", "FeedforwardSample", "Estimate", "Command"]


@dataclass(frozen=True, slots=True)
class Measurement:
    """One sample of the crane's sensors (noisy, quantised where the driver's are): trolley position s and rope
    length l in m, their velocities ds, dl in m/s, the rope force in N (load cell), the swing sensor's rope angle in
    rad (None: the crane has none), at time t in s (the plant's; the caller's clock decides elsewhere)."""

    s: float
    l: float  # noqa: E741 - the paper's name of the rope length
    ds: float
    dl: float
    rope_force: float
    swing: float | None = None
    t: float = 0.0


@dataclass(frozen=True, slots=True)
class Estimate:
    """The state estimate at t_ns: y = (s, l, phi), v = y', the standard deviations (s, l, phi) in m, m, rad;
    ``predicted``: from a prediction through a late or lost measurement."""

    t_ns: int
    y: tuple
    v: tuple
    std: tuple
    predicted: bool = False


@dataclass(frozen=True, slots=True)
class Command:
    """A velocity command u = (u_s, u_l) in m/s; ``kind`` one of track, stop, coast, ramp, damp, probe (hold: the
    drives keep the last one); ``t_ns`` the estimate stamp it answers (None for a tick); ``saturated``: limited."""

    u: tuple
    kind: str
    t_ns: int | None
    saturated: bool
