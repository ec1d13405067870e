"""LQR feedback (Eq. 37-39): linearisation, gain against independent solutions, command, limits, errors."""
import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from crane_sc.core import model
from crane_sc.core.control import (CommandLimiter, ControllerConfigError, ControllerInputError, LQRController,
                                   linearize_rest, lqr_gain)
from crane_sc.core.params import CraneParams, Limits

P = CraneParams()
L = Limits()
DT = 0.01


def _f(x, u, p):
    a = model.accelerations(x[:3], x[3:], u, p)
    return np.array([x[3], x[4], x[5], a[0], a[1], a[2]])


@pytest.mark.parametrize("s_f, l_f", [(12.0, 5.5), (3.0, 10.0)])
def test_linearisation_matches_numerical_jacobian(s_f, l_f):
    x0 = np.array([s_f, l_f, 0.0, 0.0, 0.0, 0.0])
    u0 = np.zeros(2)
    h = 1e-6
    A_num = np.column_stack([(_f(x0 + h * e, u0, P) - _f(x0 - h * e, u0, P)) / (2 * h) for e in np.eye(6)])
    B_num = np.column_stack([(_f(x0, u0 + h * e, P) - _f(x0, u0 - h * e, P)) / (2 * h) for e in np.eye(2)])
    A, B = linearize_rest(l_f, P)
    # Central differences of a smooth function: truncation O(h^2 f''') and rounding O(eps |f| / h) ~ 1e-8
    # for entries up to 1/tau_s = 33; 1e-6 leaves margin but catches any wrong entry (all are >= 0.09).
    np.testing.assert_allclose(A, A_num, atol=1e-6)
    np.testing.assert_allclose(B, B_num, atol=1e-6)


def test_gain_matches_scipy_riccati():
    c = LQRController(P, L, DT, l_f=5.0)
    A, B = linearize_rest(5.0, P)
    Q, R = 1000.0 * np.eye(6), 100.0 * np.eye(2)
    S = solve_continuous_are(A, B, Q, R)
    K_ref = np.linalg.solve(R, B.T @ S)
    np.testing.assert_allclose(c.K, K_ref, rtol=1e-7, atol=1e-9)
    # Closed loop A - B K Hurwitz, with a margin: the slowest pole is the damped swing.
    assert np.max(np.linalg.eigvals(A - B @ c.K).real) < -0.1


def test_hoist_block_closed_form():
    # With diagonal Q = q I, R = r I the hoist (l, l') decouples: a double integrator with first-order lag,
    # A = [[0, 1], [0, a]], B = [0, b], a = -1/tau_l, b = 1/tau_l. Riccati by hand: p12 = sqrt(q r) / b,
    # p22 = r (a + sqrt(a^2 + b^2 (2 p12 + q) / r)) / b^2, K = b [p12, p22] / r.
    q, r = 1000.0, 100.0
    a, b = -1.0 / P.tau_l, 1.0 / P.tau_l
    p12 = math.sqrt(q * r) / b
    p22 = r * (a + math.sqrt(a * a + b * b * (2 * p12 + q) / r)) / (b * b)
    K = LQRController(P, L, DT, l_f=7.0).K
    assert K[1, 1] == pytest.approx(math.sqrt(q / r), rel=1e-9)
    assert K[1, 4] == pytest.approx(b * p22 / r, rel=1e-9)
    # No coupling between the hoist and the trolley/swing channels.
    np.testing.assert_allclose(K[1, [0, 2, 3, 5]], 0.0, atol=1e-9)
    np.testing.assert_allclose(K[0, [1, 4]], 0.0, atol=1e-9)


def test_scalar_first_order_actuator_closed_form():
    # x' = (u - x) / tau: 2 a p - b^2 p^2 / r + q = 0  ->  K = (a + sqrt(a^2 + b^2 q / r)) / b.
    tau, q, r = 0.03, 1000.0, 100.0
    a, b = -1.0 / tau, 1.0 / tau
    K = lqr_gain(np.array([[a]]), np.array([[b]]), [[q]], [[r]])
    assert K[0, 0] == pytest.approx((a + math.sqrt(a * a + b * b * q / r)) / b, rel=1e-9)


@pytest.mark.parametrize("l_f", [3.0, 5.0, 8.0, 12.0])
def test_closed_loop_stable_over_rope_range(l_f):
    c = LQRController(P, L, DT)
    K = c.set_operating_point(l_f)
    A, B = linearize_rest(l_f, P)
    assert c.l_f == l_f
    assert np.all(np.linalg.eigvals(A - B @ K).real < 0.0)


