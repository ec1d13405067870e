"""Issue 11, scale: the same estimator settings on the lab crane (12.9 kg) and the shipped industrial crane (5 t).

Reproduced first: with the estimator noise in absolute units sized for the lab load (1 N of rope-force noise, 0.05
m/s^2 of white drive acceleration), a 4 t load on a 12 m rope with 1 mm encoders ended a 20 m transfer with a
phantom swing of 0.24 deg in the estimate, and SC+LQR on that estimate ended 28 mm off the goal with 0.13 deg of
real swing, where the feedforward alone (SC) ends at 0.1 mm and 0.001 deg. Now the rope force's noise is a fraction
of m g, the drives' white acceleration is small and the filter estimates the mass ratio (crane_estimator.ukf): the
phantom swing is gone on both cranes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from crane_estimator.ukf import MeasurementNoise, ProcessNoise
from crane_sc.analysis.closed_loop import estimator_noise, lab_plant_config, run_closed_loop
from crane_sc.core.params import CraneParams, Limits, SensorNoise
from crane_sc.core.trajectory import line
from crane_sc.cranes import load_crane

#: 1 mm encoders, 5 mm/s velocities, an ideal load cell (the case of the issue)
ENCODERS_1MM = SensorNoise(s=1e-3, l=1e-3, ds=5e-3, dl=5e-3, rope_force=0.0, s_resolution=1e-3, l_resolution=1e-3,
                           rope_force_resolution=0.0)
#: the estimator settings of the issue's report, absolute and the lab's: white drive accelerations 0.05 m/s^2,
#: swing 0.002 rad/s^2 (= 0.024 m/s^2 on the load at 12 m); the lab sensors' noise (1 N on the load cell)
OLD_TUNING = ProcessNoise(drive_accel=(0.05, 0.05), load_accel=0.024)
OLD_NOISE = MeasurementNoise.from_sensors(SensorNoise())


def _transfer(mass, controller, process_noise=ProcessNoise(), noise=None):
    """A 20 m transfer in 20 s on a 12 m rope (the lab's drives, a wide rail) with 1 mm encoders; the estimator
    knows the sensors (``noise``: other settings)."""
    p = CraneParams(load_mass=mass)
    lim = Limits(l=(2.0, 20.0), s=(0.0, 40.0), ds=(-2.5, 2.5), dl=(-0.5, 0.5), accel=(1.0, 1.0))
    if noise is None:
        noise = MeasurementNoise(s=1e-3, l=1e-3, ds=5e-3, dl=5e-3,
                                 rope_force=estimator_noise(p, ENCODERS_1MM).rope_force)
    res = run_closed_loop(line((5.0, 12.0), (25.0, 12.0), 20.0), controller, "ukf", params=p, limits=lim,
                          plant_config=lab_plant_config(p, lim, sensors=ENCODERS_1MM), t_settle=15.0,
                          measurement_noise=noise, process_noise=process_noise)
    end = res.t > res.t[-1] - 5.0
    phantom = float(np.degrees(np.abs(res.y_hat[end, 2] - res.y[end, 2]).max()))
    return res.metrics, phantom


def test_the_absolute_lab_tuning_left_a_phantom_swing_at_4_t():
    """Reproduces the report: the lab's absolute noise settings at 4 t. Measured 0.24 deg and 28 mm with the filter
    of then; with today's (its mass-ratio state, crane_estimator.ukf) still 0.14 deg and 1.9 mm against 0.13 mm
    for the feedforward alone: the drives' white acceleration is the cause."""
    m_sc, _ = _transfer(4000.0, "sc", OLD_TUNING, OLD_NOISE)
    m, phantom = _transfer(4000.0, "sc+lqr", OLD_TUNING, OLD_NOISE)
    assert phantom > 0.1 and m["final_load_error_m"] > 10 * m_sc["final_load_error_m"], (phantom, m)


@pytest.mark.parametrize("mass", [12.9, 4000.0])
def test_no_phantom_swing_and_the_feedback_does_not_spoil_the_feedforward(mass):
    """Measured: phantom 0.004-0.005 deg for both masses (the same numbers: the settings scale), SC 0.13 mm /
    0.0007 deg, SC+LQR 0.01 mm / 0.0011 deg, SMC 0.02 mm / 0.0030 deg."""
    m_sc, ph_sc = _transfer(mass, "sc")
    assert ph_sc < 0.05
    for controller in ("sc+lqr", "smc"):
        m, phantom = _transfer(mass, controller)
        assert phantom < 0.05, (controller, phantom)
        # no worse than the feedforward alone, up to 10 % or (SC is exact here) 0.5 mm and 0.005 deg
        assert m["final_load_error_m"] <= max(1.1 * m_sc["final_load_error_m"], 5e-4), (controller, m)
        assert m["residual_swing_deg"] <= max(1.1 * m_sc["residual_swing_deg"], 0.005), (controller, m)


def test_the_settings_scale_with_the_load():
    """12.9 kg and 4 t give the same closed loop: every noise setting is relative to the load or physical."""
    a, pa = _transfer(12.9, "sc+lqr")
    b, pb = _transfer(4000.0, "sc+lqr")
    assert pa == pytest.approx(pb, rel=1e-3, abs=1e-4)
    assert a["final_load_error_m"] == pytest.approx(b["final_load_error_m"], rel=1e-2, abs=1e-6)


def test_the_industrial_crane_file_is_a_complete_crane():
    """config/industrial_crane.yaml: a 5 t crane of 40 m rail and 2-20 m rope, slower drives than the lab's, its
    load cell's noise a fraction of m g, and every value a node or the offline loop can use."""
    lab, ind = load_crane("lab"), load_crane("industrial")
    assert ind.name == "industrial" and ind.params.load_mass == 5000.0 and ind.params.tau_s > 5 * lab.params.tau_s
    assert ind.limits.s[1] - ind.limits.s[0] >= 39.0 and ind.limits.l == (2.0, 20.0)
    weight = ind.params.load_mass * ind.params.g
    assert ind.measurement_noise.rope_force == pytest.approx(0.001 * weight)
    assert ind.sensors.rope_force == 50.0 and ind.sensors.s == 1e-3
    assert lab.measurement_noise.rope_force == pytest.approx(estimator_noise(lab.params).rope_force)
    assert math.isclose(lab.params.load_mass, 12.9) and lab.start == (15.0, 4.0)


@pytest.mark.parametrize("mass_factor", [0.7, 1.3])
def test_a_load_mass_off_the_model_leaves_the_swing_estimate_right(mass_factor):
    """Issue 11, model mismatch: the industrial crane with a load 30 % lighter or heavier than crane.load_mass
    (offline: no weighing). A filter with the mass fixed explained the force offset by a swing (measured 6.7 deg
    RMS swing-estimate error at 3 % off, 12 deg at 10 %); its mass ratio takes it now (measured 0.004-0.006 deg)."""
    from crane_sc.core.feasibility import min_transition_time

    crane = load_crane("industrial")
    make = lambda tf: line((10.0, 10.0), (12.0, 10.0), tf)  # noqa: E731
    tf, _ = min_transition_time(make, crane.params, crane.limits, 0.01)
    plant = lab_plant_config(crane.params, crane.limits, mass_factor=mass_factor, sensors=crane.sensors, seed=1)
    runs = {c: run_closed_loop(make(tf), c, "ukf", params=crane.params, limits=crane.limits, plant_config=plant,
                               t_settle=5.0, measurement_noise=crane.measurement_noise,
                               process_noise=crane.process_noise, lqr=crane.lqr) for c in ("sc", "sc+lqr")}
    for c, res in runs.items():
        assert res.metrics["phi_estimate_rms_deg"] < 0.05, (c, res.metrics["phi_estimate_rms_deg"])
    sc, lqr = runs["sc"].metrics, runs["sc+lqr"].metrics
    assert lqr["final_load_error_m"] <= max(1.1 * sc["final_load_error_m"], 5e-3), (sc, lqr)
