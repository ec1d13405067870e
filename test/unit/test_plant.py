"""Simulated crane (crane_sim): integration accuracy, time alignment of the feedforward, physics of the
disturbance force, drive limits, end stops, sensors, validation and cost."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crane_sc.core import model
from crane_sc.core.flatness import flat_state
from crane_sc.core.params import CraneParams
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory
from crane_sim import (FIG4_START, FIG4_SWING_DEG, CranePlant, Gust, PlantConfig, PlantError,
                       SensorChannel, disturbance_experiment_inputs, run_open_loop)

P = CraneParams()
DT = 0.01


@pytest.fixture(scope="module")
def paper1():
    traj = paper_trajectory("paper1")
    return traj, make_solver("gc3", P, DT).solve(traj)


def _max_load_error(run, traj):
    zd = np.array([traj.sample(t)[0] for t in run.t])
    return float(np.max(np.hypot(*(run.load - zd).T)))


def test_gc3_feedforward_zero_order_hold_tracks_paper1(paper1):
    """u_{k+1} applied from t_k follows trajectory 1 to about 1.5 mm, one step late about 12 mm."""
    traj, sol = paper1
    on_time = _max_load_error(run_open_loop(CranePlant(), sol.zoh_input, 12.0, sol.y[0]), traj)
    late = _max_load_error(run_open_loop(CranePlant(), lambda t: sol.zoh_input(t - DT), 12.0, sol.y[0]), traj)
    assert 1.0e-3 < on_time < 3.0e-3   # measured 1.49 mm
    assert 8.0e-3 < late < 20.0e-3     # measured 12.2 mm


def test_flatness_input_sampled_per_period(paper1):
    """u_flat(t_{k+1}) held over [t_k, t_{k+1}) is a first-order hold error (6.2 mm measured); sampled at the
    period midpoint it is second order (2 um measured): the plant integrates the held input accurately."""
    traj, sol = paper1
    end = lambda t: flat_state(traj.sample(t + DT), P).u
    mid = lambda t: flat_state(traj.sample(t + 0.5 * DT), P).u
    assert _max_load_error(run_open_loop(CranePlant(), end, 11.0, sol.y[0]), traj) < 1.0e-2
    assert _max_load_error(run_open_loop(CranePlant(), mid, 11.0, sol.y[0]), traj) < 1.0e-5


def test_rk4_matches_solve_ivp_with_disturbance(paper1):
    """Fixed-step RK4 (10 substeps) against DOP853 at rtol 1e-12 with the same held inputs and a smooth
    disturbance force: the two agree to < 1e-9 (m, rad, m/s, rad/s) after 4 s."""
    traj, sol = paper1
    fd = lambda t: 20.0 * math.sin(2.0 * t)  # N
    cfg = PlantConfig(disturbance=fd, accel_limits=None, velocity_limits=None)
    run = run_open_loop(CranePlant(cfg), sol.zoh_input, 4.0, sol.y[0])

    def rhs(t, x, u):
        dds, ddl, ddphi = model.accelerations(x[:3], x[3:], u, P)
        return [x[3], x[4], x[5], dds, ddl, ddphi + fd(t) * math.cos(x[2]) / (P.load_mass * x[1])]

    x = np.r_[sol.y[0], 0.0, 0.0, 0.0]
    for k in range(len(run.t) - 1):
        r = solve_ivp(rhs, (run.t[k], run.t[k + 1]), x, method="DOP853", rtol=1e-12, atol=1e-12,
                      args=(sol.zoh_input(run.t[k]),))
        x = r.y[:, -1]
    assert np.max(np.abs(x - np.r_[run.y[-1], run.v[-1]])) < 1e-9


def test_rest_and_constant_disturbance_equilibrium():
    """At rest F_S = m g. A constant horizontal force F_d holds the load at tan(phi) = F_d / (m g) with
    F_S = sqrt((m g)^2 + F_d^2): checks the derived tangential term F_d cos(phi) / (m l) and F_d sin(phi)."""
    plant = CranePlant()
    m = plant.reset((10.0, 5.0, 0.0))
    assert m.rope_force == pytest.approx(P.load_mass * P.g, rel=1e-12)
    fd = 30.0
    phi_eq = math.atan2(fd, P.load_mass * P.g)
    plant = CranePlant(PlantConfig(disturbance=Gust(start=0.0, duration=100.0, amplitude=fd)))
    plant.reset((10.0, 5.0, phi_eq))
    for _ in range(300):
        plant.step((0.0, 0.0))
    _, y, v = plant.true_state
    assert abs(y[2] - phi_eq) < 1e-12 and abs(v[2]) < 1e-12
    assert plant.true_rope_force == pytest.approx(math.hypot(P.load_mass * P.g, fd), rel=1e-12)


def test_rope_force_matches_model_while_moving(paper1):
    traj, sol = paper1
    plant = CranePlant()
    plant.reset(sol.y[0])
    for k in range(400):
        plant.step(sol.zoh_input(k * DT))
    _, y, v = plant.true_state
    assert plant.true_rope_force == pytest.approx(model.rope_force(y, v, plant.applied_command, P), rel=1e-12)


def test_velocity_saturation_and_acceleration_limit():
    plant = CranePlant()  # defaults: |u| <= 3 m/s, |s''|, |l''| <= 3 m/s^2 (Limits)
    plant.reset((2.0, 5.0, 0.0))
    for _ in range(10):
        plant.step((0.5, 0.0))
    assert plant.true_state[2][0] == pytest.approx(0.3, abs=1e-9)  # 0.1 s at the 3 m/s^2 limit
    for _ in range(400):
        plant.step((10.0, 0.0))
    assert plant.applied_command == (3.0, 0.0)
    assert plant.true_state[2][0] == pytest.approx(3.0, abs=1e-6)


def test_rail_end_stop_stops_trolley_and_load_swings_on():
    """Driving into the stop at s = 20 m: the trolley stays at 20 m with s' = 0 while pushed, the impact keeps
    the tangential load velocity (cos(phi) s' + l phi' before = l phi' after), and the command reverses it."""
    plant = CranePlant(PlantConfig(accel_limits=None))
    plant.reset((19.0, 5.0, 0.0))
    a_t = None
    for _ in range(1000):
        _, y0, v0 = plant.true_state
        plant.step((1.0, 0.0))
        _, y, v = plant.true_state
        if a_t is None and y[0] == 20.0:
            a_t = (math.cos(y0[2]) * v0[0] + y0[1] * v0[2], y[1] * v[2])
    _, y, v = plant.true_state
    assert y[0] == 20.0 and v[0] == 0.0
    assert a_t[0] == pytest.approx(a_t[1], rel=0.05)  # within one period of free swing around the impact
    assert max(abs(plant.step((1.0, 0.0)).s - 20.0) for _ in range(50)) == 0.0
    for _ in range(50):
        plant.step((-0.5, 0.0))
    assert plant.true_state[1][0] < 20.0


def test_rope_end_stop():
    plant = CranePlant()
    plant.reset((10.0, 3.5, 0.0))
    for _ in range(200):
        plant.step((0.0, -1.0))  # hoist up into the 3 m stop
    _, y, v = plant.true_state
    assert y[1] == 3.0 and v[1] == 0.0 and abs(y[2]) < 1e-12


def test_sensor_noise_quantisation_and_seed():
    ch = SensorChannel(std=1e-3, resolution=1e-4)
    cfg = PlantConfig(s_sensor=ch, l_sensor=ch, force_sensor=SensorChannel(std=1.0, resolution=0.1), seed=7)
    runs = [run_open_loop(CranePlant(cfg), lambda t: (0.0, 0.0), 20.0, (10.0, 5.0, 0.0)) for _ in range(2)]
    assert np.array_equal(runs[0].measured, runs[1].measured)  # seeded: reproducible
    meas = runs[0].measured
    assert np.std(meas[:, 0] - 10.0) == pytest.approx(1e-3, rel=0.1)  # 2001 samples: ~3 % sampling error
    assert np.std(meas[:, 4] - P.load_mass * P.g) == pytest.approx(1.0, rel=0.1)
    assert np.allclose(meas[:, 1] / 1e-4, np.round(meas[:, 1] / 1e-4), atol=1e-6)
    assert np.allclose(meas[:, 4] / 0.1, np.round(meas[:, 4] / 0.1), atol=1e-6)
    assert np.all(meas[:, 2] == 0.0)  # velocity channels noise-free by default


def test_fig4_disturbance_swing_amplitude():
    """Paper Fig. 4: -0.5 m/s for 3 s, then 3 s at rest gives about 5.2 deg at l = FIG4_ROPE_LENGTH."""
    run = run_open_loop(CranePlant(), disturbance_experiment_inputs, 10.0, FIG4_START)
    # 3 s at 0.5 m/s, less the ramp-up at the 3 m/s^2 drive limit (1/6 s, 0.04 m; measured 8.543 m)
    assert run.y[300, 0] == pytest.approx(10.0 - 1.5 + 0.043, abs=0.005)
    amp = math.degrees(np.max(np.abs(run.y[run.t > 6.0, 2])))
    assert amp == pytest.approx(FIG4_SWING_DEG, abs=0.1)  # measured 5.20 deg
    assert np.all(run.u[301:, 0] == 0.0) and np.all(run.u[1:301, 0] == -0.5)


@pytest.mark.parametrize("bad", [(math.nan, 0.0), (0.0, math.inf), (1.0,), (1.0, 2.0, 3.0), "ab", None])
def test_rejects_bad_commands(bad):
    plant = CranePlant()
    plant.reset((10.0, 5.0, 0.0))
    before = plant.true_state
    with pytest.raises(ValueError):
        plant.step(bad)
    assert plant.true_state == before


@pytest.mark.parametrize("kwargs", [dict(dt=0.0), dict(dt=math.nan), dict(substeps=0), dict(seed=0, rail=(5, 1)),
                                    dict(s_sensor=SensorChannel), dict(accel_limits=(1.0, -1.0)),
                                    dict(velocity_limits=((0.1, 1.0), (-1, 1))), dict(disturbance=3.0),
                                    dict(rope=(0.0, 5.0))])
def test_rejects_bad_config(kwargs):
    with pytest.raises(PlantError):
        PlantConfig(**kwargs)
    with pytest.raises(ValueError):
        SensorChannel(std=-1.0)


@pytest.mark.parametrize("y0", [(10.0, 0.0, 0.0), (10.0, 5.0, 2.0), (25.0, 5.0, 0.0), (10.0, math.nan, 0.0),
                                (10.0, 5.0)])
def test_rejects_bad_initial_state(y0):
    with pytest.raises(PlantError):
        CranePlant().reset(y0)
    with pytest.raises(PlantError):
        CranePlant().step((0.0, 0.0))  # not reset


def test_wind_turbulence_is_dryden_seeded_and_the_drag_acts_against_the_load_velocity():
    """crane_sim.wind (issue 11): the Dryden turbulence has the set std at any dt (exact first-order
    discretisation) and its correlation time L / V; the same seed gives the same wind; the drag is
    1/2 rho c_d A |w - v| (w - v), zero for a load moving with the air."""
    from crane_sim.wind import Wind, WindSettings

    cfg = WindSettings(mean=5.0, turbulence=0.15, length_scale=50.0, drag_area=2.0, seed=4)
    for dt in (0.01, 0.1):
        wind = Wind(cfg, dt)
        w = np.array([wind.speed(k * dt) for k in range(int(4000 / dt))])
        assert np.mean(w) == pytest.approx(5.0, abs=0.15) and np.std(w) == pytest.approx(0.75, rel=0.1)
        lag = int(round(10.0 / dt))    # one correlation time L / V = 10 s: correlation exp(-1)
        rho = np.corrcoef(w[:-lag], w[lag:])[0, 1]
        assert rho == pytest.approx(math.exp(-1.0), abs=0.1), rho
    again = Wind(cfg, 0.01)
    assert [again.speed(k * 0.01) for k in range(50)] == [Wind(cfg, 0.01).speed(k * 0.01) for k in range(50)]
    other = Wind(WindSettings(mean=5.0, turbulence=0.15, seed=5), 0.01)
    assert other.speed(1.0) != again.speed(1.0)
    calm = Wind(WindSettings(mean=5.0, drag_area=2.0), 0.01)
    assert calm.force(0.0, 0.0) == pytest.approx(0.5 * 1.225 * 2.0 * 25.0) and calm.force(0.0, 5.0) == 0.0
    assert calm.force(0.0, 7.0) < 0.0
    gust = Wind(WindSettings(gust_speed=4.0, gust_start=1.0, gust_duration=2.0), 0.01)
    assert gust.speed(0.5) == 0.0 and gust.speed(2.0) == pytest.approx(4.0) and gust.speed(3.5) == 0.0
    with pytest.raises(ValueError):
        WindSettings(turbulence=-0.1)
    with pytest.raises(PlantError):
        PlantConfig(wind=(5.0, 0.1))


def test_a_steady_wind_leans_the_load_and_the_rope_force_carries_it():
    """A load at rest under 10 m/s of wind: it swings about the lean angle atan(F / (m g)) (the drag against its
    own velocity damps that swing a little); the true disturbance is reported."""
    from crane_sim.wind import WindSettings

    p = CraneParams(load_mass=12.9)
    plant = CranePlant(PlantConfig(params=p, wind=WindSettings(mean=10.0, drag_area=0.1)))
    plant.reset((10.0, 5.0, 0.0))
    phis, forces = [], []
    for _ in range(3000):     # 30 s, about 6.7 swing periods
        plant.step((0.0, 0.0))
        phis.append(plant.true_state[1][2])
        forces.append(plant.true_disturbance)
    drag = 0.5 * 1.225 * 0.1 * 100.0
    lean = math.atan(drag / (p.load_mass * p.g))
    assert np.mean(phis[-2240:]) == pytest.approx(lean, rel=0.05)     # the last five periods
    assert max(phis) == pytest.approx(2.0 * lean, rel=0.1)             # released from the vertical: 2x the lean
    assert np.mean(forces) == pytest.approx(drag, rel=0.05)
