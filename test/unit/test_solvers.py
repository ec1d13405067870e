"""Servo-constraint solvers GC3, RC3, GC5, RC5 (Sect. 3-4): the numbers a correct solver gives
(README, reproduced results)."""
import numpy as np
import pytest

from crane_sc.analysis.accuracy import error_history
from crane_sc.core import model
from crane_sc.core.flatness import flat_state
from crane_sc.core.params import CraneParams
from crane_sc.core.solvers import FORMULATIONS, SolverDivergedError, SolverError, make_solver
from crane_sc.core.trajectory import paper_trajectory

P = CraneParams()
TRAJ1 = paper_trajectory("paper1")


@pytest.mark.parametrize("formulation", ["gc3", "rc3"])
def test_index3_accuracy_and_first_order_convergence(formulation):
    e = {dt: error_history(TRAJ1, formulation, P, dt)[1].max() for dt in (0.02, 0.01, 0.005)}
    # Fig. 2: e_max about 1.4e-3 m/s at 10 ms, halving with dt.
    assert 1.2e-3 < e[0.01] < 1.7e-3
    assert 1.85 < e[0.01] / e[0.005] < 2.15
    assert 1.85 < e[0.02] / e[0.01] < 2.15


@pytest.mark.parametrize("formulation", ["gc3", "rc3"])
def test_linear_implicit_and_newton_agree_to_three_digits(formulation):
    _, e1, s1 = error_history(TRAJ1, formulation, P, 0.01, newton_max=1)
    _, e10, s10 = error_history(TRAJ1, formulation, P, 0.01, newton_max=10)
    assert abs(e1.max() - e10.max()) / e10.max() < 5e-3
    assert np.abs(s1.u - s10.u).max() < 1e-3 * np.abs(s10.u).max()
    assert s1.iterations.max() == 1 and 1 <= s10.iterations.max() <= 10
    assert s10.residual.max() < 1e-9  # Eq. 35 reached


def test_index5_comparable_at_10ms_and_rounding_trouble_below():
    for f in ("gc5", "rc5"):
        e10 = error_history(TRAJ1, f, P, 0.01)[1].max()
        e2 = error_history(TRAJ1, f, P, 0.002)[1].max()
        assert e10 < 1e-2  # same order as index 3 at 10 ms
        assert e2 > 10 * e10  # amplified rounding below 10 ms (Fig. 2)


def test_gc5_refuses_hoisting_and_the_others_are_stable_on_trajectory_3():
    traj3 = paper_trajectory("paper3")
    for dt in (0.02, 0.01, 0.005):
        with pytest.raises(SolverDivergedError, match="hoisting"):
            make_solver("gc5", P, dt).solve(traj3)
    for f in ("gc3", "rc3", "rc5"):
        _, e, sol = error_history(traj3, f, P, 0.01)
        assert np.all(np.isfinite(sol.u)) and e.max() < 1e-2


@pytest.mark.parametrize("formulation", sorted(FORMULATIONS))
def test_analytic_jacobian_matches_finite_differences(formulation):
    s = make_solver(formulation, P, 0.01)
    traj = paper_trajectory("paper1" if formulation == "gc5" else "paper3")  # GC5 refuses hoisting
    s.reset(0.0, traj.sample(0.0))
    for k in range(1, 200):
        s.step(traj.sample(0.01 * k))
    s._xk = list(s._x)
    s._ref = traj.sample(2.0).tolist()
    rng = np.random.default_rng(1)
    x = np.array(s._x) + 1e-3 * rng.standard_normal(s.n)
    J = np.zeros((s.n, s.n))
    s._init_jacobian(J)
    s._jacobian(x.tolist(), J)
    Jfd = np.zeros_like(J)
    for j in range(s.n):
        h = 1e-7 * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        Jfd[:, j] = (np.array(s._residual(xp.tolist())) - np.array(s._residual(xm.tolist()))) / (2 * h)
    assert np.allclose(J, Jfd, rtol=1e-6, atol=1e-5 * np.abs(Jfd).max())


