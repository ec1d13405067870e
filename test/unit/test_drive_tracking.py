"""Issue 11, model mismatch: the estimator tracks the drives' time constants on line (ProcessNoise.tau_rate).

Reproduced first: on trajectory 1 of the lab crane with the true drives 1.5 times slower than the model, SC+LQR on
the UKF went 9.9 mm RMS off the path, worse than the feedforward alone (9.0 mm), while the same feedback on the
true state stays at 2.1 mm: the filter explained the drives' lag by a swing (0.032 deg RMS of swing-estimate error).
"""
from __future__ import annotations

import dataclasses

import pytest

from crane_estimator.ukf import EstimatorError, ProcessNoise, SwingEstimator
from crane_sc.analysis.closed_loop import lab_plant_config, run_closed_loop
from crane_sc.core.params import CraneParams, Limits
from crane_sc.core.trajectory import paper_trajectory

P, LIM = CraneParams(), Limits()


def _run(factor, estimator="ukf", tau_rate=0.01, controller="sc+lqr"):
    cfg = lab_plant_config(P, LIM, 0.01, seed=3, tau_factor=factor)
    return run_closed_loop(paper_trajectory("paper1"), controller, estimator, params=P, limits=LIM, plant_config=cfg,
                           t_settle=5.0, schedule=True, process_noise=ProcessNoise(tau_rate=tau_rate)).metrics


@pytest.mark.parametrize("factor", [0.5, 1.5])
def test_tracked_time_constants_bring_the_feedback_on_the_estimate_to_the_feedback_on_the_truth(factor):
    """Drives x0.5 / x1.5: the tracked time constants end within 5 % of the true ones, and SC+LQR on the estimate
    is no worse than the feedforward alone and within 1.5 x of SC+LQR on the true state (path RMS; measured
    0.44 / 0.31 mm and 2.07 / 2.07 mm; with the model's tau: 7.9 and 9.9 mm)."""
    tracked, truth, sc = _run(factor), _run(factor, "truth"), _run(factor, "truth", controller="sc")
    tau_s, tau_l = tracked["tau_estimate_s"]
    assert abs(tau_s / (factor * P.tau_s) - 1.0) < 0.05 and abs(tau_l / (factor * P.tau_l) - 1.0) < 0.05
    assert tracked["rms_load_error_m"] <= 1.5 * truth["rms_load_error_m"] + 1e-4
    assert tracked["rms_load_error_m"] < sc["rms_load_error_m"] and tracked["residual_swing_deg"] < 0.02
    if factor > 1.0:   # (one factor: the suite's time) the model's tau instead: 4.8 x worse here
        assert _run(factor, tau_rate=0.0)["rms_load_error_m"] > 3.0 * tracked["rms_load_error_m"]


def test_time_constant_states_and_their_checks():
    est = SwingEstimator(P, 0.01, ProcessNoise(tau_rate=0.01))
    assert est.state_names[-2:] == ("tau_ratio_s", "tau_ratio_l") and est.tracks_drives
    est.reset((10.0, 5.0, 0.0))
    assert est.time_constants[:2] == (P.tau_s, P.tau_l) and est.time_constants[2] == pytest.approx(0.3 * P.tau_s)
    est.predict((0.5, 0.0))
    est.update((10.0, 5.0, P.load_mass * P.g))
    before = est.time_constants[:2]
    est.reset((10.0, 5.0, 0.0))                     # a restart keeps what the filter learnt of the drives
    assert est.time_constants[:2] == before
    assert SwingEstimator(P, 0.01).time_constants == (P.tau_s, P.tau_l, 0.0, 0.0)
    with pytest.raises(EstimatorError):
        dataclasses.replace(ProcessNoise(), tau_rate=-1.0)


def test_the_smc_takes_the_identified_time_constants_into_its_drive_inverse():
    """The SMC's law holds the drive model: with drives x1.5 it left 15.5 mm RMS on the UKF with the model's tau;
    with the identified time constants in its drive inverse 3.7 mm (x0.5: 11.7 -> 8.2 mm, the drive is identified
    only during the motion). FeedbackLaw keeps each within 0.25-4 x the model's and refuses nonsense."""
    tracked, fixed = _run(1.5, controller="smc"), _run(1.5, controller="smc", tau_rate=0.0)
    assert tracked["rms_load_error_m"] < 0.4 * fixed["rms_load_error_m"], (tracked, fixed)
    from crane_sc.core.control import ControllerError, FeedbackLaw
    law = FeedbackLaw("smc", P, LIM, 0.01)
    law.set_drive_time_constants(1.0, 0.001)                 # far outside: held at 4 x and 0.25 x the model's
    assert law.drive_time_constants == pytest.approx((4.0 * P.tau_s, 0.25 * P.tau_l))
    with pytest.raises(ControllerError):
        law._smc.set_time_constants(float("nan"), 0.02)
    lqr = FeedbackLaw("lqr", P, LIM, 0.01)
    lqr.set_drive_time_constants(0.06, 0.04)                 # the LQR keeps the model's (insensitive)
    assert lqr.drive_time_constants == (P.tau_s, P.tau_l)