def test_operating_point_changes_gain_and_bad_value_keeps_old():
    c = LQRController(P, L, DT, l_f=4.0)
    K4 = c.K.copy()
    c.set_operating_point(10.0)
    np.testing.assert_allclose(c.K, LQRController(P, L, DT, l_f=10.0).K)
    assert not np.allclose(c.K, K4)  # the swing column depends on l_f
    K10 = c.K.copy()
    for bad in (0.0, -2.0, float("nan"), float("inf")):
        with pytest.raises(ControllerConfigError):
            c.set_operating_point(bad)
    np.testing.assert_array_equal(c.K, K10)
    assert c.l_f == 10.0


def test_command_is_feedforward_minus_gain_times_error():
    c = LQRController(P, L, DT, l_f=5.0, rate_limit=False)
    y, v = (10.02, 5.01, 0.01), (0.05, -0.02, 0.003)
    y_d, v_d, u_d = (10.0, 5.0, 0.0), (0.04, 0.0, 0.0), (0.04, 0.0)
    e = np.subtract(y + v, y_d + v_d)
    u = c.command(y, v, y_d, v_d, u_d)
    np.testing.assert_allclose(u, np.array(u_d) - c.K @ e, rtol=1e-12, atol=1e-15)
    assert all(isinstance(x, float) for x in u)
    # Signs: trolley ahead of / rope longer than the reference -> command pulls back.
    u0 = c.command((10.1, 5.0, 0.0), (0, 0, 0), (10.0, 5.0, 0.0), (0, 0, 0), (0.0, 0.0))
    assert u0[0] < 0.0
    u1 = c.command((10.0, 5.1, 0.0), (0, 0, 0), (10.0, 5.0, 0.0), (0, 0, 0), (0.0, 0.0))
    assert u1[1] < 0.0
    # On the reference the command is the feedforward exactly.
    assert c.command(y_d, v_d, y_d, v_d, u_d) == pytest.approx(u_d, abs=1e-15)


def test_velocity_and_rate_limits():
    c = LQRController(P, L, DT, l_f=5.0, rate_limit=False)
    u = c.command((20.0, 5.0, 0.0), (0, 0, 0), (0.0, 12.0, 0.0), (0, 0, 0), (0.0, 0.0))
    assert u == (L.ds[0], L.dl[1])
    assert c.limiter.saturated
    c = LQRController(P, L, DT, l_f=5.0)  # rate limit on: |du| <= accel * dt per period
    c.reset((0.0, 0.0))
    seq = [c.command((11.0, 5.0, 0.0), (0, 0, 0), (10.0, 5.0, 0.0), (0, 0, 0), (0.0, 0.0)) for _ in range(5)]
    steps = np.diff(np.vstack([(0.0, 0.0)] + seq), axis=0)
    assert np.max(np.abs(steps[:, 0])) == pytest.approx(L.accel[0] * DT, rel=1e-12)
    assert seq[-1][0] == pytest.approx(-5 * L.accel[0] * DT, rel=1e-12)


def test_limiter_recovers_from_out_of_range_previous():
    lim = CommandLimiter(L, DT)
    lim.reset((5.0, -5.0))  # previous command beyond the velocity range: the range wins
    assert lim.apply(5.0, -5.0) == (L.ds[1], L.dl[0])


def test_limiter_decay_advances_a_ramp_to_zero_by_its_duration():
    lim = CommandLimiter(L, DT)
    lim.reset((0.8, -0.5))
    lim.decay(0.1)   # 0.1 s at 3 m/s^2 (Limits.accel): 0.3 m/s off each magnitude, signs kept
    assert lim.previous == pytest.approx((0.8 - L.accel[0] * 0.1, -0.5 + L.accel[1] * 0.1), abs=1e-12)
    lim.decay(1.0)   # never past zero
    assert lim.previous == (0.0, 0.0) and lim.apply(0.0, 0.0) == (0.0, 0.0)
    for bad in (-1e-3, math.nan, math.inf):
        with pytest.raises(ControllerInputError):
            lim.decay(bad)


@pytest.mark.parametrize("bad", [
    dict(y=(1.0, float("nan"), 0.0)), dict(v=(0.0, 0.0, float("inf"))), dict(y_d=(1.0, 2.0)),
    dict(u_d=(0.0, float("nan"))), dict(v_d="abc"), dict(y=None)])
