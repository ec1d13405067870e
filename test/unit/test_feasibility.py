"""Feasibility report (Table 2 limits, F_S > 0) and the shortest feasible transition time."""
import math

import numpy as np
import pytest

from crane_sc.core.feasibility import (InfeasibleTrajectoryError, check_solution, check_trajectory,
                                       min_transition_time)
from crane_sc.core.params import CraneParams, Limits, ParameterError
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import line, paper_trajectory

P = CraneParams()
L = Limits()


@pytest.mark.parametrize("name", ["paper1", "paper2", "paper3"])
def test_paper_trajectories_are_feasible_with_the_shipped_rail_range(name):
    rep = check_trajectory(paper_trajectory(name), P, L)
    assert rep.ok, str(rep)
    # every limit but the rail holds with a wide margin
    assert max(map(abs, rep.peaks["phi"])) < 0.06
    assert max(map(abs, rep.peaks["dl"])) < 0.75 and max(map(abs, rep.peaks["ds"])) < 0.82


def test_table2_rail_range_flags_the_paper_trajectory_with_where_and_how_much():
    rep = check_trajectory(paper_trajectory("paper1"), P, L.with_(s=(0.0, 13.0)))
    assert not rep.ok
    (v,) = rep.violations
    assert v.quantity == "s" and v.value == pytest.approx(15.0) and v.excess == pytest.approx(2.0)
    assert v.t == pytest.approx(0.0)
    assert "s = 15 m" in str(rep) and "by 2 m" in str(rep)


def test_too_fast_trajectory_names_each_violated_limit():
    rep = check_trajectory(line((15, 4), (11, 7), 4.0), P, L)
    names = {v.quantity for v in rep.violations}
    assert names == {"phi", "dphi", "dds"}
    assert "s" not in names and "rope_force" not in names
    assert all(v.excess > 0 for v in rep.violations)


def test_slack_rope_is_infeasible():
    # lowering 6 m in 1.2 s asks for more than free fall: F_S <= 0
    rep = check_trajectory(line((10, 3.5), (10, 9.5), 1.2), P, L)
    assert "rope_force" in {v.quantity for v in rep.violations}


def test_check_solution_agrees_with_the_flat_check():
    traj = paper_trajectory("paper3")
    sol = make_solver("rc3", P, 0.01).solve(traj)
    a, b = check_solution(sol, L), check_trajectory(traj, P, L)
    assert a.ok and b.ok
    for k in ("s", "l", "phi", "rope_force"):
        assert np.allclose(a.peaks[k], b.peaks[k], atol=0.02 * max(1.0, abs(b.peaks[k][1])))


def test_min_transition_time_is_tight():
    make = lambda tf: line((15, 4), (11, 7), tf)  # noqa: E731
    tf, rep = min_transition_time(make, P, L, dt=0.01, resolution=0.02)
    assert rep.ok and check_trajectory(make(tf), P, L).ok
    assert not check_trajectory(make(tf - 0.05), P, L).ok
    assert 3.0 < tf < 10.0 and abs(tf / 0.01 - round(tf / 0.01)) < 1e-6


def test_goal_outside_the_workspace_has_no_feasible_time():
    with pytest.raises(InfeasibleTrajectoryError) as exc:
        min_transition_time(lambda tf: line((15, 4), (25, 4), tf), P, L, tf_max=100.0)
    assert any(v.quantity == "s" for v in exc.value.report.violations)


def test_load_above_the_trolley_is_refused():
    with pytest.raises(InfeasibleTrajectoryError, match="below the trolley"):
        check_trajectory(line((10, 4), (10, -1), 20.0), P, L)


@pytest.mark.parametrize("bad", [
    dict(tau_s=0.0), dict(tau_l=-0.01), dict(g=math.nan), dict(load_mass=math.inf)])
def test_bad_physical_parameters_are_refused(bad):
    with pytest.raises(ParameterError):
        CraneParams(**bad)


@pytest.mark.parametrize("bad", [
    dict(s=(5.0, 1.0)), dict(l=(-1.0, 4.0)), dict(ds=(0.5, 3.0)), dict(phi=(0.0, math.nan)),
    dict(accel=(0.0, 1.0)), dict(min_rope_force=-1.0)])
def test_bad_limits_are_refused(bad):
    with pytest.raises(ParameterError):
        Limits(**bad)
