"""Swing-angle UKF (crane_estimator) on the simulated crane with sensor noise.

Noise levels of the simulated sensors (all tests): encoders s, l: std 1 mm, resolution 0.1 mm; rope force: std
1 N, resolution 0.1 N; joint velocities: std 5 mm/s, resolution 1 mm/s. The filter runs with its defaults
(MeasurementNoise: 1 mm, 1 mm, 1 N, velocities 5 mm/s here), one predict + update per 10 ms period.
"""
import math

import numpy as np
import pytest

from crane_estimator import EstimatorDivergedError, EstimatorError, MeasurementNoise, ProcessNoise, SwingEstimator
from crane_sc.core import model
from crane_sc.core.params import CraneParams
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory
from crane_sim import FIG4_START, CranePlant, PlantConfig, SensorChannel, disturbance_experiment_inputs

P = CraneParams()
DT = 0.01
ENC, FORCE, VEL = SensorChannel(1e-3, 1e-4), SensorChannel(1.0, 0.1), SensorChannel(5e-3, 1e-3)
VEL_NOISE = MeasurementNoise(ds=5e-3, dl=5e-3)
SEEDS = (1, 2, 3, 4)


def noisy(seed):
    return PlantConfig(s_sensor=ENC, l_sensor=ENC, force_sensor=FORCE, ds_sensor=VEL, dl_sensor=VEL, seed=seed)


#: process noise of a filter tuned for swings the model does not predict (unknown initial swing, gusts: 0.05
#: rad/s^2 on the 5 m rope); the default (0.01 m/s^2 on the load) trusts the model, which is what tracking from a
#: known rest state wants.
DISTURBANCE_TUNING = ProcessNoise(drive_accel=(0.05, 0.05), load_accel=0.25)


def track(cfg, inputs, t_end, y0, phi_init=None, std=None, use_velocity=False, skip=lambda k: False,
          process_noise=None):
    """Closed estimation loop: plant.step(u_k) -> measurement at t_{k+1}; predict(u_k), update(measurement).
    Returns (true phi, estimated phi) in deg and the NIS values."""
    plant = CranePlant(cfg)
    m = plant.reset(y0)
    kw = {} if process_noise is None else dict(process_noise=process_noise)
    est = SwingEstimator(P, DT, use_velocity=use_velocity, measurement_noise=VEL_NOISE, **kw)
    est.reset((m.s, m.l, y0[2] if phi_init is None else phi_init), std=std)
    true, phi, nis = [], [], []
    for k in range(int(round(t_end / DT))):
        u = inputs(k * DT)
        m = plant.step(u)
        est.predict(u)
        est.update(None if skip(k) else m)
        true.append(plant.true_state[1][2])
        phi.append(est.y[2])
        nis.append(est.nis)
        assert np.all(np.isfinite(est.covariance)) and np.allclose(est.covariance, est.covariance.T, atol=0.0)
    assert est.recoveries == 0
    return np.degrees(true), np.degrees(phi), nis


@pytest.fixture(scope="module")
def gc3_paper1():
    return make_solver("gc3", P, DT).solve(paper_trajectory("paper1"))


def _stats(true, phi, after=100):
    err = phi - true
    return float(np.sqrt(np.mean(err ** 2))), float(np.max(np.abs(err[after:])))


def test_paper1_gc3_feedforward(gc3_paper1):
    """Trajectory 1 driven by the GC3 feedforward (zero-order hold), 12 s, seeds 1-4.
    Measured with the default (model-trusting) tuning: RMS phi error 0.03-0.05 deg, peak after 1 s
    0.07-0.11 deg (swing up to 3.4 deg); NIS mean 2.9. (With phi process noise 0.05 rad/s^2: 0.14-0.40 deg.)"""
    rms, peak, nis = [], [], []
    for seed in SEEDS:
        true, phi, n = track(noisy(seed), gc3_paper1.zoh_input, 12.0, gc3_paper1.y[0])
        r, pk = _stats(true, phi)
        rms.append(r), peak.append(pk), nis.extend(n)
        # far better than ignoring the swing (RMS 1.26 deg): measured ratio 0.02-0.04
        assert r < 0.1 * float(np.sqrt(np.mean(true ** 2)))
    assert max(rms) < 0.1 and np.mean(rms) < 0.06
    assert max(peak) < 0.2
    assert 2.5 < np.mean(nis) < 3.5  # dim_z = 3; 4 x 1200 correlated samples


