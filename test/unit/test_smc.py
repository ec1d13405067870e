"""Sliding mode control (Eq. 40-49) and the swing-damping experiment of Fig. 4 (SMC vs LQR vs free swing)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crane_sc.core import model
from crane_sc.core.control import (ControllerConfigError, ControllerInputError, ControllerSingularError,
                                   LQRController, SlidingModeController)
from crane_sc.core.params import CraneParams, Limits
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory

P = CraneParams()
L = Limits()
WIDE = Limits(ds=(-100.0, 100.0), dl=(-100.0, 100.0))  # no clipping: tests of the law itself
DT = 0.01
# A tuning with every off-diagonal entry used (surface stable on the rope range, checked by the constructor).
FULL = dict(theta_a=[[1.0, 0.2], [0.1, 1.2]], lambda_a=[[0.5, 0.1], [0.05, 0.6]], theta_u=(1.5, 0.3),
            lambda_u=(-5.0, 0.4), kappa=(1.0, 2.0), phi=[[1.0, 0.2], [0.2, 0.5]])


def _rhs(t, x, u):
    a = model.accelerations(x[:3], x[3:], u, P)
    return [x[3], x[4], x[5], a[0], a[1], a[2]]


def _hold(x, u, T):
    """Integrate Eq. 7 over T seconds with the input u held constant (zero-order hold)."""
    return solve_ivp(_rhs, (0.0, T), x, args=(tuple(u),), rtol=1e-10, atol=1e-12).y[:, -1]


def _random_case(rng):
    y = np.array([rng.uniform(2, 18), rng.uniform(3, 12), rng.uniform(-0.2, 0.2)])
    v = rng.normal(0, [0.5, 0.3, 0.1])
    y_d = y + rng.normal(0, [0.5, 0.3, 0.05])
    v_d = v + rng.normal(0, [0.5, 0.3, 0.1])
    dv_d = rng.normal(0, [0.5, 0.5, 0.2])
    return y, v, y_d, v_d, dv_d


def _surface(c, y, v, y_d, v_d):
    e_y, e_v = np.subtract(y, y_d), np.subtract(v, v_d)
    return c.theta_a @ e_v[:2] + c.lambda_a @ e_y[:2] + c.theta_u * e_v[2] + c.lambda_u * e_y[2]


@pytest.mark.parametrize("tuning", [{}, FULL], ids=["table3", "full"])
def test_law_matches_paper_eq_43_to_48(tuning):
    # Independent evaluation of Eq. 42-48 with numpy (transposes read as inverses, M_au = 0 not assumed).
    c = SlidingModeController(P, WIDE, DT, rate_limit=False, zoh=False, **tuning)
    rng = np.random.default_rng(1)
    inv = np.linalg.inv
    for _ in range(50):
        y, v, y_d, v_d, dv_d = _random_case(rng)
        M, f = model.mass_matrix(y, P), model.forces(y, v, P)
        Maa, Mau, Mua, Muu = M[:2, :2], M[:2, 2:], M[2:, :2], M[2:, 2:]
        fa, fu = f[:2], f[2:]
        Maa_p, fa_p = Maa - Mau @ inv(Muu) @ Mua, fa - Mau @ inv(Muu) @ fu
        Muu_p, fu_p = Muu - Mua @ inv(Maa) @ Mau, fu - Mua @ inv(Maa) @ fa
        Tu = c.theta_u.reshape(2, 1)
        Ms = c.theta_a @ inv(Maa_p) - Tu @ inv(Muu_p) @ Mua @ inv(Maa_p)
        fs = c.theta_a @ inv(Maa_p) @ fa_p + Tu @ inv(Muu_p) @ fu_p
        e_v = np.subtract(v, v_d)
        dsp = -c.theta_a @ dv_d[:2] - c.theta_u * dv_d[2] + c.lambda_a @ e_v[:2] + c.lambda_u * e_v[2]
        s = _surface(c, y, v, y_d, v_d)
        u_ref = -inv(Ms) @ (fs + dsp + c.kappa * np.clip(inv(c.phi) @ s, -1.0, 1.0))
        u = c.command(y, v, y_d, v_d, dv_d=dv_d)
        np.testing.assert_allclose(u, u_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(c.last_surface, s, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("tuning", [{}, FULL], ids=["table3", "full"])
def test_model_driven_surface_obeys_reaching_law(tuning):
    # Apply the command to the model (Eq. 7), differentiate s along the model's motion, compare with
    # -kappa sat(Phi^-1 s): exact for the continuous law (zoh=False), up to rounding.
    c = SlidingModeController(P, WIDE, DT, rate_limit=False, zoh=False, **tuning)
    rng = np.random.default_rng(2)
    inside = outside = 0
    for _ in range(100):
        y, v, y_d, v_d, dv_d = _random_case(rng)
        u = c.command(y, v, y_d, v_d, dv_d=dv_d)
        dv = np.array(model.accelerations(y, v, u, P))
        de_v, e_v = dv - dv_d, np.subtract(v, v_d)
        ds = c.theta_a @ de_v[:2] + c.lambda_a @ e_v[:2] + c.theta_u * de_v[2] + c.lambda_u * e_v[2]
        r = np.linalg.inv(c.phi) @ _surface(c, y, v, y_d, v_d)
        inside += int(np.all(np.abs(r) < 1.0))
        outside += int(np.any(np.abs(r) > 1.0))
        np.testing.assert_allclose(ds, -c.kappa * np.clip(r, -1.0, 1.0), rtol=1e-8, atol=1e-9)
    assert inside > 5 and outside > 5  # both regimes of sat() were exercised


def test_sampled_surface_follows_reaching_law():
    # Held over 10 ms with the ZOH drive inverse (default): from s0 = (2.0, 1.5) m/s outside the boundary
    # layer, s_i(t) = s0_i - kappa t until |s_i| = Phi = 1, then exp(-(t - t_reach)) (kappa = 1, Phi = 1).
    c = SlidingModeController(P, L, DT, rate_limit=False)
    y_d, v_d = (10.0, 6.0, 0.0), (0.0, 0.0, 0.0)
    x = np.array([10.0, 6.0, 0.0, 2.0, 1.5, 0.0])
    c.reset((2.0, 1.5))
    n, err = 400, 0.0
    for k in range(n):
        t = k * DT
        u = c.command(x[:3], x[3:], y_d, v_d)
        for s0, s in zip((2.0, 1.5), c.last_surface):
            t_r = s0 - 1.0
            expect = s0 - t if t < t_r else math.exp(-(t - t_r))
            err = max(err, abs(s - expect))
        x = _hold(x, u, DT)
    # Sampling the law every 10 ms against drives of 20-30 ms: measured 8.1e-3 m/s (the kink at the layer
    # edge is rounded by the hold); bound 0.02 m/s, 1 % of s0 - a wrong gain or sign gives errors of O(1).
    assert err < 0.02, err


def _fig4(l0, controller, t_fb=20.0):
    """Fig. 4: rest at s = 10 m; u_s = -0.5 m/s for 3 s; free 3 s; then feedback to rest where it starts."""
    x = np.array([10.0, l0, 0.0, 0.0, 0.0, 0.0])
    x = _hold(x, (-0.5, 0.0), 3.0)
    free = solve_ivp(_rhs, (0.0, 3.0), x, args=((0.0, 0.0),), rtol=1e-10, atol=1e-12, dense_output=True)
    amp0 = float(np.max(np.abs(free.sol(np.linspace(0.0, 3.0, 601))[2])))
    x = free.y[:, -1]
    y_d, v_d = (float(x[0]), float(x[1]), 0.0), (0.0, 0.0, 0.0)  # rest where feedback starts
    n = int(round(t_fb / DT))
    phi, u_max, s_hist = np.empty(n + 1), np.zeros(2), []
    phi[0] = x[2]
    if controller is not None:
        controller.reset((0.0, 0.0))
    for k in range(n):
        u = (0.0, 0.0) if controller is None else controller.command(x[:3], x[3:], y_d, v_d, (0.0, 0.0))
        assert all(math.isfinite(c) for c in u)
        u_max = np.maximum(u_max, np.abs(u))
        s_hist.append(getattr(controller, "last_surface", (0.0, 0.0)))
        x = _hold(x, u, DT)
        phi[k + 1] = x[2]
    return amp0, phi, u_max, x, y_d, np.array(s_hist)


def _settling(phi, threshold_deg):
    """Time (s) after switch-on from which |phi| stays below the threshold."""
    above = np.nonzero(np.abs(phi) >= math.radians(threshold_deg))[0]
    return (above[-1] + 1) * DT if len(above) else 0.0


def test_fig4_swing_damping_smc_faster_than_lqr():
    l0 = 3.25  # m: gives the paper's swing of about 5.2 deg after the 3 s push (5 m would give 7.1 deg)
    res = {name: _fig4(l0, c) for name, c in (
        ("free", None),
        ("lqr", LQRController(P, L, DT, l_f=l0)),
        ("smc", SlidingModeController(P, L, DT)))}
    amp0 = res["free"][0]
    t05 = {k: _settling(r[1], 0.5) for k, r in res.items()}
    t01 = {k: _settling(r[1], 0.1) for k, r in res.items()}
    print(f"\nFig. 4: swing {math.degrees(amp0):.2f} deg; |phi| < 0.5 deg after {t05}; < 0.1 deg after {t01} s; "
          f"max |u_s| lqr {res['lqr'][2][0]:.3f}, smc {res['smc'][2][0]:.3f} m/s")
    assert 4.9 < math.degrees(amp0) < 5.5
    # The model has no damping: the free swing keeps its amplitude (measured 5.18 deg after 20 s).
    assert np.max(np.abs(res["free"][1][-500:])) > 0.97 * amp0
    # Measured (Table 3 tuning, truth feedback, 10 ms ZOH, rate limit 3 m/s^2): LQR 8.8 s, SMC 2.2 s to
    # 0.5 deg; LQR 16.2 s, SMC 6.0 s to 0.1 deg. Bounds with ~30 % margin; the ordering is the paper's claim.
    assert 6.0 < t05["lqr"] < 12.0
    assert 1.0 < t05["smc"] < 3.0
    assert t05["smc"] < 0.4 * t05["lqr"]
    assert t01["smc"] < 8.0 and t01["smc"] < t01["lqr"]
    for name in ("lqr", "smc"):
        amp, phi, u_max, x, y_d, _ = res[name]
        assert u_max[0] <= L.ds[1] and u_max[1] < 1e-9  # hoist untouched, within the velocity limit
        # Back at rest at the switch-on position (LQR is slower: 2 cm bound; SMC reaches 1e-4 m).
        assert abs(x[0] - y_d[0]) < (2e-2 if name == "lqr" else 1e-3)
    # SMC: the sliding variable starts inside the boundary layer (|s| = 0.28 m/s < Phi = 1) and follows
    # s0 exp(-kappa t) (measured deviation 1.8e-3 m/s, from sampling the law; bound 4e-3, 1.5 % of s0).
    s = np.max(np.abs(res["smc"][5]), axis=1)
    t = DT * np.arange(len(s))
    assert s[0] < 1.0 and np.all(s < 1.0)
    assert np.max(np.abs(s - s[0] * np.exp(-t))) < 4e-3
    assert np.all(s[t > 8.0] < 1e-3)  # decayed and stays (measured 1.1e-4 m/s at 8 s)


@pytest.mark.parametrize("zoh, lo, hi", [(True, 0.0, 0.01), (False, 0.05, 1.0)])
def test_tracking_trajectory1_in_the_loop(zoh, lo, hi):
    # SMC alone (no feedforward term) on an exact model: desired state at t_k, v_d' over [t_k, t_k+1).
    tr = paper_trajectory("paper1")
    sol = make_solver("rc3", P, DT).solve(tr)
    c = SlidingModeController(P, L, DT, zoh=zoh)
    x = np.r_[sol.y[0], sol.v[0]]
    c.reset(sol.u[0])
    err = 0.0
    for k in range(len(sol.t) - 1):
        u = c.command(x[:3], x[3:], sol.y[k], sol.v[k], dv_d=(sol.v[k + 1] - sol.v[k]) / DT)
        x = _hold(x, u, DT)
        z, z_d = model.output(x[:3]), tr.sample(sol.t[k + 1])[0]
        err = max(err, math.hypot(z[0] - z_d[0], z[1] - z_d[1]))
    # Measured: 4.3 mm with the ZOH drive inverse, 94 mm with the continuous law held over 10 ms (the drives
    # deliver only 79-85 % of the demanded acceleration). Feedforward alone: 0.07 mm; SC+LQR: 1.1 mm.
    assert lo < err < hi, err


def test_finite_difference_eq49_and_reset():
    c = SlidingModeController(P, WIDE, DT, rate_limit=False)
    ref = SlidingModeController(P, WIDE, DT, rate_limit=False)
    y, v = (10.0, 5.0, 0.01), (0.1, 0.0, 0.0)
    a = np.array([0.3, -0.2, 0.05])
    u_first = c.command(y, v, y, np.zeros(3))
    assert u_first == pytest.approx(ref.command(y, v, y, np.zeros(3), dv_d=(0, 0, 0)), abs=1e-15)
    u = c.command(y, v, y, a * DT)
    assert u == pytest.approx(ref.command(y, v, y, a * DT, dv_d=a), rel=1e-9, abs=1e-12)
    c.reset()
    assert c.command(y, v, y, a * DT) == pytest.approx(ref.command(y, v, y, a * DT, dv_d=(0, 0, 0)), abs=1e-15)


def test_singularity_and_bad_inputs():
    c = SlidingModeController(P, L, DT)
    assert c.singular_length == pytest.approx(1.5)
    with pytest.raises(ControllerSingularError, match="singular"):
        c.command((10.0, 1.5, 0.0), (0, 0, 0), (10.0, 3.0, 0.0), (0, 0, 0))
    with pytest.raises(ControllerSingularError):
        c.command((10.0, 0.0, 0.0), (0, 0, 0), (10.0, 3.0, 0.0), (0, 0, 0))
    good = dict(y=(10.0, 5.0, 0.0), v=(0, 0, 0), y_d=(10.0, 5.0, 0.0), v_d=(0, 0, 0))
    for bad in (dict(y=(10.0, float("nan"), 0.0)), dict(v_d=(0.0, float("inf"), 0.0)), dict(y=(1.0, 2.0)),
                dict(dv_d=(0.0, 0.0, float("nan")))):
        with pytest.raises(ControllerInputError):
            c.command(**{**good, **bad})
    # Huge errors: finite, clipped output.
    u = SlidingModeController(P, L, DT, rate_limit=False).command((0.0, 12.0, 0.2), (3, 2, 0.25),
                                                                   (20.0, 3.0, -0.2), (-3, -2, -0.25))
    assert all(math.isfinite(x) for x in u) and L.ds[0] <= u[0] <= L.ds[1] and L.dl[0] <= u[1] <= L.dl[1]


@pytest.mark.parametrize("kw, reason", [
    (dict(theta_a=np.zeros((2, 2))), "theta_a must be non-singular"),
    (dict(theta_a=[[1.0, 2.0], [0.5, 1.0]]), "theta_a must be non-singular"),
    (dict(phi=[[1.0, 1.0], [1.0, 1.0]]), "positive definite"),
    (dict(phi=(1.0, -1.0)), "positive definite"),
    (dict(phi=(1.0, 0.0)), "positive definite"),
    (dict(kappa=(1.0, 0.0)), "kappa"),
    (dict(kappa=(-1.0, 1.0)), "kappa"),
    (dict(lambda_a=[[0.5, float("nan")], [0.0, 0.5]]), "lambda_a"),
    (dict(theta_u=(1.5, 0.0, 0.0)), "theta_u"),
    (dict(theta_u=(6.0, 0.0)), "M_s is singular"),       # l = 6 cos(phi) m lies inside [3, 12] m
    (dict(lambda_u=(5.0, 0.0)), "not stable"),           # swing feedback of the wrong sign
    (dict(lambda_a=np.zeros((2, 2))), "not stable"),     # no position feedback: poles at 0
    (dict(singular_margin=0.0), "singular_margin"),
])
def test_bad_tuning_refused(kw, reason):
    with pytest.raises(ControllerConfigError, match=reason):
        SlidingModeController(P, L, DT, **kw)
