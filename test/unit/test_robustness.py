"""Issue 11, shown: ``crane-sc compare --robustness`` - the methods on both cranes under mismatch and wind, several
wind seeds summarised by median and range (crane_sc.analysis.robustness). A small subset here; the README's table is
the full run."""
from __future__ import annotations

import json
import math

from crane_sc.analysis import robustness as rb
from crane_sc.cli.main import main


def test_the_cases_cover_both_cranes_every_condition_and_every_row():
    cases = rb.robust_cases(seeds=6)
    assert {c.crane for c in cases} == {"lab", "industrial"}
    windy = [c for c in cases if c.condition.startswith("wind")]
    assert {c.seed for c in windy} == set(range(1, 7))
    assert {c.seed for c in cases if not c.condition.startswith("wind")} == {1}
    per = len(rb.ROBUST_ROWS)
    assert len(cases) == 2 * (5 + 2 * 6) * per
    assert {(c.method, c.feedback, c.estimator) for c in cases} == set(rb.ROBUST_ROWS)


def test_a_swing_sensor_holds_the_lab_load_closer_to_the_goal_under_wind_and_seeds_are_summarised():
    """Lab crane, 5 m/s with 15 % turbulence: SC+LQR on the UKF holds the load 22-39 mm (seeds 1, 2) off the goal
    without the swing sensor (the lean unestimated), 2-5 mm with it (measured); the summary gives the median and
    the range of the two seeds, and the table names every row."""
    rows_ = (("gc3", "lqr", "ukf"),)
    cases = rb.robust_cases(("lab",), ("wind+sensor",), seeds=2, rows=rows_)
    cases += [c for c in rb.robust_cases(("lab",), ("wind",), seeds=1, rows=rows_)]
    rows = rb.run_robustness(cases, jobs=1, quiet=True)
    assert not [r for r in rows if r["error"]]
    summary = {(e["condition"], rb.row_name(e)): e for e in rb.summarise(rows)}
    plain, sensed = summary[("wind", "SC+LQR (UKF)")], summary[("wind+sensor", "SC+LQR (UKF)")]
    assert sensed["seeds"] == 2 and plain["seeds"] == 1
    med, lo, hi = sensed["final_mean_err"]
    assert lo < hi and lo <= med <= hi and hi < 0.01 and plain["final_mean_err"][1] > 0.015
    assert sensed["phi_est_rms"][2] < 0.05 < plain["phi_est_rms"][1]
    est, true = sensed["force_est_mean"][0], sensed["force_true_mean"][0]
    assert abs(est - true) < 0.2 * true and plain["force_est_mean"] is None
    table = rb.robust_markdown(list(summary.values()))
    assert "| lab | wind+sensor | SC+LQR (UKF) | 2 |" in table and "| lab | wind | SC+LQR (UKF) | 1 |" in table


def test_cli_compare_robustness_writes_the_table_and_refuses_unknown_names(tmp_path, capsys, monkeypatch):
    out = tmp_path / "rob"
    rows = (("zvd", "none", None), ("gc3", "smc", "truth"))   # two of the rows (the suite's time)
    monkeypatch.setattr(rb, "ROBUST_ROWS", rows)
    monkeypatch.setattr(rb.robust_cases, "__defaults__", rb.robust_cases.__defaults__[:-1] + (rows,))
    assert main(["compare", "--robustness", "--cranes", "lab", "--conditions", "nominal", "--seeds", "1",
                 "--jobs", "1", "--out-dir", str(out)]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert len(doc["rows"]) == 2 and (out / "robustness.png").stat().st_size > 10_000
    assert all(not r["error"] and math.isfinite(r["path_err_rms"]) for r in doc["rows"])
    table = (out / "robustness.md").read_text()
    assert "| lab | nominal | SMC (true state) | 1 |" in table and "| lab | nominal | ZVD | 1 |" in table
    assert main(["compare", "--robustness", "--cranes", "moon"]) == 2
    assert "unknown crane" in capsys.readouterr().err
    assert main(["compare", "--robustness", "--conditions", "gust"]) == 2
