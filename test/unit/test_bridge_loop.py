"""Issue 15: the simulated bridge crane, the spatial LQR, feasibility in space, the closed loop against one planar
controller per axis (the industrial practice) on a diagonal move with hoisting, and ``--crane bridge`` of the CLI."""
import csv
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from crane_sc.analysis.bridge_loop import run_bridge_loop
from crane_sc.cli.bridge import COMPARE_SCENARIOS, compare_rows
from crane_sc.core.bridge import (BridgeLimits, BridgeParams, bridge_min_transition_time, check_bridge_trajectory,
                                  line3)
from crane_sc.core.bridge.control import BridgeLQR, bridge_weights, linearize_bridge_rest
from crane_sc.core.bridge.model import projected_angles
from crane_sc.core.control.lqr import Deviations, linearize_rest, lqr_gain
from crane_sc.core.feasibility import InfeasibleTrajectoryError
from crane_sim.bridge_plant import BridgePlant, BridgePlantConfig
from crane_sim.plant import PlantError

B = BridgeParams()
EXE = shutil.which("crane-sc", path=os.path.dirname(sys.executable))


def run(*args, timeout=120):
    assert EXE, "crane-sc is not installed next to this Python"
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=timeout)

FAST = line3(*COMPARE_SCENARIOS["fast"])


def test_the_simulated_bridge_crane_hangs_swings_and_stops_at_its_ends():
    plant = BridgePlant(BridgePlantConfig())
    m = plant.reset((10.0, 5.0, 4.0, 0.0, 0.0))
    assert m.rope_force == pytest.approx(B.load_mass * B.g) and m.swing is None
    for _ in range(100):
        m = plant.step((0.0, 0.0, 0.0))
    assert plant.load_position() == pytest.approx((10.0, 5.0, 4.0))
    # a small swing in the y-z plane: the pendulum's period 2 pi sqrt(l / g), the x-z plane untouched
    plant.reset((10.0, 5.0, 4.0, 0.0, 0.02))
    phi_y = [plant.true_state[1][4]] + [plant.step((0.0, 0.0, 0.0)) and plant.true_state[1][4] for _ in range(800)]
    ups = [k for k in range(1, len(phi_y)) if phi_y[k - 1] < 0.0 <= phi_y[k]]
    period = (ups[-1] - ups[0]) * 0.01 / (len(ups) - 1)
    assert period == pytest.approx(2 * math.pi * math.sqrt(4.0 / B.g), rel=2e-3)
    assert max(abs(plant.true_state[1][3]), abs(plant.true_state[2][3])) < 1e-12
    # the girder's end stop: the trolley stops there while its drive pushes into it
    plant.reset((10.0, 19.9, 4.0, 0.0, 0.0))
    for _ in range(100):
        plant.step((0.0, 0.5, 0.0))
    t, y, v = plant.true_state
    assert y[1] == 20.0 and v[1] == 0.0
    with pytest.raises(PlantError):
        plant.reset((10.0, 25.0, 4.0, 0.0, 0.0))
    with pytest.raises(PlantError):
        plant.step((0.0, float("nan"), 0.0))
    with pytest.raises(PlantError):
        BridgePlantConfig(accel_limits=(1.0, 0.0, 1.0))


