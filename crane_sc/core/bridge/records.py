"""The bridge crane's records (frozen, stamped in integer nanoseconds like crane_sc.core.records)."""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["BridgeMeasurement"]


@dataclass(frozen=True, slots=True)
class BridgeMeasurement:
    """One sample of the bridge crane's sensors: bridge and trolley positions (s_x, s_y) and the rope length l in m,
    their velocities in m/s, the rope force in N, the swing sensors' angles (phi_x, phi_y) in rad (None: none)."""

    s: tuple          #: (s_x, s_y) in m
    l: float  # noqa: E741 - the paper's name of the rope length
    ds: tuple         #: (s_x', s_y') in m/s
    dl: float
    rope_force: float
    swing: tuple | None = None
    t_ns: int = 0
