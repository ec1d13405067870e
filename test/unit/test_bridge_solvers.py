"""Issue 15: the bridge crane's servo-constraints in space (crane_sc.core.bridge) - the planar limit to round-off,
first-order convergence to the spatial flatness inverse on a diagonal move with hoisting, the model's consistency
(the projection's null space, the load following the feedforward in a forward simulation), bad input refused."""
import math

import numpy as np
import pytest

from crane_sc.core.bridge import (ArcPath3, BridgeParams, PathTrajectory3, Polyline3, bridge_flat_state, line3,
                                  make_bridge_solver)
from crane_sc.core.bridge.model import accelerations, load_position
from crane_sc.core.flatness import flat_state
from crane_sc.core.params import CraneParams
from crane_sc.core.solvers import SolverDivergedError, make_solver
from crane_sc.core.trajectory import TrajectoryError, paper_trajectory

PLANAR = CraneParams()
BRIDGE = BridgeParams.from_planar(PLANAR, tau_y=0.05)
#: the issue's case: a diagonal move with hoisting (3 m along the runway, 2 m along the girder, 1 m up) in 6 s
DIAGONAL = line3((10.0, 4.0, 5.0), (13.0, 6.0, 4.0), 6.0)


class InPlane:
    """A planar trajectory (x, z) laid into the bridge crane's x-z plane (``axis`` x) or y-z plane (``axis`` y)."""

    def __init__(self, traj, axis: str, other: float = 2.0):
        self.traj, self.tf, self.axis, self.other = traj, traj.tf, axis, other

    def sample(self, t):
        r2, out = self.traj.sample(t), np.zeros((5, 3))
        out[:, 0 if self.axis == "x" else 1], out[:, 2] = r2[:, 0], r2[:, 1]
        out[0, 1 if self.axis == "x" else 0] = self.other
        return out


@pytest.mark.parametrize("axis", ["x", "y"])
def test_the_spatial_flatness_inverse_is_the_planar_one_in_a_vertical_plane(axis):
    traj = paper_trajectory("paper1")
    planar = BRIDGE.planar(axis)
    i_s, i_phi = (0, 3) if axis == "x" else (1, 4)
    for t in np.linspace(0.0, traj.tf, 17):
        f2, f3 = flat_state(traj.sample(t), planar), bridge_flat_state(InPlane(traj, axis).sample(t), BRIDGE)
        np.testing.assert_allclose([f3.u[i_s], f3.u[2]], f2.u, atol=1e-12)
        np.testing.assert_allclose([f3.y[i_s], f3.y[2], f3.y[i_phi]], f2.y, atol=1e-12)
        np.testing.assert_allclose([f3.dv[i_s], f3.dv[2], f3.dv[i_phi]], f2.dv, atol=1e-12)
        assert f3.rope_force == pytest.approx(f2.rope_force, rel=1e-14)
        assert f3.y[3 if axis == "y" else 4] == 0.0 and f3.u[1 if axis == "x" else 0] == 0.0


@pytest.mark.parametrize("formulation", ["gc3", "rc3"])
@pytest.mark.parametrize("axis", ["x", "y"])
def test_the_spatial_solvers_give_the_planar_solution_in_a_vertical_plane(formulation, axis):
    """Paper trajectory 1 laid into either vertical plane: the planar solver's input, state and rope force to
    round-off, the other axis at rest (the linear implicit Euler scheme, dt = 10 ms)."""
    traj = paper_trajectory("paper1")
    s2 = make_solver(formulation, BRIDGE.planar(axis), 0.01).solve(traj)
    s3 = make_bridge_solver(formulation, BRIDGE, 0.01).solve(InPlane(traj, axis))
    i_s, i_o, i_phi, i_psi = (0, 1, 3, 4) if axis == "x" else (1, 0, 4, 3)
    np.testing.assert_allclose(s3.u[:, [i_s, 2]], s2.u, atol=1e-10)
    np.testing.assert_allclose(s3.y[:, [i_s, 2, i_phi]], s2.y, atol=1e-10)
    np.testing.assert_allclose(s3.rope_force, s2.rope_force, rtol=1e-10)
    assert np.all(s3.u[:, i_o] == 0.0) and np.max(np.abs(s3.y[:, i_psi])) < 1e-15


@pytest.mark.parametrize("formulation,e_10ms", [("gc3", 4.2e-3), ("rc3", 3.1e-3)])
def test_first_order_convergence_on_a_diagonal_move_with_hoisting(formulation, e_10ms):
    """e_max = max_t max_i |u_d,i - u_flat,i| (Eq. 53, 54 in space) halves with the step size."""
    e = []
    for dt in (0.02, 0.01, 0.005):
        sol = make_bridge_solver(formulation, BRIDGE, dt).solve(DIAGONAL, t_end=DIAGONAL.tf + 1.0)
        uf = np.array([bridge_flat_state(DIAGONAL.sample(t), BRIDGE).u for t in sol.t])
        e.append(float(np.max(np.abs(sol.u - uf))))
        assert np.all(sol.iterations <= 1) and np.all(sol.iterations[1:int(DIAGONAL.tf / dt)] == 1)
    assert e[1] < e_10ms and 1.9 < e[0] / e[1] < 2.1 and 1.9 < e[1] / e[2] < 2.1, e
    # both swing directions take part, and the feedforward ends at rest over the goal
    assert np.degrees(np.max(np.abs(sol.y[:, 3]))) > 4.0 and np.degrees(np.max(np.abs(sol.y[:, 4]))) > 2.5
    np.testing.assert_allclose(load_position(sol.y[-1]), DIAGONAL.goal, atol=1e-6)


