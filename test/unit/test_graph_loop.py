"""crane_sc.analysis.graph_loop and `crane-sc simulate` (its default loop, ``--loop graph``): the node graph's
objects offline, from a crane's params file (no ROS)."""
import json
import os

import pytest

from crane_sc.analysis.graph_loop import run_graph_loop
from crane_sc.cli.main import main
from crane_sc.core.trajectory import line, paper_trajectory
from crane_sc.nodes.reference_planner import PlanRefused

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))   # (test/unit/ -> the checkout)
LAB = os.path.join(ROOT, "config", "crane_sc.yaml")
INDUSTRIAL = os.path.join(ROOT, "config", "industrial_crane.yaml")


def test_the_industrial_crane_from_its_file_with_drives_off_their_data_sheet():
    traj = line((20.0, 10.0), (17.0, 9.0), 20.0)
    res = run_graph_loop(traj, INDUSTRIAL, sim={"plant.tau_s": 0.3, "plant.tau_l": 0.225, "noise_seed": 2},
                         t_settle=3.0)
    m = res.metrics
    print(f"\ngraph loop industrial, drives x1.5: max {1e3 * m['max_load_error_m']:.2f} mm, residual swing "
          f"{m['residual_swing_deg']:.3f} deg")
    assert res.meta["outcomes"][-1][1] == "finished", res.meta
    assert m["max_load_error_m"] < 0.02 and m["residual_swing_deg"] < 0.1


def test_a_crane_that_is_not_where_the_plan_starts_is_refused_as_the_graph_refuses_it(tmp_path, capsys):
    # the trolley stands 0.5 m from where paper2 starts (the paper's loop lets the feedback pull it onto the plan;
    # the graph's controller does not start tracking from there, as ~/enable refuses it)
    with pytest.raises(PlanRefused, match="refuses to track: inconsistent state: trolley position is \\+0.50"):
        run_graph_loop(paper_trajectory("paper2"), LAB, initial_trolley_error=0.5, t_settle=0.5)
    assert main(["simulate", "--trajectory", "paper2", "--initial-trolley-error", "0.5",
                 "--out-dir", str(tmp_path)]) == 2
    assert "the graph refuses it" in capsys.readouterr().err


def test_simulate_graph_cli(tmp_path, capsys):
    """The lab crane from its file through the CLI: trajectory 3 with SMC (the node graph in sim time and
    test_embedded run trajectory 1 through the same objects)."""
    rc = main(["simulate", "--trajectory", "paper3", "--controller", "smc", "--settle", "1",
               "--out-dir", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "plan 1 finished" in out, out
    with open(tmp_path / "paper3_smc.metrics.json") as fh:
        doc = json.load(fh)
    assert doc["meta"]["loop"] == "graph" and doc["meta"]["mode"] == "smc" and doc["metrics"]["max_load_error_m"] < 0.01
    for args, what in ((["--estimator", "truth"], "--estimator truth (the graph estimates)"),
                       (["--experiment", "swing-damping"], "--experiment swing-damping")):
        assert main(["simulate", *args, "--out-dir", str(tmp_path)]) == 2
        assert f"{what} needs --loop paper" in capsys.readouterr().err
