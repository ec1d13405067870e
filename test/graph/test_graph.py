"""The whole graph through crane_bringup, as five processes or as one (crane_graph, issue 12): paper trajectory 1 in
sim time, the industrial crane, wind, an external driver, and clean stops."""
import json
import os
import re
import signal
import time

import numpy as np
import pytest

from crane_sc.bringup.recorder import CSV_COLUMNS
from crane_sc.registry import NODE_NAMES
from ros_harness import bringup_cmd


@pytest.fixture
def bringup(launcher):  # noqa: F811
    """start(args, deadline_s): crane_bringup in its own process group with a hard deadline (ros_harness.Process);
    whatever still runs is stopped after the test."""
    return lambda args, deadline_s=120.0: launcher.spawn(bringup_cmd(args), deadline_s)


def alive(pid: int) -> bool:
    """True if ``pid`` still runs one of our nodes (a reused pid running something else does not count)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            cmd = fh.read().decode(errors="replace")
    except OSError:
        return False
    return "crane_sc" in cmd or "crane_sim" in cmd or "crane_estimator" in cmd


def started_pids(b):
    m = b.wait_line(r"crane_bringup: started (.*); params", 60.0)
    assert m, b.output
    return {name: int(pid) for name, pid in re.findall(r"(\w+) \((\d+)\)", m.group(1))}


@pytest.mark.parametrize("mode", [[], ["--one-process"]], ids=["processes", "one-process"])
def test_graph_tracks_paper1_in_sim_time_with_one_command_per_period(bringup, tmp_path, mode):
    """Five processes, or the five nodes in one crane_graph process (issue 12): the same result."""
    t0 = time.monotonic()
    b = bringup(["--sim-time", "--trajectory", "paper1", "--controller", "sc+lqr", "--settle", "2",
                 "--out-dir", str(tmp_path), "--no-plot", "--deadline", "100", *mode])
    code = b.wait(110.0)
    wall = time.monotonic() - t0
    assert code == 0, b.output
    res = json.loads((tmp_path / "graph_paper1_sc-lqr.json").read_text())
    m, timing = res["metrics"], res["metrics"]["timing"]
    print(f"\ngraph (sim time): max {1e3 * m['max_load_error_m']:.2f} mm, RMS {1e3 * m['rms_load_error_m']:.2f} mm; "
          f"{res['metrics']['node_counters']}; recorder {timing['commands']} commands in {timing['periods_judged']} "
          f"of {timing['periods']} periods; latency {timing['latency_joint_states_to_command_ms']}; {wall:.1f} s")
    # Measured: graph 1.5-2.8 mm max, 1.0-1.4 mm RMS over 8 runs. The offline loop (the same objects in one
    # process, run_closed_loop(paper1, 'sc+lqr', 'ukf', schedule=True)) gives 1.9-4.1 mm max, 0.9-2.0 mm RMS over
    # sensor-noise seeds 0-5; the graph's noise realisation relative to the motion differs from run to run
    # (the motion starts at another sim time), so the bound is the offline spread plus margin: 5 mm / 2.5 mm.
    # A feedforward applied one period late gives about 12 mm (test_solvers, zero-order hold alignment).
    assert m["max_load_error_m"] < 5e-3 and m["rms_load_error_m"] < 2.5e-3, m
    assert m["residual_swing_deg"] < 0.1 and not m["limit_violations"]
    # One command per period, no gaps, from the nodes' own counters over the run: the simulator stepped only on
    # a new command (no lockstep timeout), the controller answered every estimate exactly once, never stopped.
    sim, ctl = res["metrics"]["node_counters"]["crane_sim"], res["metrics"]["node_counters"]["feedback_controller"]
    assert sim["missed_steps"] == 0 and sim["commands_received"] == sim["steps"] >= 1200, sim
    # (a status may be built while one estimate waits for its feedforward: the counts differ by at most one)
    assert abs(ctl["commands"] - ctl["estimates"]) <= 1 and ctl["estimates"] >= 1200, ctl
    assert ctl["unanswered"] == 0, ctl
    assert ctl["watchdog_trips"] == 0 and ctl["dropped"] == 0 and ctl["ramp_commands"] == 0, ctl
    # The recorder's view (commands matched to estimates by DDS publish times) agrees; as an observer it may lose
    # a sample when it lags (keep-last writers, depth 10 = 100 ms of sim time, which runs faster than real time):
    # it lost 0 % on a quiet machine and 9 % of the estimates once with two busy loops competing for both cores,
    # while the nodes' counters were perfect. So 85 % judged, and 1 % of those may look unanswered.
    # (its window opens with the first estimate it records after the acceptance: 1194 periods seen once under load,
    # while the nodes counted 1233 steps, asserted above)
    assert timing["periods"] >= 1180 and timing["periods_judged"] >= 0.85 * timing["periods"], timing
    assert timing["extra_commands"] == 0, timing
    assert timing["missed_cycles"] <= 0.01 * timing["periods_judged"], timing
    assert res["exit_codes"] == {name: 0 for name in res["pids"]}, res["exit_codes"]
    assert set(res["pids"]) == ({"crane_graph"} if mode else set(NODE_NAMES)), res["pids"]
    assert not [n for n, pid in res["pids"].items() if alive(pid)], "node processes left behind"
    rows = np.loadtxt(tmp_path / "graph_paper1_sc-lqr.csv", delimiter=",", skiprows=1)
    assert np.all(np.diff(rows[:, 0]) > 0.0) and rows[0, 0] <= 0.0 and rows[-1, 0] > 11.5, "motion + 2 s settle"


def test_ctrl_c_stops_every_process(bringup, tmp_path):
    b = bringup(["--sim-time", "--out-dir", str(tmp_path), "--no-plot", "--deadline", "60"], deadline_s=90.0)
    pids = started_pids(b)
    assert set(pids) == {"trajectory_generator", "sc_feedforward", "feedback_controller", "swing_estimator",
                         "crane_sim"}
    assert b.wait_line(r"graph ready", 60.0), b.output
    os.kill(b.proc.pid, signal.SIGINT)     # Ctrl-C to the bringup only (not to its children's groups)
    assert b.wait(30.0) == 130, b.output
    assert "FAILED: interrupted" in b.output
    assert not [n for n, pid in pids.items() if alive(pid)], "node processes left behind"


def test_a_dying_node_fails_the_run_and_the_rest_is_stopped(bringup, tmp_path):
    b = bringup(["--sim-time", "--out-dir", str(tmp_path), "--no-plot", "--deadline", "60"], deadline_s=90.0)
    pids = started_pids(b)
    assert b.wait_line(r"accepted", 60.0), b.output
    os.kill(pids["swing_estimator"], signal.SIGKILL)
    assert b.wait(30.0) == 1, b.output
    assert "node died: swing_estimator (exit code -9)" in b.output
    assert not [n for n, pid in pids.items() if alive(pid)], "node processes left behind"


@pytest.mark.parametrize("args, text", [
    (["--rate-hz", "0"], "the control rate must be in [1, 1000] Hz"),
    (["--params-file", "/nonexistent.yaml"], "--params-file /nonexistent.yaml: no such file"),
    (["--crane", "moon"], "--crane 'moon': choose from lab, industrial"),
    (["--crane", "industrial", "--params-file", "x.yaml"], "--crane and --params-file: give one of them"),
    (["-p", "garbage"], "expected NODE:NAME:=VALUE"),
    (["-p", "crane_sim:rate_hz:=50.0", "--without", "crane_sim"], "crane_sim is not started"),
    (["--duration", "-1"], "expected a positive time in s"),
    (["--out-dir", "/proc/x"], "--out-dir /proc/x"),
])
def test_bad_bringup_arguments_are_refused_before_any_node_starts(args, text, capsys):
    """Issue 10, case 14: these gave tracebacks, started nodes that died with an rcl traceback, were silently
    ignored or reported ok."""
    from crane_sc.bringup.graph import main

    with pytest.raises(SystemExit) as exc:
        main(args)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and text in err and "Traceback" not in err, err


def test_the_graph_runs_next_to_an_external_driver_and_judges_its_own_accuracy(bringup, launcher, tmp_path):
    """Issue 10, cases 1 and 15: ``--without crane_sim`` leaves the driver to someone else (here a crane_sim of
    our own, the sim-time clock source; the other nodes in one crane_graph process, issue 12), and a run whose
    load error exceeds ``--max-error`` fails with the reason (the demo's bound is 10 mm; 0.1 mm here, which no run
    meets; a 2 m move of the load)."""
    from crane_sc.bringup.processes import params_file

    sim = launcher.start("crane_sim.node", ["--params-file", str(params_file()), "-p",
                                            "crane_sim:sim_time.publish_clock:=true"], deadline_s=150.0)
    b = bringup(["--sim-time", "--without", "crane_sim", "--max-error", "0.0001", "--settle", "1", "--goal", "13,4",
                 "--out-dir", str(tmp_path), "--no-plot", "--deadline", "100", "--one-process"])
    code = b.wait(110.0)
    sim.stop()
    assert code == 1, b.output
    assert "crane_sim (" not in b.output.split("crane_bringup: started")[1].split("\n")[0], b.output
    m = re.search(r"FAILED: the largest load error along the path, ([\d.]+) mm, exceeds the bound of 0.1 mm",
                  b.output)
    assert m and 0.1 < float(m.group(1)) < 5.0, b.output
    (path,) = tmp_path.glob("graph_*.json")
    res = json.loads(path.read_text())
    assert not res["ok"] and set(res["pids"]) == {"crane_graph"}
    assert "--without crane_sim" in (tmp_path / "logs" / "crane_graph.log").read_text().splitlines()[0]


def test_the_industrial_crane_runs_as_the_graph(bringup, tmp_path):
    """Issue 11: the shipped 5 t crane (config/industrial_crane.yaml: slower drives, 10 m rope, 1 mm sensors, a 100
    kN load pin) runs as the node graph from its file alone: a 3 m move of the load, tracked within 15 mm (measured
    2.1-9.2 mm over five runs: the noise realisation relative to the motion differs from run to run), and the
    estimator weighs the 5 t load at rest (its model's mass: nothing to change). (In one process: cheaper.)"""
    b = bringup(["--crane", "industrial", "--sim-time", "--goal", "13,10", "--controller", "sc+lqr", "--settle", "2",
                 "--out-dir", str(tmp_path), "--no-plot", "--deadline", "150", "--one-process"], deadline_s=170.0)
    assert b.wait(170.0) == 0, b.output
    (path,) = tmp_path.glob("graph_*.json")
    res = json.loads(path.read_text())
    m = res["metrics"]
    print(f"\nindustrial crane graph: max {1e3 * m['max_load_error_m']:.2f} mm, final "
          f"{1e3 * m['final_load_error_m']:.2f} mm, residual swing {m['residual_swing_deg']:.3f} deg")
    assert "industrial_crane.yaml" in b.output
    assert m["max_load_error_m"] < 0.015 and m["residual_swing_deg"] < 0.1 and not m["limit_violations"], m
    est = m["node_counters"]["swing_estimator"]
    assert est["weighings"] == 0 and est["overloads"] == 0 and est["rope_force_implausible"] == 0, est


def _merge(doc: dict, node: str, values: dict) -> None:
    """Set the dotted parameter names ``values`` in ``node``'s section of the parameters file ``doc``."""
    section = doc.setdefault(node, {}).setdefault("ros__parameters", {})
    for name, value in values.items():
        *path, key = name.split(".")
        d = section
        for p in path:
            d = d.setdefault(p, {})
        d[key] = value


def test_under_wind_the_graph_holds_the_load_on_the_path_with_a_swing_sensor(bringup, tmp_path):
    """Issue 11: trajectory 1 as the node graph under 10 m/s of wind with 15 % turbulence (3 N on the lab load, a
    lean of 1.4 deg): crane_sim publishes the swing sensor's joint, the estimator fuses it and estimates the force
    (/crane/disturbance_estimate), the controller (LQR weights from deviations, as outdoors) holds the leaned load
    on the path with integral action. The turbulence swings the 12.9 kg load about that point (offline, seeds 1-3:
    50-110 mm at the end of the motion), so the plan's outcome is judged with a goal tolerance of 0.25 m and the
    test takes the load's mean horizontal error over the last 6 s of the settle, which the turbulence still moves by
    some centimetres: offline (seeds 1-3, over 9 s) 9-22 mm, 140-450 mm without the disturbance estimate; the graph
    (wind seed 1) 20-27 mm over 9 s in 5 runs, 7-26 mm over 5 s; bound 40 mm. Every estimate of the run reached the controller with its
    disturbance estimate."""
    import yaml

    from crane_sc.bringup.processes import params_file
    doc = yaml.safe_load(params_file().read_text())
    _merge(doc, "crane_sim", {"swing_sensor": True, "wind.enabled": True, "wind.mean": 10.0,
                              "wind.turbulence": 0.15, "wind.seed": 1})
    _merge(doc, "swing_estimator", {"swing_sensor": True, "disturbance.lean_std": 0.02})
    _merge(doc, "feedback_controller", {"integral.gain": 0.1, "lqr.weights": "deviations"})
    _merge(doc, "trajectory_generator", {"planning.goal_tolerance": 0.25})
    path = tmp_path / "windy.yaml"
    path.write_text(yaml.safe_dump(doc))
    b = bringup(["--params-file", str(path), "--sim-time", "--trajectory", "paper1", "--controller", "sc+lqr",
                 "--settle", "7", "--out-dir", str(tmp_path), "--no-plot", "--deadline", "150", "--one-process"],
                deadline_s=170.0)
    assert b.wait(170.0) == 0, b.output
    res = json.loads((tmp_path / "graph_paper1_sc-lqr.json").read_text())
    m = res["metrics"]
    ctl = m["node_counters"]["feedback_controller"]
    est = m["node_counters"]["swing_estimator"]
    print(f"\nwindy graph: final {1e3 * m['final_load_error_m']:.2f} mm, max {1e3 * m['max_load_error_m']:.1f} mm, "
          f"residual swing {m['residual_swing_deg']:.2f} deg; {ctl['disturbance_estimates']} disturbance estimates")
    rows = np.loadtxt(tmp_path / "graph_paper1_sc-lqr.csv", delimiter=",", skiprows=1)
    col = {n: i for i, n in enumerate(CSV_COLUMNS)}
    last = rows[:, 0] >= rows[-1, 0] - 6.0   # the settle after the motion (7 s): about one swing period
    err = rows[last, col["z_x"]] - rows[last, col["zd_x"]]
    print(f"horizontal load error over the last 6 s: mean {1e3 * err.mean():+.1f} mm, RMS "
          f"{1e3 * np.sqrt(np.mean(err ** 2)):.1f} mm")
    assert abs(err.mean()) < 0.04 and not m["limit_violations"], m
    assert est["swing_readings"] >= 1500 and est["swing_missing"] == 0 and est["swing_invalid"] == 0, est
    assert ctl["disturbance_estimates"] >= 1500 and ctl["disturbance_stale"] == 0, ctl
    assert ctl["watchdog_trips"] == 0 and ctl["ramp_commands"] == 0, ctl