def _simulate(sol, y0, v0, p, n_sub=10):
    """The generalized-coordinate model (Eq. 5 in space) integrated with RK4, each u_{k+1} held over its period."""
    y, v, h, out = np.array(y0), np.array(v0), sol.dt / n_sub, [load_position(y0)]
    for k in range(len(sol.t) - 1):
        u = sol.u[k + 1]

        def f(y, v):
            return v, np.array(accelerations(y, v, u, p))
        for _ in range(n_sub):
            k1 = f(y, v)
            k2 = f(y + h / 2 * k1[0], v + h / 2 * k1[1])
            k3 = f(y + h / 2 * k2[0], v + h / 2 * k2[1])
            k4 = f(y + h * k3[0], v + h * k3[1])
            y = y + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            v = v + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        out.append(load_position(y))
    return np.array(out), y, v


def test_the_rc3_feedforward_moves_the_modelled_crane_along_the_path_without_swing():
    """Independent of the flatness inverse: the model's own equations, integrated, follow the RC3 input (the
    solver and the model share no code but the rope geometry)."""
    sol = make_bridge_solver("rc3", BRIDGE, 0.01).solve(DIAGONAL, t_end=DIAGONAL.tf + 3.0)
    fs = bridge_flat_state(DIAGONAL.sample(0.0), BRIDGE)
    pos, y, v = _simulate(sol, fs.y, fs.v, BRIDGE)
    ref = np.array([DIAGONAL.sample(t)[0] for t in sol.t])
    err = np.linalg.norm(pos - ref, axis=1)
    assert err.max() < 0.5e-3 and err[-1] < 0.05e-3, (err.max(), err[-1])   # measured 0.13 mm, 0.007 mm
    assert np.degrees(max(abs(y[3]), abs(y[4]))) < 0.005 and max(map(abs, v)) < 1e-3


def test_the_projection_spans_the_null_space_of_the_output_jacobian():
    """C D = 0 (Eq. 22) for GC3's D at arbitrary states (C by complex step of h(y))."""
    rng = np.random.default_rng(4)
    for _ in range(20):
        s_x, s_y, l, px, py = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(1, 20), *rng.uniform(-1, 1, 2)
        y = np.array([s_x, s_y, l, px, py])
        C = np.array([np.array(load_position(y + 1j * 1e-30 * e)).imag / 1e-30 for e in np.eye(5)]).T
        sx, cx, sy, cy = math.sin(px), math.cos(px), math.sin(py), math.cos(py)
        D = np.array([[-l * cy, -l * sx * sy, l * sx, cx, 0.0], [0.0, -l, l * sy, 0.0, cy]]).T
        assert np.max(np.abs(C @ D)) < 1e-12 and np.linalg.matrix_rank(np.hstack([C.T, D])) == 5


def test_paths_in_space():
    arc = ArcPath3((10.0, 4.0, 5.0), (11.0, 4.0, 5.0), (0.0, 0.0, 1.0), math.pi)   # a horizontal half circle
    np.testing.assert_allclose(arc.pf, (12.0, 4.0, 5.0), atol=1e-12)
    np.testing.assert_allclose(arc.derivatives(arc.length / 2)[0], (11.0, 3.0, 5.0), atol=1e-12)
    up = ArcPath3((10.0, 4.0, 5.0), (11.0, 4.0, 5.0), (0.0, -1.0, 0.0), math.pi)     # vertical: over the top
    assert up.derivatives(up.length / 2)[0][2] == pytest.approx(4.0)
    d = arc.derivatives(0.7)
    assert np.linalg.norm(d[1]) == pytest.approx(1.0) and np.linalg.norm(d[2]) == pytest.approx(1.0)
    poly = Polyline3([(10, 4, 5), (12, 4, 5), (12, 6, 4)], speed=0.5)
    t_mid = poly.segments[0].tf
    np.testing.assert_allclose(poly.sample(t_mid)[1:], 0.0, atol=1e-12)   # at rest at the waypoint
    sol = make_bridge_solver("gc3", BRIDGE, 0.01).solve(poly)
    np.testing.assert_allclose(load_position(sol.y[-1]), (12, 6, 4), atol=1e-6)
    sol = make_bridge_solver("rc3", BRIDGE, 0.01).solve(PathTrajectory3(up, 8.0))
    assert abs(sol.y[-1][3]) < 1e-6 and sol.y[-1][2] == pytest.approx(5.0, abs=1e-6)
    for bad in (lambda: line3((1, 2, 3), (1, 2, 3), 5.0), lambda: line3((1, 2), (3, 4, 5), 5.0),
                lambda: ArcPath3((10, 4, 5), (11, 4, 5), (1, 0, 0), 1.0),          # start not in the arc's plane
                lambda: ArcPath3((10, 4, 5), (11, 4, 5), (0, 0, 1), 0.0), lambda: line3((0, 0, 3), (1, 1, 3), -1.0),
                lambda: Polyline3([(0, 0, 3)])):
        with pytest.raises(TrajectoryError):
            bad()