def test_fig4_disturbance_experiment():
    """Fig. 4: -0.5 m/s for 3 s, then at rest (swing 5.2 deg at l = 3.26 m), 12 s, seeds 1-4.
    Measured: RMS phi error 0.03-0.07 deg, peak after 1 s 0.07-0.14 deg; NIS mean 2.9."""
    rms, peak, nis = [], [], []
    for seed in SEEDS:
        true, phi, n = track(noisy(seed), disturbance_experiment_inputs, 12.0, FIG4_START)
        r, pk = _stats(true, phi)
        rms.append(r), peak.append(pk), nis.extend(n)
    assert max(rms) < 0.12 and np.mean(rms) < 0.08
    assert max(peak) < 0.25
    assert 2.5 < np.mean(nis) < 3.5


def test_velocity_measurements_and_missing_samples(gc3_paper1):
    """With s', l' (dim_z = 5) the NIS mean is near 5 (measured 4.8); every third sample missing still
    tracks (missing samples: predict only, NIS None)."""
    true, phi, nis = track(noisy(1), gc3_paper1.zoh_input, 12.0, gc3_paper1.y[0], use_velocity=True)
    assert _stats(true, phi)[0] < 0.3 and 4.3 < np.mean(nis) < 5.7  # measured RMS 0.14 deg
    true, phi, nis = track(noisy(1), gc3_paper1.zoh_input, 12.0, gc3_paper1.y[0], skip=lambda k: k % 3 == 0)
    assert _stats(true, phi)[0] < 0.5 and nis[0] is None and nis[1] is not None


@pytest.mark.parametrize("speed", [0.5, -0.5])
def test_sign_of_swing_after_trolley_acceleration(speed):
    """Observability: the filter starts at phi = 0 (std 0.02 rad); the trolley accelerates from rest and the
    load swings; the estimated phi has the right sign whenever |phi| > 0.5 deg (measured: always)."""
    inputs = lambda t: (speed if t < 1.5 else 0.0, 0.0)
    true, phi, _ = track(noisy(5), inputs, 8.0, (10.0, 5.0, 0.0))
    big = np.abs(true) > 0.5
    assert big.sum() > 300 and np.all(np.sign(phi[big]) == np.sign(true[big]))
    assert _stats(true, phi)[1] < 0.6  # measured peak error 0.3 deg


@pytest.mark.parametrize("seed", [1, 2])
def test_observability_trap_swing_started_at_rest(seed):
    """F_S is even in phi. Load swinging at +-0.05 rad under a trolley at rest produces identical
    measurements, so the estimates are identical and cannot have the right sign in both cases. After the
    trolley moves (0.4 m/s over 4-6 s) the sign is resolved: from t = 8 s the sign is right whenever
    |phi| > 1 deg and the error stays below 1.5 deg (measured: sign always right, error <= 1.1 deg; swing
    amplitude 4.9 and 8.7 deg)."""
    inputs = lambda t: (0.4 if 4.0 <= t < 6.0 else 0.0, 0.0)
    runs = [track(PlantConfig(s_sensor=ENC, l_sensor=ENC, force_sensor=FORCE, seed=seed), inputs, 14.0,
                  (10.0, 5.0, phi0), phi_init=0.0, std=(2e-3, 2e-3, 0.05, 0.01, 0.01, 0.05),
                  process_noise=DISTURBANCE_TUNING)
            for phi0 in (0.05, -0.05)]
    (tp, pp, _), (tm, pm, _) = runs
    assert np.array_equal(tp[:400], -tm[:400]) and np.array_equal(pp[:400], pm[:400])
    for true, phi in ((tp, pp), (tm, pm)):
        late = slice(800, None)
        big = np.abs(true[late]) > 1.0
        assert np.all(np.sign(phi[late][big]) == np.sign(true[late][big]))
        assert np.max(np.abs(phi - true)[late]) < 1.5


