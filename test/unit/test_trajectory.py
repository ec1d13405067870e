"""Timing law (Eq. 52) and load trajectories: stable evaluation and exact derivatives up to order 4."""
from fractions import Fraction

import numpy as np
import pytest

from crane_sc.core.timing import TIMING_PEAK, timing_law, timing_law_unit
from crane_sc.core.trajectory import (ReplanTrajectory, RestToRestPolyline, TrajectoryError, line,
                                      paper_trajectory, semicircle)


def _p_exact(r: Fraction) -> Fraction:
    return 126 * r**5 - 420 * r**6 + 540 * r**7 - 315 * r**8 + 70 * r**9


def test_timing_law_matches_exact_rational_evaluation_near_the_end():
    # The naive monomial sum cancels terms of ~500 near r = 1; the stable form must keep ~1e-15 accuracy.
    for r in (1e-3, 0.25, 0.5, 0.75, 0.999, 1 - 1e-6):
        exact = float(_p_exact(Fraction(r)))
        assert abs(timing_law_unit(r)[0] - exact) < 4e-16
        assert abs(timing_law_unit(r)[0] + timing_law_unit(1 - r)[0] - 1.0) < 4e-16


def test_timing_law_rest_to_rest_and_clamped():
    assert timing_law_unit(0.0) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert timing_law_unit(1.0) == (1.0, 0.0, 0.0, 0.0, 0.0)
    assert timing_law_unit(-3.0)[0] == 0.0 and timing_law_unit(7.0)[0] == 1.0
    r = np.linspace(0, 1, 20001)
    peaks = np.abs(np.array([timing_law_unit(x) for x in r])).max(axis=0)[1:]
    assert np.allclose(peaks, TIMING_PEAK, rtol=1e-6)
    with pytest.raises(ValueError):
        timing_law(1.0, 0.0)
    with pytest.raises(ValueError):
        timing_law(1.0, float("nan"))


def _fd_check(traj, times, h=1e-4, tol=2e-6):
    for t in times:
        fd = (traj.sample(t + h) - traj.sample(t - h)) / (2 * h)
        exact = traj.sample(t)[1:]
        scale = np.maximum(1.0, np.abs(exact))
        assert np.all(np.abs(fd[:4] - exact) / scale < tol), (t, fd[:4] - exact)


@pytest.mark.parametrize("name", ["paper1", "paper2", "paper3"])
def test_paper_trajectory_derivatives_against_finite_differences(name):
    traj = paper_trajectory(name)
    _fd_check(traj, np.linspace(0.3, traj.tf - 0.3, 9))


def test_paper_trajectories_geometry():
    t1 = paper_trajectory("paper1")
    assert np.allclose(t1.sample(0)[0], (15, 4)) and np.allclose(t1.sample(10)[0], (11, 7))
    assert np.allclose(t1.sample(20), [[11, 7]] + [[0, 0]] * 4)
    t3 = paper_trajectory("paper3")
    mid = t3.sample(t3.tf / 2)[0]
    assert np.allclose(mid, (9.65 + 0.95, 4.5 - 0.95))  # over the top: smaller z (z points down)
    assert np.allclose(t3.sample(t3.tf)[0], (9.65 + 1.9, 4.5))
    # the path keeps the radius everywhere
    for t in np.linspace(0, t3.tf, 13):
        assert abs(np.hypot(*(t3.sample(t)[0] - (10.6, 4.5))) - 0.95) < 1e-12


def test_polyline_is_rest_to_rest_and_smooth():
    traj = RestToRestPolyline([(10, 4), (12, 4), (12, 6)], durations=[5, 4])
    assert traj.tf == 9
    assert np.allclose(traj.sample(5.0)[1:], 0.0, atol=1e-12)  # at rest at the waypoint
    assert np.allclose(traj.sample(9.0)[0], (12, 6))
    _fd_check(traj, [1.0, 4.0, 6.0, 8.5])


def test_replan_is_c4_continuous_with_a_moving_reference():
    base = paper_trajectory("paper1")
    state = base.sample(4.0)
    replan = ReplanTrajectory(state, goal=(13.0, 5.0), tf=6.0)
    assert np.allclose(replan.sample(0.0), state, atol=1e-9)
    assert np.allclose(replan.sample(6.0)[0], (13.0, 5.0)) and np.allclose(replan.sample(6.0)[1:], 0.0)
    _fd_check(replan, [0.5, 3.0, 5.5])


@pytest.mark.parametrize("bad", [
    lambda: line((1, 2), (1, 2), 5.0),
    lambda: line((1, float("nan")), (3, 2), 5.0),
    lambda: line((1, 2, 3), (3, 2), 5.0),
    lambda: line((1, 2), (3, 2), -1.0),
    lambda: semicircle((1, 2), 0.0, 5.0),
    lambda: semicircle((1, 2), 1.0, 5.0, direction=2),
    lambda: paper_trajectory("paper9"),
    lambda: RestToRestPolyline([(1, 2)]),
    lambda: ReplanTrajectory(np.zeros((4, 2)), (1, 2), 3.0),
])
def test_bad_trajectory_definitions_are_refused(bad):
    with pytest.raises(TrajectoryError):
        bad()