@pytest.mark.parametrize("formulation", ["gc3", "rc3"])
def test_bad_references_are_refused_and_the_solver_keeps_its_state(formulation):
    solver = make_bridge_solver(formulation, BRIDGE, 0.01)
    with pytest.raises(ValueError, match="slack"):
        solver.reset(0.0, np.array([[1, 2, 3], [0, 0, 0], [0, 0, 10.0], [0, 0, 0], [0, 0, 0]]))
    solver.reset(0.0, DIAGONAL.sample(0.0))
    before = solver.step(DIAGONAL.sample(0.01))
    for bad in (np.full((5, 3), np.nan), np.zeros((5, 2))):
        with pytest.raises(ValueError):
            solver.step(bad)
    jump = DIAGONAL.sample(0.02).copy()
    jump[0, 0] += 3.0   # the load 3 m away within one step
    with pytest.raises(SolverDivergedError):
        solver.step(jump)
    assert solver.t == pytest.approx(0.01) and solver.step(DIAGONAL.sample(0.02)).t == pytest.approx(0.02)
    assert before.iterations == 1
    with pytest.raises(ValueError):
        make_bridge_solver("gc5", BRIDGE, 0.01)



def test_a_goal_from_rest_and_a_new_goal_in_motion():
    """Goals in space (crane_sc.core.bridge.planning): from rest the straight line in its shortest feasible time
    (times the margin); from motion a replan C4-continuous with the reference it replaces, which the solver steps
    through without a jump in its input; the load's own position is a hold; a goal out of reach is refused."""
    from crane_sc.core.bridge import BridgeLimits, BridgeHold, check_bridge_trajectory, plan_bridge_goal
    from crane_sc.core.feasibility import InfeasibleTrajectoryError
    lim = BridgeLimits()
    rest = DIAGONAL.sample(0.0)
    plan = plan_bridge_goal(rest, (13.0, 6.0, 4.0), BRIDGE, lim, time_margin=1.2)
    assert check_bridge_trajectory(plan, BRIDGE, lim).ok and plan.tf > 1.0
    faster = plan_bridge_goal(rest, (13.0, 6.0, 4.0), BRIDGE, lim)
    assert plan.tf == pytest.approx(1.2 * faster.tf, abs=0.011) and not check_bridge_trajectory(
        line3((10.0, 4.0, 5.0), (13.0, 6.0, 4.0), faster.tf - 0.1), BRIDGE, lim).ok
    # a new goal 2 s into the diagonal move
    solver = make_bridge_solver("rc3", BRIDGE, 0.01)
    solver.reset(0.0, DIAGONAL.sample(0.0))
    steps = [solver.step(DIAGONAL.sample(0.01 * k)) for k in range(1, 201)]
    moving = DIAGONAL.sample(2.0)
    replan = plan_bridge_goal(moving, (11.0, 7.0, 6.0), BRIDGE, lim, time_margin=1.1)
    np.testing.assert_allclose(replan.sample(0.0), moving, atol=1e-9)   # C4: position to jerk's derivative
    assert check_bridge_trajectory(replan, BRIDGE, lim).ok
    steps += [solver.step(replan.sample(0.01 * k)) for k in range(1, int(round(replan.tf / 0.01)) + 1)]
    u = np.array([s.u for s in steps])
    jumps = np.abs(np.diff(u, axis=0)).max(axis=0)
    assert np.all(jumps < 0.03), jumps   # (m/s per 10 ms: within the drives' acceleration limits x dt)
    np.testing.assert_allclose(load_position(steps[-1].y), (11.0, 7.0, 6.0), atol=1e-6)
    hold = plan_bridge_goal(rest, rest[0], BRIDGE, lim)
    assert isinstance(hold, BridgeHold) and hold.tf == 0.0
    with pytest.raises(InfeasibleTrajectoryError):
        plan_bridge_goal(rest, (45.0, 6.0, 4.0), BRIDGE, lim)
    with pytest.raises(TrajectoryError):
        plan_bridge_goal(np.full((5, 3), np.nan), (12.0, 6.0, 4.0), BRIDGE, lim)
    with pytest.raises(TrajectoryError):
        plan_bridge_goal(rest, (12.0, 6.0), BRIDGE, lim)
