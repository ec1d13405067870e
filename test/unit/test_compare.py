"""The comparison of servo-constraints with flatness and ZV / ZVD shaping (crane_sc.analysis.compare, crane-sc
compare) and ``crane-sc plot``.

Runs without feedback use the true state (the estimate would be unused); everything is seeded.
"""
import csv
import json
import math

import numpy as np
import pytest

from crane_sc.analysis import compare
from crane_sc.analysis.closed_loop import LoopResult, run_closed_loop
from crane_sc.cli.main import main
from crane_sc.cli.simulate import write_run
from crane_sc.core.shaping import pendulum_period
from crane_sc.core.solvers import SolverError
from crane_sc.core.trajectory import paper_trajectory


@pytest.fixture(scope="module")
def rows():
    cases = [compare.Case(s, "nominal", m, "none") for s in ("paper1", "rope10") for m in ("gc3", "zv", "zvd")]
    return {(r["scenario"], r["method"]): r for r in compare.run_comparison(cases, jobs=1, quiet=True)}


def test_each_method_is_judged_on_its_own_motion(rows):
    r = rows["paper1", "zv"]
    # the shaper is designed for the mean rope length 5.5 m: T/2 = 2.35 s longer than tf = 10 s
    assert r["extension"] == pytest.approx(0.5 * pendulum_period(5.5)) and r["motion_end"] == pytest.approx(
        10.0 + r["extension"])
    assert rows["paper1", "zvd"]["extension"] == pytest.approx(2 * r["extension"])
    assert rows["paper1", "gc3"]["motion_end"] == 10.0 and rows["paper1", "gc3"]["extension"] == 0.0


def test_where_each_method_wins(rows):
    sc, zv, zvd = rows["paper1", "gc3"], rows["paper1", "zv"], rows["paper1", "zvd"]
    # paper1 lowers the load from 4 to 7 m while travelling: servo-constraints follow the path (measured 1.1 mm
    # from the path, 0.009 deg residual swing); a fixed-period shaper leaves the load swinging (measured ZV
    # 0.86 deg, ZVD 0.27 deg) and 10-14 cm off the path
    assert sc["path_dev_max"] < 3e-3 and sc["residual_swing"] < 0.05
    assert zv["residual_swing"] > 0.5 and zvd["residual_swing"] > 0.1 and zvd["path_dev_max"] > 0.05
    assert math.isnan(zv["completion"]) and sc["completion"] < 10.0  # SC is done before tf (8.8 s)
    # pure travel on a fixed 10 m rope is the shapers' home ground: no residual swing either (measured 0.001 /
    # 0.000 deg), ZVD within 6 mm of the path, but later: ZVD done at 14.1 s against 9.1 s
    sc10, zv10, zvd10 = rows["rope10", "gc3"], rows["rope10", "zv"], rows["rope10", "zvd"]
    assert zv10["residual_swing"] < 0.01 and zvd10["residual_swing"] < 0.01
    assert zvd10["path_dev_max"] < 0.01 and zvd10["completion"] > sc10["completion"] + 3.0
    # shaping lowers the command peak and its variation (convex combination of the unshaped command)
    assert zvd10["peak_u_s"] < 0.9 * sc10["peak_u_s"] and zvd10["tv_u_s"] < sc10["tv_u_s"]
    for r in rows.values():
        assert r["violations"] == 0 and not r["error"]


def test_path_deviation_of_known_points():
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    pts = np.array([[0.5, 0.2], [1.3, 0.5], [-1.0, 0.0], [0.9, 0.05]])
    assert np.allclose(compare.path_deviation(pts, poly), [0.2, 0.3, 1.0, 0.05])


def test_markdown_table_and_failed_rows(monkeypatch):
    class Broken:
        dt = 0.01
        running = False

        def start(self, t0, ref0):
            raise SolverError("no feedforward today")

    monkeypatch.setattr(compare, "make_stream", lambda *a: Broken())
    row = compare.run_case(compare.Case("paper1", "nominal", "gc3", "none"))
    assert "no feedforward today" in row["error"] and math.isnan(row["path_err_max"])
    table = compare.markdown_table([row]).splitlines()
    assert len(table) == 3 and table[2].count("| FAIL ") == 10 and "| 10.0 |" in table[2]
    assert table[0].startswith("| scenario | condition | method | feedback |")


def test_default_set_covers_the_brief():
    cases = compare.default_cases()
    assert {c.method for c in cases} == set(compare.METHODS)
    assert {c.condition for c in cases} == set(compare.CONDITIONS)
    assert {c.scenario for c in cases} == set(compare.SCENARIOS)
    assert {c.feedback for c in cases} == set(compare.FEEDBACK)
    assert len(cases) == len(set(cases)) < 200  # ~80 s on two cores
    tf = compare.scenario_trajectory("fast")[0].tf
    assert 4.5 < tf < 0.6 * 10.0  # the minimum-time paper1 (5.1 s)


def test_cli_compare_quick_subset(tmp_path, capsys):
    out = tmp_path / "cmp"
    # quick subset restricted to two methods: nominal x (none, lqr) and slow-drives x lqr = 6 runs
    assert main(["compare", "--quick", "--methods", "gc3,zvd", "--jobs", "1", "--out-dir", str(out)]) == 0
    progress = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("[")]
    assert len(progress) == 6 and progress[-1].startswith("[  6/6] paper1 slow-drives zvd+lqr: path ")
    table = (out / "compare.md").read_text().splitlines()
    assert len(table) == 2 + 6
    data = json.loads((out / "compare.json").read_text())
    assert {r["method"] for r in data["rows"]} == {"gc3", "zvd"} and data["conditions"]["slow-drives"]["tau_factor"] == 1.5
    with open(out / "compare.csv") as fh:
        assert len(list(csv.DictReader(fh))) == 6
    for name in ("compare_tracking.png", "compare_effort.png", "compare_runs.png"):
        assert (out / name).stat().st_size > 20_000
    assert main(["compare", "--quick", "--methods", "gc5"]) == 2


def test_cli_plot_from_a_simulate_csv(tmp_path, capsys):
    res = run_closed_loop(paper_trajectory("paper1", 6.0), "sc", "truth", t_settle=1.0)
    write_run(res, str(tmp_path), "run")
    png = tmp_path / "fig.png"
    assert main(["plot", str(tmp_path / "run.csv"), str(tmp_path / "run.csv"), "--out", str(png)]) == 0
    assert png.stat().st_size > 30_000
    assert main(["plot", str(tmp_path / "run.csv")]) == 0 and (tmp_path / "run.png").exists()
    bad = tmp_path / "bad.csv"
    with open(bad, "w") as fh:
        fh.write("t,u_s,u_l\n0,0,0\n0.01,0,0\n")
    capsys.readouterr()
    assert main(["plot", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "lacks the column(s) zd_x, zd_z" in err and "expected t, zd_x" in err
    assert main(["plot", str(tmp_path / "missing.csv")]) == 2
    assert set(LoopResult.COLUMNS) >= {"zd_x", "s_hat", "u_l"}
