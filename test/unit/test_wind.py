"""Issue 11, wind: the swing sensor, the estimated disturbance force, and a feedback that holds the load (not the
trolley) on the path under it.

Reproduced first: on the lab crane under 10 m/s of wind with 15 % turbulence (3 N on the 12.9 kg load, a lean of
1.4 deg, 0.1 m at a 4 m rope) SC+LQR on the UKF ended trajectory 1 about 0.1 m off the goal (97-134 mm for the
seeds tried), on the true state 0.25 m: nothing estimated the force, so the feedback put the trolley, not the load,
on the path. A swing sensor's channel was wired to the wrong row of the measurement model (found measuring these cases).
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from crane_estimator.ukf import ProcessNoise, SwingEstimator
from crane_sc.analysis.closed_loop import estimator_noise, lab_plant_config, run_closed_loop
from crane_sc.core.control import FeedbackLaw
from crane_sc.core.params import CraneParams, Limits
from crane_sc.core.records import ForceSample, JointSample
from crane_sc.core.trajectory import paper_trajectory
from crane_sim.plant import CranePlant
from crane_sim.wind import WindSettings

P, LIM, DT = CraneParams(), Limits(), 0.01
#: the disturbance state's prior: 0.02 rad of lean (a 0.2 m/s^2 horizontal acceleration of the load)
DIST = ProcessNoise(disturbance_std=0.02 * P.g)


def _filter_at_rest(force_n, swing_sensor, seconds=30.0, seed=3):
    """A load hanging at rest when a steady force_n (N, +x) starts to push it; the UKF with the disturbance state
    watches the crane stand still. Returns the estimator and its force estimates of the last 10 s."""
    plant = CranePlant(lab_plant_config(P, LIM, DT, seed=seed, swing_sensor=swing_sensor,
                                        disturbance=lambda t: force_n))
    m = plant.reset((10.0, 4.0, 0.0))
    # without the sensor: the filter has the channel, the crane never reads it (such a filter is refused)
    est = SwingEstimator(P, DT, DIST, estimator_noise(P), swing_sensor=True)
    est.reset((m.s, m.l, 0.0))
    n = int(round(seconds / DT))
    forces = []
    for k in range(n):
        est.predict((0.0, 0.0))
        est.update(plant.step((0.0, 0.0)))
        if k >= n - int(round(10.0 / DT)):
            forces.append(est.disturbance_force[0])
    return est, np.array(forces)


def test_a_swing_sensor_is_fused_as_the_rope_angle_and_removes_the_sign_ambiguity():
    """A swing that starts while the trolley stands still: from s, l and F_S alone its sign is unknown (test_ukf's
    observability trap); with the swing sensor (1 mrad) the estimate follows the true angle at once."""
    plant = CranePlant(lab_plant_config(P, LIM, DT, seed=1, swing_sensor=True))
    m = plant.reset((10.0, 4.0, -0.05))
    assert m.swing is not None and abs(m.swing + 0.05) < 0.005
    est = SwingEstimator(P, DT, ProcessNoise(), estimator_noise(P), swing_sensor=True)
    est.reset((m.s, m.l, 0.0), std=(2e-3, 2e-3, 0.1, 1e-2, 1e-2, 0.1))
    err = []
    for k in range(300):
        est.predict((0.0, 0.0))
        est.update(plant.step((0.0, 0.0)))
        err.append(est.y[2] - plant.true_state[1][2])
    assert max(abs(e) for e in err[50:]) < 2e-3            # rad, within two sensor sigma after 0.5 s
    assert est.innovation("swing") is not None
    plain = SwingEstimator(P, DT, ProcessNoise(), estimator_noise(P))
    with pytest.raises(ValueError):
        plain.innovation("swing")                          # a filter without the sensor has no such channel


def test_the_disturbance_force_is_estimated_with_a_swing_sensor_and_only_then():
    """A steady 3 N on the lab load (a lean of 1.36 deg, the load swinging about it): with the swing sensor the
    estimated force averages within 10 % of it over the last 10 of 30 s, its reported std (0.5 N) covers its
    spread and lies below a fifth of the prior; without it a steady lean changes the rope force only in the second
    order, the force is not observable and stays at its prior (0 +- 2.6 N) - which is why the feedback compensates
    only what the estimator reports."""
    est, forces = _filter_at_rest(3.0, swing_sensor=True)
    f, f_std = est.disturbance_force
    prior = P.load_mass * DIST.disturbance_std
    assert abs(forces.mean() - 3.0) < 0.3 and f_std < 0.2 * prior
    assert np.sqrt(np.mean((forces - 3.0) ** 2)) < 1.5 * f_std
    assert abs(est.disturbance_accel * est.load_mass - f) < 1e-9
    est, forces = _filter_at_rest(3.0, swing_sensor=False)
    f, f_std = est.disturbance_force
    assert np.max(np.abs(forces)) < 0.05 and f_std > 0.95 * prior
    no_state = SwingEstimator(P, DT, ProcessNoise(), estimator_noise(P))
    assert no_state.disturbance_force == (0.0, 0.0) and len(no_state.state_names) == 7
    with pytest.raises(ValueError, match="needs the swing sensor"):   # so it is refused without one
        SwingEstimator(P, DT, DIST, estimator_noise(P))


def _ff(y, u=(0.0, 0.0)):
    return SimpleNamespace(y=tuple(y), v=(0.0, 0.0, 0.0), dv=(0.0, 0.0, 0.0), u=tuple(u))


@pytest.mark.parametrize("mode", ["lqr", "smc"])
def test_lean_compensation_holds_the_load_not_the_trolley_on_the_desired_point(mode):
    """At rest under a_d = 0.5 m/s^2 the load hangs at atan(a_d / g) from the vertical: the feedback's reference
    is the trolley that many centimetres upwind with the load exactly on the desired point, so a crane resting
    there gets no correction, and one resting with the trolley on the point is moved upwind."""
    a_d, l = 0.5, 6.0
    law = FeedbackLaw(mode, P, LIM, DT)
    law.reset()
    phi = math.atan(a_d / P.g)
    y_lean = (12.0 - l * math.sin(phi), l, phi)          # the load at x2 = 12 m, z2 = l cos(phi)
    desired = _ff((12.0, l * math.cos(phi), 0.0))        # load at the same point, no lean in the feedforward
    u = law.command(y_lean, (0.0, 0.0, 0.0), desired, a_d)
    assert max(abs(c) for c in u) < 1e-9
    s_r, l_r, phi_r = law._reference(y_lean, desired.y, a_d)
    assert math.isclose(phi_r, phi, rel_tol=1e-12) and math.isclose(s_r + l_r * math.sin(phi_r), 12.0)
    assert math.isclose(l_r * math.cos(phi_r), l * math.cos(phi))           # same load height
    law.reset()
    u = law.command((12.0, l * math.cos(phi), 0.0), (0.0, 0.0, 0.0), desired, a_d)
    assert u[0] < -1e-3                                  # trolley under the point: moved upwind (-x)
    with pytest.raises(ValueError):
        law.command(y_lean, (0.0, 0.0, 0.0), desired, math.nan)


def test_integral_action_shifts_the_trolley_and_winds_up_neither_when_limited_nor_past_its_bound():
    """The load 0.1 m beyond the desired point (a lean nobody estimated): the integral moves the trolley's
    reference back at k_i x 0.1 m per second; while the command is limited it does not grow, and its shift is held
    at integral_limit."""
    law = FeedbackLaw("lqr", P, LIM, DT, integral_gain=0.2, integral_limit=0.005)
    law.reset()
    desired = _ff((10.0, 5.0, 0.0))
    y = (10.002, 5.0, 0.0)                                 # 2 mm: a correction within the rate limit
    law.command(y, (0.0, 0.0, 0.0), desired)
    law.command(y, (0.0, 0.0, 0.0), desired)
    assert not law.saturated
    assert math.isclose(law.integral_shift, -0.2 * 0.002 * 2 * DT, rel_tol=1e-9)
    far = (10.3, 5.0, 0.0)                                 # 0.3 m: the correction is rate-limited
    law.command(far, (0.0, 0.0, 0.0), desired)
    assert law.saturated
    before = law.integral_shift
    law.command(far, (0.0, 0.0, 0.0), desired)             # integrates nothing while limited
    assert law.integral_shift == before
    law.limiter.saturated = False
    for _ in range(2000):
        law._reference(y, desired.y, 0.0)
    assert math.isclose(law.integral_shift, -0.005)
    law.reset()
    assert law.integral_shift == 0.0
    with pytest.raises(ValueError):
        FeedbackLaw("lqr", P, LIM, DT, integral_gain=-1.0)


def _windy(estimator, swing_sensor, dist, ki=0.0, seed=1):
    wind = WindSettings(mean=10.0, turbulence=0.15, drag_area=0.05, seed=seed)
    cfg = lab_plant_config(P, LIM, DT, seed=seed, wind=wind, swing_sensor=swing_sensor)
    res = run_closed_loop(paper_trajectory("paper1"), "sc+lqr", estimator, params=P, limits=LIM, plant_config=cfg,
                          t_settle=10.0, process_noise=dist, integral_gain=ki)
    return res.metrics


def test_under_wind_the_disturbance_estimate_and_integral_action_bring_the_load_to_its_goal():
    """Trajectory 1 under 10 m/s of wind with 15 % turbulence (seeded): where SC+LQR holds the load after the
    motion (its mean position over the last 5 s; the turbulence swings it about that point by up to 0.15 m at the
    lab load's 12.9 kg, with Table 3's light pendulum damping) moves from 0.1-0.3 m off the goal (nothing
    estimated; measured for seeds 1-3, the gain held or scheduled: 104-283 mm) to 11-21 mm with the swing sensor
    and the disturbance estimate, and 1-16 mm with integral action (0.1 /s); the estimated force after the motion
    lies within 20 % of the true mean."""
    plain = _windy("ukf", False, ProcessNoise())
    lean = _windy("ukf", True, DIST)
    full = _windy("ukf", True, DIST, ki=0.1)
    assert plain["final_mean_load_error_m"] > 0.08
    assert lean["final_mean_load_error_m"] < 0.03
    assert full["final_mean_load_error_m"] < 0.02
    truth = full["disturbance_true_mean_after_n"]
    assert abs(full["disturbance_estimate_mean_n"] - truth) < 0.2 * abs(truth)
    assert full["phi_estimate_rms_deg"] < 0.05


def test_the_estimator_runtime_starts_from_a_measured_swing_and_fuses_the_sensor_when_it_reads():
    """EstimatorRuntime with the swing sensor: a restart (no 'at rest' claim) takes the measured angle, so the
    swing is known at once (without the sensor it is ambiguous until the trolley moves); a sample without a
    reading is fused without it."""
    from crane_estimator.runtime import EstimatorRuntime, EstimatorSettings, rope_force_range
    noise = estimator_noise(P)
    plant = CranePlant(lab_plant_config(P, LIM, DT, seed=2, swing_sensor=True))
    m = plant.reset((10.0, 5.0, 0.04))
    dt_ns = 10_000_000
    rts = {}
    for sensor in (True, False):
        cfg = EstimatorSettings(dt_ns=dt_ns, force_range=rope_force_range(P, LIM, noise.rope_force),
                                at_rest_first=False)
        rts[sensor] = EstimatorRuntime(SwingEstimator(P, DT, measurement_noise=noise, swing_sensor=sensor), cfg)
        est = rts[sensor].on_joint_states(0, JointSample(0, (m.s, m.l), (m.ds, m.dl), m.swing))
        assert rts[sensor].ambiguous != sensor
        if sensor:
            assert abs(est.y[2] - 0.04) < 0.005 and est.std[2] < 0.005
    t = 0
    for k in range(100):
        m = plant.step((0.0, 0.0))
        t += dt_ns
        rt = rts[True]
        rt.on_rope_force(t, ForceSample(t, m.rope_force))
        est = rt.on_joint_states(t, JointSample(t, (m.s, m.l), (m.ds, m.dl), None if k % 2 else m.swing))
    assert abs(est.y[2] - plant.true_state[1][2]) < 0.003 and not rt.ambiguous


def test_a_glitched_swing_reading_is_gated_not_fused():
    """A swing sensor that reads 0.3 rad for one sample (a glitch) while the load hangs at 0.04 rad: the reading is
    not fused (counted under gated_swing), the estimate stays with the load."""
    from crane_estimator.runtime import EstimatorRuntime, EstimatorSettings, rope_force_range
    noise = estimator_noise(P)
    plant = CranePlant(lab_plant_config(P, LIM, DT, seed=4, swing_sensor=True))
    m = plant.reset((10.0, 5.0, 0.04))
    cfg = EstimatorSettings(dt_ns=10_000_000, force_range=rope_force_range(P, LIM, noise.rope_force))
    rt = EstimatorRuntime(SwingEstimator(P, DT, measurement_noise=noise, swing_sensor=True), cfg)
    rt.on_joint_states(0, JointSample(0, (m.s, m.l), (m.ds, m.dl), m.swing))
    t = 0
    for k in range(60):
        m = plant.step((0.0, 0.0))
        t += 10_000_000
        rt.on_rope_force(t, ForceSample(t, m.rope_force))
        est = rt.on_joint_states(t, JointSample(t, (m.s, m.l), (m.ds, m.dl), 0.3 if k == 50 else m.swing))
        if k == 50:
            assert rt.counts["gated_swing"] == 1 and abs(est.y[2] - plant.true_state[1][2]) < 0.003
    assert rt.counts["gated_swing"] == 1 and rt.counts["outlier_reinits"] == 0


def test_an_invalid_swing_reading_that_reaches_the_runtime_is_counted_and_not_fused():
    """The runtime checks the swing reading itself (the node and the embedding hand it on as read): NaN, inf or a
    non-number is counted under swing_invalid and the sample fused without it; a missing one under swing_missing,
    a valid one under swing_readings (one place for the rule and the counters)."""
    from crane_estimator.runtime import EstimatorRuntime, EstimatorSettings, rope_force_range
    noise = estimator_noise(P)
    plant = CranePlant(lab_plant_config(P, LIM, DT, seed=5, swing_sensor=True))
    m = plant.reset((10.0, 5.0, 0.04))
    cfg = EstimatorSettings(dt_ns=10_000_000, force_range=rope_force_range(P, LIM, noise.rope_force))
    rt = EstimatorRuntime(SwingEstimator(P, DT, measurement_noise=noise, swing_sensor=True), cfg)
    rt.on_joint_states(0, JointSample(0, (m.s, m.l), (m.ds, m.dl), m.swing))
    t = 0
    bad = {10: math.nan, 20: math.inf, 30: "0.1", 40: None}
    for k in range(60):
        m = plant.step((0.0, 0.0))
        t += 10_000_000
        rt.on_rope_force(t, ForceSample(t, m.rope_force))
        est = rt.on_joint_states(t, JointSample(t, (m.s, m.l), (m.ds, m.dl), bad.get(k, m.swing)))
        assert est is not None and all(math.isfinite(c) for c in (*est.y, *est.v, *est.std)), (k, est)
    assert rt.counts["swing_invalid"] == 3 and rt.counts["swing_missing"] == 1, rt.counts
    assert rt.counts["swing_readings"] == 57 and rt.counts["gated_swing"] == 0
    assert abs(est.y[2] - plant.true_state[1][2]) < 0.003