def test_non_finite_or_malformed_input_raises(bad):
    c = LQRController(P, L, DT, l_f=5.0)
    args = dict(y=(10.0, 5.0, 0.0), v=(0, 0, 0), y_d=(10.0, 5.0, 0.0), v_d=(0, 0, 0), u_d=(0.0, 0.0))
    args.update(bad)
    with pytest.raises(ControllerInputError) as exc:
        c.command(**args)
    assert isinstance(exc.value, ValueError)


@pytest.mark.parametrize("kw, reason", [
    (dict(Q=np.eye(5)), "shape"),
    (dict(Q=np.triu(np.ones((6, 6)))), "symmetric"),
    (dict(Q=-np.eye(6)), "semidefinite"),
    (dict(R=np.diag([1.0, 0.0])), "positive definite"),
    (dict(R=[[1.0, float("nan")], [float("nan"), 1.0]]), "NaN"),
    (dict(Q=np.zeros((6, 6))), "LQR design"),  # undamped swing, integrators unobservable: no stabilising ARE
])
def test_bad_weights_refused(kw, reason):
    with pytest.raises(ControllerConfigError, match=reason):
        LQRController(P, L, DT, l_f=5.0, **kw)


def test_bad_configuration_refused():
    for dt in (0.0, -0.01, float("nan"), 2.0):
        with pytest.raises(ControllerConfigError):
            LQRController(P, L, dt)
    with pytest.raises(ControllerConfigError):
        LQRController(P, "limits", DT)


LAB, INDUSTRIAL = CraneParams(), CraneParams(tau_s=0.2, tau_l=0.15, load_mass=5000.0, g=9.81)


def test_table3_weights_leave_the_swing_lightly_damped_on_long_ropes():
    """Issue 11: the closed-loop pendulum damping ratio with the paper's weights, measured 0.15 / 0.10 / 0.06 / 0.04
    on the lab crane at 3 / 5 / 8 / 12 m and 0.02 on a 20 m rope with the industrial drives."""
    from crane_sc.core.control import DEFAULT_Q, DEFAULT_R, pendulum_damping

    lab = [pendulum_damping(LAB, l, DEFAULT_Q, DEFAULT_R) for l in (3.0, 5.0, 8.0, 12.0)]
    assert lab == pytest.approx([0.155, 0.096, 0.061, 0.041], abs=0.005)
    assert pendulum_damping(INDUSTRIAL, 20.0, DEFAULT_Q, DEFAULT_R) < 0.03


@pytest.mark.parametrize("params, ropes", [(LAB, (3.0, 12.0)), (INDUSTRIAL, (2.0, 20.0))], ids=["lab", "industrial"])
def test_weights_from_allowed_deviations_damp_the_swing_on_every_rope(params, ropes):
    """Bryson's rule with the swing as the load's sideways offset (Deviations): one intent, damping ratio 0.38-0.39
    over 3-12 m (lab) and 2-20 m (industrial drives), at least 0.3 (the issue's floor); the mass enters nowhere."""
    from crane_sc.core.control import Deviations

    ctrl = LQRController(params, Limits(l=ropes), 0.01, deviations=Deviations())
    zetas = [ctrl.damping(l) for l in np.linspace(*ropes, 7)]
    assert min(zetas) > 0.35 and max(zetas) < 0.42, zetas
    heavy = LQRController(params.with_(load_mass=40_000.0), Limits(l=ropes), 0.01, deviations=Deviations())
    assert heavy.damping(ropes[1]) == pytest.approx(zetas[-1])
    with pytest.raises(ControllerConfigError):
        Deviations(sway=0.0)
    with pytest.raises(ControllerConfigError):
        LQRController(params, Limits(l=ropes), 0.01, Q=np.eye(6), deviations=Deviations())


def test_the_node_builds_either_tuning_and_reports_its_damping():
    """feedback_controller's lqr.weights: table3 (the paper, default) or deviations; /diagnostics carries the
    damping ratio over the rope range (damping_report)."""
    from crane_sc.nodes.feedback_params import SPECS, build_law, damping_report

    v = {s.name: s.default for s in SPECS}
    rows = dict(damping_report(build_law(v)))
    track = [float(z) for z in next(val for k, val in rows.items() if "tracking" in k).split(", ")]
    assert track[0] == pytest.approx(0.155, abs=0.01) and track[-1] == pytest.approx(0.041, abs=0.01)
    v["lqr.weights"] = "deviations"
    rows = dict(damping_report(build_law(v)))
    track = [float(z) for z in next(val for k, val in rows.items() if "tracking" in k).split(", ")]
    assert min(track) > 0.35, rows
    assert any("damping law" in k for k in rows), rows