def test_process_model_matches_plant_without_updates(gc3_paper1):
    """Predict-only along trajectory 1 (noise-free plant): the one-step RK4 process model follows the plant
    (measured 8e-8 rad after 10 s; bound 1e-6 rad, 50x below the swing resolution the loop needs) while the
    sigma-point spread grows without measurements. The covariance stays symmetric positive definite."""
    true, phi, nis = track(PlantConfig(), gc3_paper1.zoh_input, 10.0, gc3_paper1.y[0], skip=lambda k: True)
    assert np.max(np.abs(np.radians(phi - true))) < 1e-6 and all(n is None for n in nis)


def test_partial_measurements_and_interfaces():
    est = SwingEstimator(P, DT)
    est.reset((10.0, 5.0, 0.0))
    with pytest.raises(EstimatorError):
        est.update((10.0, 5.0, 126.5))  # update before predict
    est.predict((0.0, 0.0))
    est.update({"s": 10.0, "l": 5.0})  # no load cell sample
    assert est.nis is not None
    est.predict((0.0, 0.0))
    est.update([10.0, None, 126.5])
    est.predict((0.0, 0.0))
    est.update(None)
    assert est.nis is None
    x2, z2 = est.load_position()
    assert x2 == pytest.approx(est.y[0] + est.y[1] * math.sin(est.y[2]))
    assert z2 == pytest.approx(est.y[1] * math.cos(est.y[2]))
    assert np.all(np.linalg.eigvalsh(est.covariance) > 0.0) and est.std.shape == (7,)   # with mu


@pytest.mark.parametrize("bad", [(math.nan, 5.0, 126.0), (10.0, 5.0, math.inf), (10.0, 5.0), {"s": math.nan},
                                 "abc", 3.0])
def test_rejects_bad_measurements_and_keeps_estimate(bad):
    est = SwingEstimator(P, DT)
    est.reset((10.0, 5.0, 0.01))
    est.predict((0.1, 0.0))
    before, cov = est.y, est.covariance
    with pytest.raises(EstimatorError):
        est.update(bad)
    assert est.y == before and np.array_equal(est.covariance, cov)
    with pytest.raises(ValueError):
        est.predict((math.nan, 0.0))


@pytest.mark.parametrize("kwargs", [dict(dt=0.0), dict(process_noise=(0.1, -1.0, 0.1)), dict(substeps=0),
                                    dict(initial_std=(1, 1, 1)), dict(accel_limits=(0.0, 1.0)), dict(alpha=0.0)])
def test_rejects_bad_configuration(kwargs):
    args = dict(params=P, dt=DT)
    args.update(kwargs)
    with pytest.raises(EstimatorError):
        SwingEstimator(**args)
    with pytest.raises(EstimatorError):
        MeasurementNoise(rope_force=0.0)
    with pytest.raises(EstimatorError):
        ProcessNoise(load_accel=-1.0)
    with pytest.raises(EstimatorError):
        SwingEstimator(P, DT).predict((0.0, 0.0))  # not reset


def test_covariance_repair_and_divergence_guard():
    est = SwingEstimator(P, DT)
    est.reset((10.0, 5.0, 0.0))
    indefinite = np.diag([1.0, 1.0, 1.0, 1.0, 1.0, -1e-9])
    root = est._sqrt(indefinite)  # the sigma-point square root repairs instead of failing
    assert np.all(np.isfinite(root)) and est.recoveries == 1
    with pytest.raises(EstimatorDivergedError):
        est._sqrt(np.full((6, 6), math.nan))


