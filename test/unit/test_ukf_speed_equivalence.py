"""The fast paths of crane_estimator.ukf (batched sigma points and models, unscented transforms, LU solve) give
filterpy's numbers: each step against filterpy's own UnscentedKalmanFilter, and an estimator's copy against it."""
import copy

import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from crane_estimator.ukf import MeasurementNoise, ProcessNoise, SwingEstimator
from crane_sc.core.params import CraneParams

P = CraneParams()
DT = 0.01
CONFIGS = [dict(), dict(use_velocity=True), dict(process_noise=ProcessNoise(tau_rate=0.01)),
           dict(process_noise=ProcessNoise(disturbance_std=0.05, tau_rate=0.01), swing_sensor=True)]


def _estimator(kw):
    est = SwingEstimator(P, DT, measurement_noise=MeasurementNoise(rope_force=1.0), **kw)
    est.reset((10.0, 5.0, 0.05), (0.4, -0.2, 0.1), std=(0.01, 0.01, 0.02, 0.05, 0.05, 0.05))
    return est


def _measurement(est, k):
    """The predicted measurement of the mean, off by about one sigma (a realistic innovation)."""
    idx = tuple(range(len(est._channels)))
    z = est._hx(est._ukf.x[None, :], est._u, idx)[0] + np.sqrt(est._r) * np.sin(np.arange(len(idx)) + k)
    return dict(zip(est._channels, z.tolist()))


def _cov_close(a, b, tol):
    """Covariances equal to ``tol`` on the scale sqrt(b_ii b_jj) of their entries."""
    d = np.sqrt(np.diag(b))
    assert np.max(np.abs(a - b) / np.outer(d, d)) < tol


def _filterpy_twin(est):
    """filterpy's own filter on the estimator's models, point by point."""
    f = est._ukf
    points = MerweScaledSigmaPoints(f._dim_x, alpha=f.points_fn.alpha, beta=f.points_fn.beta, kappa=f.points_fn.kappa,
                                    sqrt_method=est._sqrt)
    ref = UnscentedKalmanFilter(f._dim_x, f._dim_z, DT, hx=None, points=points,
                                fx=lambda s, dt, u: est._fx(s[None, :], dt, u)[0])
    ref.x, ref.P, ref.Q = f.x.copy(), f.P.copy(), f.Q.copy()
    return ref


@pytest.mark.parametrize("kw", CONFIGS)
def test_sigma_points_predict_and_update_equal_filterpys(kw):
    est = _estimator(kw)
    for k in range(5):
        est.predict((0.5, -0.1))
        est.update(_measurement(est, k))
    f, ref = est._ukf, _filterpy_twin(est)
    np.testing.assert_array_equal(f.points_fn.sigma_points(f.x, f.P), ref.points_fn.sigma_points(f.x, f.P))
    u = (0.6, -0.3)
    est._set_q()
    ref.Q = f.Q.copy()
    est.predict(u)
    ref.predict(u=u)
    assert np.max(np.abs(f.x - ref.x) / np.sqrt(np.diag(ref.P))) < 1e-10   # on the scale of the estimate's std
    # (1e-10 as below: a sigma point's trolley deviation is its s of 10 m minus the mean, about 1e-3 m apart, so
    # each carries round-off of 1e4 ulps; the two models round differently per CPU: 1.8e-12 on an AVX-512 machine)
    _cov_close(f.P, ref.P, 1e-10)
    ref.P = f.P.copy()   # (the estimator keeps P exactly symmetric)
    ref.sigmas_f = f.sigmas_f.copy()
    idx = tuple(range(len(est._channels)))
    m = _measurement(est, 9)
    z = np.array(list(m.values()))
    est.update(m)
    ref.update(z, R=est._noise(idx), hx=lambda s: est._hx(s[None, :], u, idx)[0])
    _cov_close(f.S, ref.S, 1e-10)   # (the rope force in fewer operations: round-off of 1e-15 N)
    assert np.max(np.abs(f.x - ref.x) / np.sqrt(np.diag(ref.P))) < 1e-10
    _cov_close(f.P, ref.P, 1e-10)
    assert est.nis == pytest.approx(float(ref.y @ ref.SI @ ref.y), rel=1e-10)
    _cov_close(np.linalg.inv(f.SI), ref.S, 1e-10)   # SI (filterpy's attribute) computed on demand


@pytest.mark.parametrize("kw", CONFIGS)
def test_a_copy_of_the_estimator_runs_as_the_original(kw):
    """crane_estimator.runtime deep-copies the estimator for the mirrored hypothesis: the copy (with its cached
    constant rows of the models and weight rows of _BatchUKF) must run as the original."""
    est = _estimator(kw)
    for k in range(5):
        est.predict((0.5, -0.1))
        est.update(_measurement(est, k))
    twin = copy.deepcopy(est)
    for k in range(5, 40):
        u = (0.5 + 0.1 * np.sin(k), -0.1)
        for e in (est, twin):
            e.predict(u)
            e.update(_measurement(e, k))
        np.testing.assert_array_equal(est._ukf.x, twin._ukf.x)
        np.testing.assert_array_equal(est._ukf.P, twin._ukf.P)
        assert est.nis == twin.nis and est.log_likelihood() == twin.log_likelihood()
