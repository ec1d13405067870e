"""The crane as a picture, without ROS: the shapes crane_markers publishes as a MarkerArray (RViz, Foxglove) and
``crane-sc scene`` draws from a bag.

Frame crane_sc.interfaces.VIEW_FRAME: x along the rail (the trolley position s), z up, origin at the rail's zero on
the rope's suspension height, so the load at (x2, z2 down) is at (x2, -z2) and the rope of length l at swing angle
phi hangs from (s, 0) to (s + l sin phi, -l cos phi) (Eq. 50). Sizes are fractions of the crane's extent (the
larger of the rail's span and the longest rope), so the same picture reads for a 13 kg lab crane and a 40 m
gantry.

What is drawn, by ``name`` (the marker namespace): rail (the travel limits limits.s) and end_stops (hardware.s),
trolley and rope (where the estimate puts them, else the measured joints with the rope straight down), load (the
estimate), load_true (the simulator's truth, when there is one), load_desired (z_d of the reference), planned_path
(the plan's load path), violations (the limits the measurement or the estimate break, as a text above the rail;
the trolley and the rope turn red then).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..core.model import output
from ..core.params import Limits

__all__ = ["Shape", "SceneInput", "NAMES", "scene", "violations"]

#: every shape's name (= marker namespace), in drawing order
NAMES = ("rail", "end_stops", "planned_path", "trolley", "rope", "load_desired", "load_true", "load", "violations")

_GREY, _RED = (0.55, 0.55, 0.6, 1.0), (0.9, 0.1, 0.1, 1.0)
_COLORS = {"rail": (0.3, 0.3, 0.35, 1.0), "end_stops": (0.15, 0.15, 0.15, 1.0), "planned_path": (0.2, 0.45, 0.9, 0.8),
           "trolley": (0.95, 0.7, 0.1, 1.0), "rope": (0.2, 0.2, 0.2, 1.0), "load_desired": (0.2, 0.45, 0.9, 0.9),
           "load_true": (0.1, 0.7, 0.3, 0.5), "load": (0.95, 0.45, 0.1, 1.0), "violations": _RED}


@dataclass(frozen=True)
class Shape:
    """One marker: ``kind`` line (``points`` joined), sphere or cube (at ``points[0]``) or text (above
    ``points[0]``); points (x, z) in the view frame, m; ``size`` the line width, diameter, edge or text height, m."""

    name: str
    kind: str
    points: tuple
    size: float
    color: tuple
    text: str = ""


@dataclass(frozen=True)
class SceneInput:
    """What the picture is made of; None: not known (not received, or stale)."""

    measured: tuple | None = None       #: (s, l) m and their rates (s', l') m/s of /joint_states: ((s, l), (ds, dl))
    estimate: tuple | None = None       #: y = (s, l, phi) of /crane/state_estimate, m, m, rad
    true: tuple | None = None           #: y of the simulator's truth
    desired: tuple | None = None        #: z_d = (x2, z2 down) of /crane/reference, m
    path: tuple | None = None           #: ((x, z up), ...) of /crane/planned_path, m


def violations(limits: Limits, inp: SceneInput) -> list:
    """The limits that the measured joints or the estimated swing break, one text each (empty: none)."""
    out = []
    if inp.measured is not None:
        (s, l), (ds, dl) = inp.measured
        for name, value, (lo, hi), unit in (("trolley s", s, limits.s, "m"), ("rope l", l, limits.l, "m"),
                                            ("trolley speed", ds, limits.ds, "m/s"),
                                            ("rope speed", dl, limits.dl, "m/s")):
            if not lo <= value <= hi:
                out.append(f"{name} {value:.3f} {unit} outside [{lo:g}, {hi:g}]")
    if inp.estimate is not None and not limits.phi[0] <= inp.estimate[2] <= limits.phi[1]:
        out.append(f"swing {inp.estimate[2]:.3f} rad outside [{limits.phi[0]:g}, {limits.phi[1]:g}]")
    return out


def _load(y) -> tuple:
    x2, z2 = output(y)
    return float(x2), -float(z2)


def scene(limits: Limits, end_stops: tuple, inp: SceneInput, size: float = 0.02) -> list:
    """The shapes of the crane (module docstring), in NAMES order; ``end_stops`` (s_min, s_max) of the rail in m,
    ``size`` the fraction of the crane's extent a load is drawn with."""
    extent = max(limits.s[1] - limits.s[0], end_stops[1] - end_stops[0], limits.l[1])
    d = size * extent
    broken = violations(limits, inp)
    shapes = [Shape("rail", "line", ((limits.s[0], 0.0), (limits.s[1], 0.0)), 0.25 * d, _COLORS["rail"]),
              *(Shape("end_stops", "cube", ((s, 0.0),), d, _COLORS["end_stops"]) for s in end_stops)]
    if inp.path:
        shapes.append(Shape("planned_path", "line", tuple(inp.path), 0.15 * d, _COLORS["planned_path"]))
    y = inp.estimate
    if y is None and inp.measured is not None:
        y = (inp.measured[0][0], inp.measured[0][1], 0.0)   # no swing known: the rope straight down, grey
    if y is not None:
        s = float(y[0])
        shapes.append(Shape("trolley", "cube", ((s, 0.0),), 1.5 * d, _RED if broken else _COLORS["trolley"]))
        rope = _RED if broken else (_COLORS["rope"] if inp.estimate is not None else _GREY)
        shapes.append(Shape("rope", "line", ((s, 0.0), _load(y)), 0.1 * d, rope))
    if inp.desired is not None:
        shapes.append(Shape("load_desired", "sphere", ((float(inp.desired[0]), -float(inp.desired[1])),), 0.6 * d,
                            _COLORS["load_desired"]))
    if inp.true is not None:
        shapes.append(Shape("load_true", "sphere", (_load(inp.true),), 1.2 * d, _COLORS["load_true"]))
    if inp.estimate is not None:
        shapes.append(Shape("load", "sphere", (_load(inp.estimate),), d, _COLORS["load"]))
    if broken:
        mid = 0.5 * (limits.s[0] + limits.s[1])
        shapes.append(Shape("violations", "text", ((mid, 2.0 * d),), d, _RED, "; ".join(broken)))
    return shapes