def test_batched_models_match_the_scalar_model():
    """The filter evaluates Eq. 7 and the rope force for all sigma points in one numpy call; each row must equal
    the scalar model (RK4 of model.accelerations with clipped drive accelerations, model.rope_force)."""
    est = SwingEstimator(P, DT)
    est.reset((10.0, 5.0, 0.05), (0.4, -0.2, 0.1), std=(0.1, 0.1, 0.1, 0.5, 0.5, 0.5))
    sigmas = est._ukf.points_fn.sigma_points(est._ukf.x, est._ukf.P)
    u = (1.5, -1.0)   # far from the state: some sigma points hit the drive acceleration limits
    alim = est._alim

    def f(x):
        dds = min(max((u[0] - x[3]) / P.tau_s, -alim[0]), alim[0])
        ddl = min(max((u[1] - x[4]) / P.tau_l, -alim[1]), alim[1])
        return np.r_[x[3:6], model.accelerations(x[:3], x[3:6], (x[3] + P.tau_s * dds, x[4] + P.tau_l * ddl), P),
                     0.0]   # mu (the mass ratio) is a random walk

    def rk4(x, h=DT):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    clipped = 0
    for row_f, row_h, x in zip(est._fx(sigmas, DT, u), est._hx(sigmas, u, (0, 1, 2)), sigmas):
        np.testing.assert_allclose(row_f, rk4(x), rtol=0.0, atol=1e-14)
        dds = (u[0] - x[3]) / P.tau_s
        clipped += abs(dds) > alim[0]
        uh = (x[3] + P.tau_s * min(max(dds, -alim[0]), alim[0]),
              x[4] + P.tau_l * min(max((u[1] - x[4]) / P.tau_l, -alim[1]), alim[1]))
        np.testing.assert_allclose(row_h, (x[0], x[1], x[6] * model.rope_force(x[:3], x[3:6], uh, P)), rtol=1e-14)
    assert clipped > 0


def test_swing_beyond_the_models_domain_counts_as_divergence():
    """phi is a plain real (no wrap-around): |phi| >= pi/2 (load at or above the trolley) is outside the model of
    a taut rope; reset refuses it, and a filter driven there reports divergence and keeps its last estimate."""
    est = SwingEstimator(P, DT)
    with pytest.raises(EstimatorError, match="pi/2"):
        est.reset((10.0, 5.0, 1.6))
    est.reset((10.0, 5.0, 1.5), (0.0, 0.0, 3.0), std=(1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3))
    before = est.y
    with pytest.raises(EstimatorDivergedError):
        for _ in range(20):   # swinging up at 3 rad/s: past pi/2 within a few periods
            est.predict((0.0, 0.0))
    assert abs(est.y[2]) < math.pi / 2 and est.y != before


@pytest.mark.parametrize("rate_hz", [10.0, 12.5, 100.0])
def test_default_substeps_keep_the_process_model_stable_at_low_rates(rate_hz):
    """RK4 on the drive lag (tau_l = 20 ms) is unstable for steps beyond 2.8 tau: the default splits dt into
    steps no longer than tau. Predict only, a step command of 0.5 m/s on both drives for 1 s: the drive
    velocities settle on the command (exact solution 0.5 m/s to 1e-20 after 1 s)."""
    dt = 1.0 / rate_hz
    est = SwingEstimator(P, dt, accel_limits=None)
    est.reset((10.0, 5.0, 0.0))
    for _ in range(int(round(rate_hz))):
        est.predict((0.5, 0.5))
    assert est._substeps == max(1, math.ceil(dt / min(P.tau_s, P.tau_l) - 1e-9))
    assert est.v[0] == pytest.approx(0.5, abs=1e-6) and est.v[1] == pytest.approx(0.5, abs=1e-6), est.v


def test_divergence_restores_last_estimate():
    """A process model that overflows (absurd command, no drive limit) must not leak NaN or inf: error raised,
    estimate kept. (With the default drive acceleration limits such a command is merely clipped.)"""
    est = SwingEstimator(P, DT, accel_limits=None)
    est.reset((10.0, 5.0, 0.0))
    before = est.y
    with pytest.raises(EstimatorDivergedError):
        est.predict((1e300, 0.0))
    assert est.y == before and np.all(np.isfinite(est.covariance))
