"""The installed ``crane-sc`` tool: CSV output, refusal of infeasible input, clear errors, Fig. 2 and 3."""
import csv
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

BIN = os.path.dirname(sys.executable)
EXE = shutil.which("crane-sc", path=BIN)


def run(*args, timeout=120, cwd=None):
    assert EXE, f"crane-sc is not installed in {BIN}"
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd)


def test_feedforward_csv(tmp_path):
    out = tmp_path / "ff.csv"
    r = run("feedforward", "--trajectory", "paper1", "--formulation", "rc3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    with open(out) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "u_s", "u_l", "s", "l", "phi", "ds", "dl", "dphi", "rope_force"]
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (1001, 10)
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(10.0)
    assert data[-1, 3:5] == pytest.approx([11.0, 7.0], abs=1e-6)
    assert data[:, 9].min() > 100.0  # rope force in N, ~m g = 126.5 N


def test_feedforward_flat_and_line_to_stdout():
    r = run("feedforward", "--trajectory", "line", "--p0", "12,4", "--pf", "13,5", "--tf", "6",
            "--formulation", "flat", "--dt", "0.05")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1 + 121 and lines[0].startswith("t,u_s")


def test_min_time_option_picks_a_feasible_tf():
    r = run("feedforward", "--trajectory", "line", "--p0", "15,4", "--pf", "11,7", "--min-time",
            "--formulation", "flat")
    assert r.returncode == 0, r.stderr
    tf = float(r.stdout.strip().splitlines()[-1].split(",")[0])
    assert 3.0 < tf < 10.0


def test_infeasible_trajectory_is_refused_with_the_report():
    r = run("feedforward", "--trajectory", "paper1", "--rail", "0,13")
    assert r.returncode == 3
    assert "s = 15 m" in r.stderr and "Traceback" not in r.stderr
    r = run("feedforward", "--trajectory", "paper1", "--rail", "0,13", "--no-check", "--dt", "0.1")
    assert r.returncode == 0


@pytest.mark.parametrize("args", [
    ("feedforward", "--trajectory", "line", "--p0", "1,2"),
    ("feedforward", "--trajectory", "line", "--p0", "1,x", "--pf", "2,3", "--tf", "3"),
    ("feedforward", "--dt", "-1"),
    ("feedforward", "--trajectory", "semicircle", "--p0", "9,4", "--radius", "1", "--tf", "nan"),
    ("feedforward", "--formulation", "gc4"),
    ("feedforward", "--trajectory", "paper1", "--p0", "1,2"),
    ("feedforward", "--newton-max", "0"),
])
def test_bad_arguments_give_a_clear_error(args):
    r = run(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and "error" in r.stderr


@pytest.mark.parametrize("args, text", [
    (("feedforward", "--dt", "10"), "step size in (0, 1] s"),
    (("feedforward", "--trajectory", "paper1", "--out", "/nonexistent/dir/f.csv"),
     "cannot write /nonexistent/dir/f.csv: No such file or directory"),
    (("simulate", "--trajectory", "paper1", "--out-dir", "/proc/x"), "cannot create the output directory /proc/x"),
    (("simulate", "--crane", "/nonexistent.yaml"), "--crane /nonexistent.yaml: crane file /nonexistent.yaml not found"),
])
def test_bad_steps_and_output_paths_give_a_clear_error(args, text):
    """Issue 10, case 14: these gave tracebacks."""
    r = run(*args)
    assert r.returncode == 2 and text in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_an_infeasible_report_names_the_slack_rope_and_no_nan():
    """Issue 10, case 14: a too fast line was reported as 's = nan m ... by inf m' for every quantity."""
    r = run("feedforward", "--trajectory", "line", "--p0", "15,4", "--pf", "11,7", "--tf", "0.5")
    assert r.returncode == 3 and "Traceback" not in r.stderr
    assert "nan" not in r.stderr and "inf m" not in r.stderr and "rope_force = -" in r.stderr, r.stderr


def test_gc5_on_trajectory_3_fails_cleanly():
    r = run("feedforward", "--trajectory", "paper3", "--formulation", "gc5")
    assert r.returncode == 4 and "hoisting" in r.stderr and "Traceback" not in r.stderr


def test_reproduce_fig2_and_fig3(tmp_path):
    r = run("reproduce", "fig2", "--out-dir", str(tmp_path), "--quiet", timeout=300)
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "fig2.json").read_text())["rows"]
    assert len(rows) == 4 * 2 * 7 and (tmp_path / "fig2.png").stat().st_size > 10000
    gc3 = {r["dt"]: r["e_max"] for r in rows if r["formulation"] == "gc3" and r["newton_max"] == 1}
    assert 1.2e-3 < gc3[0.01] < 1.7e-3 and gc3[0.0005] < 1e-4
    assert "GC3 i=1" in r.stdout
    r = run("reproduce", "fig3", "--out-dir", str(tmp_path), timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "fig3.json").read_text())
    for f in ("gc3", "rc3"):
        assert abs(summary["formulations"][f]["first_last_ratio"] - 1.0) < 0.01  # no drift over 300 s


def test_simulate_takes_the_industrial_crane(tmp_path):
    """Issue 11: ``--crane industrial`` runs the offline loop (the graph's objects) with the 5 t crane's node
    parameters, sensors and estimator noise from config/industrial_crane.yaml."""
    r = run("simulate", "--crane", "industrial", "--trajectory", "line", "--p0", "10,10", "--pf", "12,10",
            "--min-time", "--settle", "5", "--seed", "3", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "line_sc-lqr.metrics.json").read_text())
    assert res["meta"]["crane"] == "industrial" and res["meta"]["seed"] == 3
    m = res["metrics"]
    assert m["final_load_error_m"] < 0.01 and not m["limit_violations"] and m["peak_command_m_s"][0] <= 0.5, m


def test_simulate_with_wind_reports_the_disturbance_force(tmp_path):
    """Issue 11: --wind-mean, --wind-turbulence, --gust, --drag-area put wind on the simulated load (crane_sim.wind);
    the metrics carry the true disturbance force and the run's wind settings."""
    r = run("simulate", "--crane", "industrial", "--trajectory", "line", "--p0", "10,10", "--pf", "12,10",
            "--min-time", "--settle", "5", "--wind-mean", "8", "--wind-turbulence", "0.15", "--gust", "4",
            "--drag-area", "2", "--loop", "paper", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "disturbance force on the load (true)" in r.stdout
    res = json.loads((tmp_path / "line_sc-lqr_paper.metrics.json").read_text())
    drag = 0.5 * 1.225 * 2.0 * 64.0
    assert 0.7 * drag < res["metrics"]["disturbance_mean_n"] < 1.3 * drag, res["metrics"]
    assert res["meta"]["wind_mean"] == 8.0 and res["meta"]["gust"] == 4.0
    bad = run("simulate", "--wind-turbulence", "-1", "--out-dir", str(tmp_path))
    assert bad.returncode == 2 and "turbulence" in bad.stderr and "Traceback" not in bad.stderr
