"""Closed loop offline (Sect. 5-6): GC3 feedforward + LQR/SMC + UKF on the noisy simulated crane.

Conditions: nominal model (the plant has the controller's parameters), lab sensor noise (encoders 0.5 mm,
load cell 1 N, see closed_loop.LAB_SENSORS), drive limits of Table 2, UKF in the loop, seed 0.
"""
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from crane_sc.analysis.closed_loop import lab_plant_config, run_closed_loop, run_swing_damping
from crane_sc.core.params import CraneParams
from crane_sc.core.trajectory import paper_trajectory


@pytest.fixture(scope="module")
def runs():
    out = {}
    for tr in ("paper1", "paper2", "paper3"):
        err = 0.5 if tr == "paper2" else 0.0
        for c in ("sc", "sc+lqr", "smc"):
            out[tr, c] = run_closed_loop(paper_trajectory(tr), c, "ukf", initial_trolley_error=err)
    return out


def test_nominal_tracking_is_millimetres(runs):
    # measured max load error: paper1 SC 1.5, SC+LQR 1.8, SMC 4.0 mm; paper3 SC 4.9, SC+LQR 3.0, SMC 5.6 mm
    for tr in ("paper1", "paper3"):
        for c in ("sc", "sc+lqr", "smc"):
            m = runs[tr, c].metrics
            assert m["max_load_error_m"] < 8e-3, (tr, c)
            assert m["residual_swing_deg"] < 0.1 and m["limit_violations"] == {}
            assert np.all(np.isfinite(runs[tr, c].u))
    assert runs["paper1", "sc+lqr"].metrics["max_load_error_m"] < 3e-3


def test_sc_plus_lqr_tracks_the_semicircle_best(runs):
    # the paper's finding for trajectory 3 (measured 3.0 mm against 4.9 mm for SC and 5.6 mm for SMC)
    e = {c: runs["paper3", c].metrics["rms_load_error_m"] for c in ("sc", "sc+lqr", "smc")}
    assert e["sc+lqr"] < 0.8 * e["sc"] and e["sc+lqr"] < 0.8 * e["smc"]


def test_feedback_removes_the_initial_trolley_error_that_sc_keeps(runs):
    assert runs["paper2", "sc"].metrics["final_load_error_m"] > 0.45
    for c in ("sc+lqr", "smc"):
        assert runs["paper2", c].metrics["final_load_error_m"] < 0.05  # measured 28 mm (LQR), 4 mm (SMC)
    # LQR removes the error faster (smaller RMS along the path), SMC swings less (as in Fig. 7)
    lqr, smc = runs["paper2", "sc+lqr"].metrics, runs["paper2", "smc"].metrics
    assert lqr["rms_load_error_m"] < smc["rms_load_error_m"]
    assert smc["peak_swing_deg"] < lqr["peak_swing_deg"]


def test_ukf_estimate_in_the_loop(runs):
    for key, r in runs.items():
        assert r.metrics["phi_estimate_rms_deg"] < 0.1, key  # measured 0.01-0.03 deg


def test_swing_damping_fig4():
    free, lqr, smc = (run_swing_damping(c, "ukf").metrics for c in ("free", "lqr", "smc"))
    assert 4.9 < free["swing_at_switch_on_deg"] < 5.5  # the paper's 5.2 deg
    assert math.isnan(free["time_to_0.1deg_s"]) and free["residual_swing_deg"] > 4.9
    # measured: LQR below 0.5 deg after 10.4 s, SMC after 2.3 s
    assert lqr["time_to_0.5deg_s"] < 15.0 and smc["time_to_0.5deg_s"] < 4.0
    assert smc["time_to_0.5deg_s"] < 0.5 * lqr["time_to_0.5deg_s"]


def test_feedback_rejects_an_actuator_mismatch_with_true_state():
    # true time constants 1.5 x the model's: LQR on the true state shrinks the error SC alone leaves
    cfg = lab_plant_config(CraneParams(tau_s=0.045, tau_l=0.03))
    sc = run_closed_loop(paper_trajectory("paper1"), "sc", "truth", plant_config=cfg).metrics
    lqr = run_closed_loop(paper_trajectory("paper1"), "sc+lqr", "truth", plant_config=cfg).metrics
    assert sc["max_load_error_m"] > 0.01 and lqr["max_load_error_m"] < 0.3 * sc["max_load_error_m"]


def test_simulate_cli_writes_csv_metrics_and_plot(tmp_path):
    exe = shutil.which("crane-sc", path=os.path.dirname(sys.executable))
    r = subprocess.run([exe, "simulate", "--loop", "paper", "--trajectory", "paper3", "--controller", "smc",
                        "--out-dir", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "load error along the path" in r.stdout
    m = json.loads((tmp_path / "paper3_smc_paper.metrics.json").read_text())
    assert m["meta"]["controller"] == "smc" and m["meta"]["loop"] == "paper" and m["metrics"]["max_load_error_m"] < 0.01
    assert (tmp_path / "paper3_smc_paper.png").stat().st_size > 10000
    header = (tmp_path / "paper3_smc_paper.csv").read_text().splitlines()[0]
    assert header.startswith("t,zd_x,zd_z,z_x,z_z")
    r = subprocess.run([exe, "simulate", "--loop", "paper", "--experiment", "swing-damping", "--controller", "sc+lqr",
                        "--out-dir", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