def test_the_spatial_lqr_is_the_planar_one_per_axis_at_rest():
    """At rest the spatial linearisation (complex step of the model) splits into the planar crane per axis and the
    hoist; with the same intents (Deviations) the spatial gain is the planar gain of each axis."""
    for l in (2.0, 7.5, 18.0):
        A, Bm = linearize_bridge_rest(l, B)
        K = lqr_gain(A, Bm, *bridge_weights(Deviations(), l))
        for axis, (i_s, i_phi, i_u) in {"x": (0, 3, 0), "y": (1, 4, 1)}.items():
            p2 = B.planar(axis)
            A2, B2 = linearize_rest(l, p2)
            idx = [i_s, 2, i_phi, 5 + i_s, 7, 5 + i_phi]
            np.testing.assert_allclose(A[np.ix_(idx, idx)], A2, atol=1e-12)
            np.testing.assert_allclose(Bm[np.ix_(idx, [i_u, 2])], B2, atol=1e-12)
            K2 = lqr_gain(A2, B2, *Deviations().weights(l))
            np.testing.assert_allclose(K[np.ix_([i_u], idx)], K2[[0]], rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(K[1, [0, 3, 5, 8]], 0.0, atol=1e-8)   # the trolley ignores the bridge axis
    lqr = BridgeLQR(B, 0.01, velocity_limits=(1.0, 1.0, 1.0), accel_limits=(2.0, 2.0, 2.0))
    lqr.reset()
    u = lqr.command((1.0, 0, 5, 0, 0), (0,) * 5, (0, 0, 5, 0, 0), (0,) * 5, (0.0, 0.0, 0.0))
    assert u[0] == pytest.approx(-0.02) and abs(u[1]) < 1e-9   # 1 m off: the rate limit 2 m/s^2 x 10 ms
    with pytest.raises(ValueError):
        lqr.command((float("nan"), 0, 5, 0, 0), (0,) * 5, (0, 0, 5, 0, 0), (0,) * 5, (0.0, 0.0, 0.0))


def test_projected_angles_are_the_encoders_of_each_axis():
    y, v = (0.0, 0.0, 5.0, 0.2, 0.1), (0.0, 0.0, 0.0, 0.3, -0.2)
    (tx, ty), (dtx, dty) = projected_angles(y, v)
    assert tx == pytest.approx(0.2) and ty == pytest.approx(math.atan2(math.sin(0.1), math.cos(0.2) * math.cos(0.1)))
    h = 1e-7
    y2 = (0.0, 0.0, 5.0, 0.2 + h * 0.3, 0.1 - h * 0.2)
    assert (projected_angles(y2, v)[0][1] - ty) / h == pytest.approx(dty, rel=1e-5)
    assert dtx == pytest.approx(0.3)


def test_feasibility_in_space_and_the_shortest_time():
    L = BridgeLimits()
    assert check_bridge_trajectory(FAST, B, L).ok
    rep = check_bridge_trajectory(line3((10.0, 4.0, 6.0), (14.0, 8.0, 3.0), 2.0), B, L)
    assert not rep.ok and {"u_x", "u_y", "u_l", "phi_x"} <= {v.quantity for v in rep.violations}
    tf, rep = bridge_min_transition_time(lambda tf: line3((10.0, 4.0, 6.0), (14.0, 8.0, 3.0), tf), B, L)
    assert rep.ok and 4.0 < tf < 5.0 and not check_bridge_trajectory(
        line3((10.0, 4.0, 6.0), (14.0, 8.0, 3.0), tf - 0.1), B, L).ok
    with pytest.raises(InfeasibleTrajectoryError, match="s_x"):
        bridge_min_transition_time(lambda tf: line3((10.0, 4.0, 5.0), (43.0, 6.0, 4.0), tf), B, L)
    with pytest.raises(InfeasibleTrajectoryError, match="below the trolley"):
        check_bridge_trajectory(line3((10.0, 4.0, 1.0), (12.0, 4.0, -1.0), 6.0), B, L)


def test_spatial_servo_constraints_beat_one_planar_controller_per_axis_on_a_fast_diagonal_hoist():
    """The issue's comparison (README table): a diagonal move with hoisting, 13 % above the shortest feasible
    time. Measured: SC+LQR 1.7 mm (nominal) / 3.2 mm (drives 50 % slow) of path error against 53 / 52 mm for the
    two planar controllers with their LQR; residual swing 0.026 / 0.045 deg against 0.092 / 0.103 deg."""
    rows, _ = compare_rows({"fast": COMPARE_SCENARIOS["fast"]})
    by = {(r["condition"], r["controller"]): r for r in rows}
    for cond in ("nominal", "drives x1.5"):
        sc, axes = by[(cond, "sc+lqr")], by[(cond, "axes+lqr")]
        assert sc["path_error_max_m"] < 5e-3 and axes["path_error_max_m"] > 10 * sc["path_error_max_m"]
        assert sc["residual_swing_deg"] < 0.06 and sc["residual_swing_deg"] < 0.7 * axes["residual_swing_deg"]
        assert sc["final_load_error_m"] < 1e-3
    # SMC per axis around the spatial solution holds the nominal crane (measured 8.9 mm, 0.078 deg)
    assert by[("nominal", "smc")]["path_error_max_m"] < 15e-3 and by[("nominal", "smc")]["residual_swing_deg"] < 0.15
    # the feedforward alone is exact on the model and the feedback pays for a drive mismatch
    assert by[("nominal", "sc")]["path_error_max_m"] < 0.5e-3
    assert by[("drives x1.5", "sc")]["path_error_max_m"] > 10 * by[("drives x1.5", "sc+lqr")]["path_error_max_m"]


def test_gc3_and_rc3_close_the_loop_alike():
    gc = run_bridge_loop(FAST, "sc+lqr", "gc3").metrics
    rc = run_bridge_loop(FAST, "sc+lqr", "rc3").metrics
    assert gc["path_error_max_m"] < 10e-3 and rc["path_error_max_m"] < 5e-3, (gc, rc)
    assert max(gc["residual_swing_deg"], rc["residual_swing_deg"]) < 0.1


def test_the_command_line_takes_the_bridge_crane(tmp_path):
    out = tmp_path / "ff.csv"
    r = run("feedforward", "--crane", "bridge", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4",
            "--tf", "6", "--formulation", "rc3", "--out", str(out))
    assert r.returncode == 0, r.stderr
    with open(out) as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:4] == ["t", "u_x", "u_y", "u_l"] and len(rows[0]) == 15 and len(rows) == 602
    last = np.array(rows[-1], dtype=float)
    assert last[4:7] == pytest.approx([13.0, 6.0, 4.0], abs=1e-6) and abs(last[14] - B.load_mass * B.g) < 1e-3
    r = run("simulate", "--crane", "bridge", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4",
            "--min-time", "--controller", "axes+lqr", "--tau-factor", "1.5", "--settle", "2", "--estimator", "truth",
            "--no-noise", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "bridge_axes-lqr.metrics.json").read_text())["metrics"]
    assert m["crane"] == "bridge" and m["final_load_error_m"] < 0.01 and m["tau_factor"] == 1.5
    assert {"residual_swing_deg", "path_error_max_m"} <= set(m) and m["estimator"] == "truth"
    r = run("simulate", "--crane", "bridge", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4",
            "--tf", "6", "--swing-sensor", "on", "--seed", "2", "--settle", "2", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    m = json.loads((tmp_path / "bridge_sc-lqr.metrics.json").read_text())["metrics"]
    assert m["estimator"] == "ukf" and m["swing_sensor"] and m["phi_estimate_after_deg"] < 0.05, m
    r = run("compare", "--crane", "bridge", "--quick", "--out-dir", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert len(json.loads((tmp_path / "compare_bridge.json").read_text())["rows"]) == 5
    assert (tmp_path / "compare_bridge.png").stat().st_size > 20000


def test_a_constant_push_leans_the_load_and_the_plant_refuses_garbage():
    """A steady horizontal force F on the load (crane_sim.bridge_plant's disturbance): the rope leans by
    atan(F / (m g)) towards it, on average over the swing it starts, and carries sqrt((m g)^2 + F^2)."""
    mg = B.load_mass * B.g
    push = (0.05 * mg, -0.03 * mg)
    plant = BridgePlant(BridgePlantConfig(disturbance=lambda t: push))
    plant.reset((10.0, 5.0, 4.0, 0.0, 0.0))
    angles, forces = [], []
    for _ in range(2000):   # 20 s, five swing periods
        plant.step((0.0, 0.0, 0.0))
        angles.append(plant.true_state[1][3:5])
        forces.append(plant.true_rope_force)
    r = plant.load_position()
    lean = np.mean(np.array(angles), axis=0)
    n = (math.tan(lean[0]), math.tan(lean[1]) / math.cos(lean[0]))
    assert n[0] == pytest.approx(0.05, rel=0.03) and n[1] == pytest.approx(-0.03, rel=0.03)
    assert np.mean(forces) == pytest.approx(math.hypot(mg, math.hypot(*push)), rel=2e-3)
    assert r[0] > 10.0 and r[1] < 5.0
    with pytest.raises(PlantError):
        BridgePlant(BridgePlantConfig(disturbance="strong wind"))


def test_the_offline_loop_and_the_parts_refuse_what_does_not_fit():
    from crane_sc.analysis.bridge_loop import noisy_plant
    from crane_sc.cli.common import CLIError, crane_from_args
    from crane_sc.core.params import ParameterError
    import argparse
    with pytest.raises(ValueError, match="period"):
        run_bridge_loop(FAST, "sc", plant=noisy_plant(B, 0.02))
    with pytest.raises(ValueError, match="t_settle"):
        run_bridge_loop(FAST, "sc", t_settle=0.001)
    with pytest.raises(ValueError, match="finite"):
        check_bridge_trajectory(type("Bad", (), {"tf": 1.0, "sample": lambda self, t: np.full((5, 3), np.nan)})(),
                                B, BridgeLimits())
    with pytest.raises(ParameterError):
        BridgeParams(tau_x=0.0)
    with pytest.raises(ParameterError):
        BridgeLimits(min_rope_force=float("nan"))
    lqr = BridgeLQR(B, 0.01)
    with pytest.raises(ValueError):
        lqr.command((1.0,), (0.0,) * 5, (0.0, 0.0, 5.0, 0.0, 0.0), (0.0,) * 5, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        BridgeLQR(B, 0.01, velocity_limits=(1.0, 0.0, 1.0))
    with pytest.raises(CLIError, match="bridge"):   # the commands without the bridge crane say so
        crane_from_args(argparse.Namespace(crane="bridge", rail=None))


@pytest.mark.parametrize("args,text", [
    (("feedforward", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4", "--tf", "6"), "bridge crane's"),
    (("feedforward", "--crane", "bridge", "--trajectory", "paper1"), "planar"),
    (("feedforward", "--crane", "bridge", "--trajectory", "line", "--p0", "10,5", "--pf", "13,4", "--tf", "6"),
     "X,Y,Z"),
    (("simulate", "--crane", "bridge", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4", "--tf", "6",
      "--controller", "flat"), "invalid choice"),
    (("simulate", "--crane", "bridge", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4", "--tf", "6",
      "--wind-mean", "5"), "wind"),
    (("simulate", "--trajectory", "paper1", "--controller", "axes"), "bridge crane's"),
    (("feedforward", "--crane", "bridge", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4", "--tf", "6",
      "--newton-max", "0"), "--newton-max"),
    (("compare", "--crane", "bridge", "--jobs", "2"), "planar cranes' comparison"),
])
def test_what_the_bridge_crane_does_not_have_yet_is_refused_clearly(args, text):
    r = run(*args)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    if text:
        assert text in r.stderr, r.stderr


def test_the_planar_goal_stays_planar():
    """X,Y,Z points are for --crane bridge only: crane_bringup's --goal is refused before anything starts."""
    exe = shutil.which("crane_bringup", path=os.path.dirname(sys.executable))
    r = subprocess.run([exe, "--goal", "10,4,5"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "X,Z" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_an_infeasible_bridge_move_is_refused(tmp_path):
    r = run("feedforward", "--crane", "bridge", "--trajectory", "line", "--p0", "10,4,5", "--pf", "13,6,4",
            "--tf", "1.5")
    assert r.returncode == 3 and "infeasible" in r.stderr


@pytest.mark.parametrize("swing_sensor,path_mm,resid_deg,est_deg", [(True, 3.0, 0.06, 0.03), (False, 15.0, 0.2, 0.12)])
def test_the_spatial_ukf_closes_the_loop_on_the_fast_diagonal_move(swing_sensor, path_mm, resid_deg, est_deg):
    """SC+LQR on the spatial UKF with the laboratory crane's sensors on each axis. Measured (seed 0): with the two
    rope-angle sensors 1.69 mm of path error and 0.013 deg of swing-estimate error at rest (on the true state
    1.66 mm); from the rope force alone 8.9 mm, 0.11 deg of residual swing, 0.076 deg of estimate error."""
    from crane_sc.analysis.bridge_loop import noisy_plant
    m = run_bridge_loop(FAST, "sc+lqr", plant=noisy_plant(B, 0.01), estimator="ukf", swing_sensor=swing_sensor).metrics
    assert m["path_error_max_m"] < path_mm * 1e-3 and m["residual_swing_deg"] < resid_deg, m
    assert m["phi_estimate_after_deg"] < est_deg and m["final_load_error_m"] < 5e-3, m


def test_the_spatial_ukf_tracks_drives_off_their_data_sheet():
    """Drives 50 % slower than the model: with their time constants tracked (the default, as the planar estimator
    node) the loop on the estimate is as good as on the true state (measured 3.44 mm against 3.19 mm; tau found
    to 0.2 %), without tracking 23 mm."""
    from crane_sc.analysis.bridge_loop import noisy_plant
    slow = noisy_plant(B.with_(tau_x=0.045, tau_y=0.045, tau_l=0.03), 0.01)
    m = run_bridge_loop(FAST, "sc+lqr", params=B, plant=slow, estimator="ukf", swing_sensor=True).metrics
    assert m["path_error_max_m"] < 5e-3 and m["residual_swing_deg"] < 0.07, m
    assert m["tau_estimate_s"] == pytest.approx([0.045, 0.045, 0.03], rel=0.02)
    off = run_bridge_loop(FAST, "sc+lqr", params=B, plant=slow, estimator="ukf", swing_sensor=True, tau_rate=0.0)
    assert off.metrics["path_error_max_m"] > 3 * m["path_error_max_m"] and "tau_estimate_s" not in off.metrics


def test_the_spatial_ukf_refuses_bad_input_and_keeps_its_estimate():
    from crane_estimator.bridge_ukf import BridgeSwingEstimator
    from crane_estimator.ukf import EstimatorError
    from crane_sc.core.bridge.records import BridgeMeasurement
    est = BridgeSwingEstimator(B, 0.01, swing_sensor=True)
    with pytest.raises(EstimatorError):
        est.predict((0.0, 0.0, 0.0))   # before reset
    est.reset((10.0, 5.0, 4.0, 0.0, 0.0))
    est.predict((0.1, 0.0, 0.0))
    good = BridgeMeasurement((10.0, 5.0), 4.0, (0.0, 0.0), 0.0, B.load_mass * B.g, (0.0, 0.0))
    est.update(good)
    before = est.y
    for bad in (BridgeMeasurement((float("nan"), 5.0), 4.0, (0.0, 0.0), 0.0, 126.5, (0.0, 0.0)),
                BridgeMeasurement((10.0, 5.0), 4.0, (0.0, 0.0), 0.0, 126.5, None)):
        with pytest.raises(EstimatorError):
            est.update(bad)
        assert est.y == before
    with pytest.raises(EstimatorError):
        est.predict((0.0, float("inf"), 0.0))


def test_one_rope_angle_encoder_per_direction_serves_the_filter_as_the_gimbal_does(monkeypatch):
    """The sensor kind ``projected`` (an encoder per direction: the rope's angle in each vertical plane, what the
    per-axis controllers read) differs from the Cardan angles off the axes; the filter's measurement model follows
    the kind, and on the fast move the loop is as good as with the gimbal (measured 1.69 mm, the swing estimate
    within 0.029 deg during the motion). A filter that took the encoders for a gimbal: 0.14 deg and 6.4 mm."""
    from crane_sc.analysis import bridge_loop
    from crane_sc.analysis.bridge_loop import noisy_plant
    from crane_sc.core.bridge.model import swing_reading
    y = (0.0, 0.0, 5.0, 0.2, 0.1)
    assert swing_reading(0.2, 0.1, "projected") == pytest.approx(projected_angles(y, (0.0,) * 5)[0])
    assert abs(swing_reading(0.2, 0.1, "projected")[1] - 0.1) > 1e-3   # off the axes the two kinds differ
    m = run_bridge_loop(FAST, "sc+lqr", plant=noisy_plant(B, 0.01, swing_kind="projected"), estimator="ukf",
                        swing_sensor=True).metrics
    assert m["path_error_max_m"] < 3e-3 and m["phi_estimate_max_deg"] < 0.05, m
    made = bridge_loop._estimator

    def as_gimbal(*args):
        est = made(*args)
        est.swing_kind = "cardan"
        return est
    monkeypatch.setattr(bridge_loop, "_estimator", as_gimbal)
    wrong = run_bridge_loop(FAST, "sc+lqr", plant=noisy_plant(B, 0.01, swing_kind="projected"), estimator="ukf",
                            swing_sensor=True).metrics
    assert wrong["phi_estimate_max_deg"] > 2 * m["phi_estimate_max_deg"], (wrong, m)
    with pytest.raises(PlantError):
        BridgePlantConfig(swing_kind="laser")
    with pytest.raises(ValueError):
        swing_reading(0.1, 0.1, "laser")