@pytest.mark.parametrize("formulation", ["gc3", "rc3"])
def test_zero_order_hold_alignment_tracks_trajectory_1_to_millimetres(formulation):
    sol = make_solver(formulation, P, 0.01).solve(TRAJ1, t_end=12.0)

    def f(x, u):
        return np.array([x[3], x[4], x[5], *model.accelerations(x[:3], x[3:], u, P)])

    def track(shift):
        # classical RK4 in 1 ms steps within each 10 ms hold (the input is constant there): its errors agree with
        # DOP853's (rtol 1e-8) to 1e-8 m, in a tenth of the time
        x = np.array([15.0, 4.0, 0.0, 0.0, 0.0, 0.0])
        err = 0.0
        for k in range(len(sol.t) - 1):
            u = sol.u[min(k + shift, len(sol.t) - 1)]
            h = (sol.t[k + 1] - sol.t[k]) / 10
            for _ in range(10):
                k1 = f(x, u)
                k2 = f(x + 0.5 * h * k1, u)
                k3 = f(x + 0.5 * h * k2, u)
                x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + f(x + h * k3, u))
            err = max(err, float(np.hypot(*(np.array(model.output(x[:3])) - TRAJ1.sample(sol.t[k + 1])[0]))))
        return err

    # u_{k+1} held over [t_k, t_k+1): GC3 about 1.5 mm, RC3 0.065 mm (below); one step late: about 12 mm.
    assert track(1) < (3e-3 if formulation == "gc3" else 0.2e-3)
    assert track(0) > 8e-3


def _held_error(formulation, params, traj=TRAJ1, dt=0.01, sub=10):
    """Largest load error of the exact model (RK4) under the solver's held inputs, in m."""
    sol = make_solver(formulation, params, dt).solve(traj, t_end=traj.tf + 1.0)
    x = np.array([*flat_state(traj.sample(0.0), params).y, *flat_state(traj.sample(0.0), params).v])
    err, h = 0.0, dt / sub
    for k in range(len(sol.t) - 1):
        u = sol.u[k + 1]

        def f(x):
            return np.array([x[3], x[4], x[5], *model.accelerations(x[:3], x[3:], u, params)])
        for _ in range(sub):
            k1 = f(x)
            k2 = f(x + 0.5 * h * k1)
            k3 = f(x + 0.5 * h * k2)
            x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + f(x + h * k3))
        err = max(err, float(np.hypot(*(np.array(model.output(x[:3])) - traj.sample(sol.t[k + 1])[0]))))
    return err


def test_where_the_held_inputs_errors_come_from():
    """GC3 integrates the swing with implicit Euler (the backward differences of phi' in its D^T r row): its input
    moves the discretised pendulum along the path, the real one to O(dt) whatever the drives (1.49 mm at tau_s 30
    ms, 1.54 mm at 3 ms). RC3 substitutes the load's path and integrates only the drives: its error shrinks with
    their time constants (0.065 -> 0.014 mm). docs/numerics.md."""
    slow, fast = CraneParams(), CraneParams(tau_s=0.003, tau_l=0.002)
    g_slow, g_fast = _held_error("gc3", slow), _held_error("gc3", fast)
    r_slow, r_fast = _held_error("rc3", slow), _held_error("rc3", fast)
    assert abs(g_fast / g_slow - 1.0) < 0.1 and 1.2e-3 < g_slow < 1.8e-3, (g_slow, g_fast)
    assert r_fast < 0.3 * r_slow and r_slow < 0.1e-3, (r_slow, r_fast)


def test_rope_force_of_rc3_and_gc3_agree_with_flatness():
    from crane_sc.core.flatness import flat_state
    for f in ("gc3", "rc3"):
        sol = make_solver(f, P, 0.005).solve(TRAJ1)
        ref = np.array([flat_state(TRAJ1.sample(t), P).rope_force for t in sol.t])
        assert np.abs(sol.rope_force - ref).max() < 0.1  # N, of ~126 N; first-order in dt
        assert sol.rope_force.min() > 0


def test_bad_inputs_are_refused_and_state_is_kept():
    s = make_solver("gc3", P, 0.01)
    with pytest.raises(SolverError):
        s.step(TRAJ1.sample(0.01))  # not reset
    s.reset(0.0, TRAJ1.sample(0.0))
    good = s.step(TRAJ1.sample(0.01))
    bad = TRAJ1.sample(0.02)
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        s.step(bad)
    with pytest.raises(ValueError):
        s.step(np.zeros((3, 2)))
    assert s.t == pytest.approx(good.t)  # a refused step changes nothing
    nxt = s.step(TRAJ1.sample(0.02))
    assert nxt.t == pytest.approx(0.02)
    for kwargs in (dict(dt=0.0), dict(dt=float("nan")), dict(dt=0.01, newton_max=0), dict(dt=0.01, tol=-1.0)):
        with pytest.raises(ValueError):
            make_solver("rc3", P, **kwargs)
    with pytest.raises(ValueError, match="unknown formulation"):
        make_solver("gc4", P, 0.01)


def test_a_jump_in_the_reference_is_reported_not_returned():
    s = make_solver("gc3", P, 0.01)
    s.reset(0.0, TRAJ1.sample(0.0))
    ref = TRAJ1.sample(0.01)
    ref[0, 0] += 3.0  # the load asked to teleport 3 m in 10 ms
    with pytest.raises(SolverDivergedError):
        s.step(ref)
    assert s.t == 0.0
