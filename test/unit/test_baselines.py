"""Input shaping (crane_sc.core.shaping) and the baseline feedforward streams (crane_sc.core.baselines).

Plant runs use the exact model (no sensor noise, plant parameters = model parameters) unless stated, so the
numbers below are properties of the feedforward alone.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crane_sc.analysis.closed_loop import lab_plant_config, run_closed_loop
from crane_sc.core.baselines import FlatnessStream, HermiteMidpoint, ShapedStream
from crane_sc.core.flatness import flat_state
from crane_sc.core.params import CraneParams
from crane_sc.core.shaping import (CausalShaper, ShaperError, make_shaper, pendulum_period, residual_vibration,
                                   shape_signal, zv_shaper, zvd_shaper)
from crane_sc.core.solvers import SolverError
from crane_sc.core.trajectory import line, paper_trajectory
from crane_sim.plant import CranePlant

P = CraneParams()
DT = 0.01


# ----------------------------------------------------------------------------------------------- shaping
@pytest.mark.parametrize("kind", ["zv", "zvd"])
@pytest.mark.parametrize("zeta", [0.0, 0.1])
def test_impulses_sum_to_one_and_span_the_period(kind, zeta):
    s = make_shaper(kind, 4.0, zeta)
    assert abs(s.amplitudes.sum() - 1.0) < 1e-14 and np.all(s.amplitudes > 0)
    half = 2.0 / math.sqrt(1.0 - zeta ** 2)  # half the damped period
    assert s.times[0] == 0.0 and s.duration == pytest.approx(half * (1 if kind == "zv" else 2), rel=1e-12)
    # design frequency cancelled exactly (damped case included)
    assert residual_vibration(s, 2 * math.pi / 4.0, zeta) < 1e-12


def test_undamped_impulses_are_the_textbook_ones():
    assert zv_shaper(2.0).amplitudes.tolist() == [0.5, 0.5] and zv_shaper(2.0).times.tolist() == [0.0, 1.0]
    assert zvd_shaper(2.0).amplitudes.tolist() == [0.25, 0.5, 0.25]
    assert zvd_shaper(2.0).times.tolist() == [0.0, 1.0, 2.0]


def test_bad_shaper_input_is_refused():
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ShaperError):
            zv_shaper(bad)
    with pytest.raises(ShaperError):
        zvd_shaper(3.0, zeta=1.0)
    with pytest.raises(ShaperError):
        make_shaper("ei", 3.0)
    with pytest.raises(ShaperError):
        pendulum_period(-2.0)


def _pendulum_residual(shaper, omega: float) -> float:
    """Residual oscillation amplitude of x'' = omega^2 (r - x) driven by the shaped unit step r(t), from rest.

    Integrated piecewise between the impulse times (r is constant there), so the result is exact to rtol.
    """
    x = np.zeros(2)
    r = 0.0
    times = list(shaper.times) + [shaper.duration + 1.0]
    for i, a in enumerate(shaper.amplitudes):
        r += a
        sol = solve_ivp(lambda t, s: (s[1], omega ** 2 * (r - s[0])), (times[i], times[i + 1]), x,
                        method="DOP853", rtol=1e-11, atol=1e-13)
        x = sol.y[:, -1]
    return math.hypot(x[0] - 1.0, x[1] / omega)  # amplitude about the final value 1


def test_shaped_step_leaves_no_vibration_and_zvd_is_robust():
    w0 = 2 * math.pi / pendulum_period(5.0)
    zv, zvd = zv_shaper(pendulum_period(5.0)), zvd_shaper(pendulum_period(5.0))
    assert _pendulum_residual(make_shaper("zv", 1e-6), w0) == pytest.approx(1.0, rel=1e-3)  # unshaped: amplitude 1
    assert _pendulum_residual(zv, w0) < 1e-6
    assert _pendulum_residual(zvd, w0) < 1e-6
    for ratio in (0.8, 1.2):
        # theory: ZV |cos(pi r / 2)| = 0.309, ZVD cos^2(pi r / 2) = 0.095 at r = 0.8 and 1.2
        assert _pendulum_residual(zv, ratio * w0) > 0.3
        assert _pendulum_residual(zvd, ratio * w0) < 0.1
        assert _pendulum_residual(zvd, ratio * w0) == pytest.approx(
            float(residual_vibration(zvd, ratio * w0)), abs=1e-6)


def test_causal_shaper_matches_the_batch_convolution_and_keeps_the_integral():
    dt = 0.01
    t = dt * np.arange(800)
    x = np.column_stack([np.sin(t) ** 2 * (t < 3.0), np.where(t < 1.0, t, 0.0)])
    shaper = zvd_shaper(2.345)  # delays 1.1725 s and 2.345 s: not multiples of dt
    online = CausalShaper(shaper, dt)
    y = np.array([online.push(xi) for xi in x])
    assert np.max(np.abs(y - shape_signal(t, x, shaper))) < 1e-12
    assert np.allclose(y.sum(axis=0), x.sum(axis=0), rtol=0, atol=1e-12)
    assert online.pending < 1e-12
    assert np.max(np.abs(y[:, 0])) <= np.max(np.abs(x[:, 0])) + 1e-12  # convex combination: no higher peak


# ------------------------------------------------------------------------------------------ flatness
def test_hermite_midpoint_reproduces_the_trajectory():
    traj, mid = paper_trajectory("paper3"), HermiteMidpoint(DT)
    for t in (0.5, 2.0, 4.5, 7.7):
        got, want = mid(traj.sample(t), traj.sample(t + DT)), traj.sample(t + 0.5 * DT)
        scale = np.max(np.abs(want), axis=1, keepdims=True) + 1e-3
        assert np.max(np.abs(got - want) / scale) < 1e-4  # snap: O(dt^6)


def _exact_plant(**kw):
    return lab_plant_config(P, noise=False, **kw)


def test_flatness_at_mid_period_beats_the_interval_end_by_three_orders():
    traj = paper_trajectory("paper1")
    res = run_closed_loop(traj, "sc", "truth", plant_config=_exact_plant(), stream=FlatnessStream(P, DT))
    mid_err = res.metrics["max_load_error_m"]
    # u_flat(t_k+1) held over [t_k, t_k+1): the alternative the docstring rejects
    plant = CranePlant(_exact_plant())
    plant.reset(flat_state(traj.sample(0.0), P).y)
    err = 0.0
    for k in range(int(round(traj.tf / DT))):
        plant.step(flat_state(traj.sample((k + 1) * DT), P).u)
        err = max(err, math.dist(plant.load_position(), traj.sample((k + 1) * DT)[0]))
    assert mid_err < 5e-6  # measured 2.0 um
    assert 4e-3 < err < 9e-3  # measured 6.2 mm
    assert res.metrics["residual_swing_deg"] < 1e-3


def test_flatness_stream_interface():
    traj, s = paper_trajectory("paper1"), FlatnessStream(P, DT)
    assert not s.running and s.t is None and s.dt == DT
    with pytest.raises(SolverError):
        s.advance(traj.sample(DT))
    s.start(2.0, traj.sample(2.0))
    out = s.advance(traj.sample(2.0 + DT))
    fs0, fs1 = flat_state(traj.sample(2.0), P), flat_state(traj.sample(2.0 + DT), P)
    assert out.t == 2.0 and out.y == fs0.y and out.v == fs0.v and s.t == pytest.approx(2.0 + DT)
    assert np.allclose(out.dv, (np.array(fs1.v) - fs0.v) / DT) and out.rope_force == fs1.rope_force
    assert np.allclose(out.u, flat_state(traj.sample(2.0 + 0.5 * DT), P).u, atol=1e-9)
    slack = traj.sample(3.0)
    slack[2, 1] = 1.2 * P.g  # falling faster than gravity
    with pytest.raises(SolverError):
        s.advance(slack)
    assert not s.running
    with pytest.raises(ValueError):
        s.start(0.0, np.full((5, 2), np.nan))


# ------------------------------------------------------------------------------------------- shaping streams
def test_shaped_stream_needs_rest_and_valid_settings():
    traj = paper_trajectory("paper1")
    s = ShapedStream(P, DT, "zv")
    with pytest.raises(ValueError):
        s.start(0.0, traj.sample(5.0))  # moving
    for bad in (dict(shaper="ei"), dict(rope_length=-1.0), dict(zeta=1.5)):
        with pytest.raises(ValueError):
            ShapedStream(P, DT, **bad)
    s.start(0.0, traj.sample(0.0))
    assert s.extension == pytest.approx(0.5 * pendulum_period(4.0))  # None: the rope length at the start


@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_shaped_travel_at_fixed_rope_ends_at_rest_on_the_goal(kind):
    traj = line((4.0, 6.0), (10.0, 6.0), 8.0)
    stream = ShapedStream(P, DT, kind, rope_length=6.0)
    res = run_closed_loop(traj, "sc", "truth", plant_config=_exact_plant(), stream=stream, t_settle=8.0)
    after = res.t >= traj.tf + pendulum_period(6.0) * (0.5 if kind == "zv" else 1.0)
    # ZV / ZVD cancel the design mode; what is left comes from the nonlinearity of the 4.4 / 2.3 deg swing during
    # the motion (measured 0.002 deg ZV, 0.0002 deg ZVD, against 4 deg and more unshaped)
    assert np.degrees(np.abs(res.y[after, 2])).max() < 0.01
    # the shaper keeps the travelled distance: the trolley stops exactly above the goal
    assert abs(res.y[-1, 0] - traj.goal[0]) < 1e-6 and abs(res.v[-1, 0]) < 1e-9
    assert math.dist(res.z[-1], traj.goal) < 2e-3  # plus the residual swing
    # the stream's desired state is the nominal model under its own input: the exact plant follows it
    assert np.max(np.abs(res.y - res.y_d)) < 1e-6  # measured 4e-12 (RK4 plant against DOP853 model)
    assert res.metrics["peak_command_m_s"][0] < np.max(np.abs([traj.sample(t)[1, 0] for t in res.t])) + 1e-9


def test_zvd_tolerates_a_wrong_rope_length_that_ruins_zv():
    # the shaper designed for a rope 1.44 x too long: design frequency 20 % below the true one
    traj = line((4.0, 5.0), (10.0, 5.0), 8.0)
    resid = {}
    for kind in ("zv", "zvd"):
        stream = ShapedStream(P, DT, kind, rope_length=5.0 * 1.2 ** 2)
        res = run_closed_loop(traj, "sc", "truth", plant_config=_exact_plant(), stream=stream, t_settle=10.0)
        resid[kind] = np.degrees(np.abs(res.y[res.t >= traj.tf + stream.extension, 2])).max()
    # linear theory: ratio 0.095 / 0.309 = 0.31; measured 1.27 deg / 4.10 deg
    assert resid["zvd"] < 0.45 * resid["zv"] and resid["zv"] > 0.1
