"""``crane-sc compare``: servo-constraints against flatness and ZV / ZVD input shaping, with and without feedback.

Writes compare.md (markdown table), compare.json, compare.csv and the plots compare_tracking.png,
compare_effort.png and compare_runs.png (load paths of the first scenario without feedback) to --out-dir.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys

import numpy as np

from ..analysis import compare
from ..analysis.plots import plot_runs, pyplot
from .common import CLIError, ensure_dir, json_clean, positive, time_step

#: (row key, scale, title, log colour scale) of the heatmap panels
TRACKING = (("path_err_rms", 1e3, "RMS path error |z - z_d(t)| in mm", True),
            ("path_dev_max", 1e3, "max deviation from the geometric path in mm", True),
            ("residual_swing", 1.0, "residual swing in deg", True),
            ("completion", 1.0, "done (1 cm, 0.5 deg) at t in s", False))
EFFORT = (("peak_u_s", 1.0, "peak trolley command in m/s", False),
          ("peak_u_l", 1.0, "peak hoist command in m/s", False),
          ("tv_u_s", 1.0, "total variation of u_s in m/s", True),
          ("violations", 1.0, "limit violations (samples)", False))


def _names(text: str, allowed, what: str) -> tuple:
    items = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [x for x in items if x not in allowed]
    if bad or not items:
        raise CLIError(f"unknown {what} {bad or text!r}; choose from {', '.join(allowed)}")
    return items


def add_parser(sub) -> None:
    ap = sub.add_parser("compare", help="compare servo-constraints with flatness and ZV/ZVD input shaping",
                        description=compare.__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small subset on trajectory 1 (10 runs, for tests)")
    ap.add_argument("--scenarios", help=f"comma-separated subset of {', '.join(compare.SCENARIOS)}")
    ap.add_argument("--conditions", help=f"comma-separated subset of {', '.join(compare.CONDITIONS)}")
    ap.add_argument("--methods", help=f"comma-separated subset of {', '.join(compare.METHODS)}")
    ap.add_argument("--feedback", help=f"comma-separated subset of {', '.join(compare.FEEDBACK)}")
    ap.add_argument("--estimator", choices=("ukf", "truth"), default=None,  # (--crane bridge: truth by default)
                    help="state the feedback sees: the UKF (default) or the true state (to separate estimator "
                         "and controller effects)")
    ap.add_argument("--crane", choices=("lab", "bridge"), default="lab",
                    help="lab: the methods on the paper's crane (default); bridge: the spatial bridge crane's "
                         "servo-constraints against one planar controller per axis (--quick: the fast move, nominal)")
    ap.add_argument("--jobs", type=int, default=0, help="worker processes (default: up to 2)")
    ap.add_argument("--dt", type=time_step, default=0.01, help="control period in s, in (0, 1] (default %(default)s)")
    ap.add_argument("--settle", type=positive, default=5.0,
                    help="time simulated after each method's own end of motion in s (default %(default)s)")
    ap.add_argument("--no-plots", action="store_true", help="tables only")
    r = ap.add_argument_group("--robustness: both cranes under mismatch and wind (crane_sc.analysis.robustness)")
    r.add_argument("--robustness", action="store_true",
                   help="ZV, ZVD, flatness, SC, SC+LQR and SMC (on the UKF and on the true state) on the lab and the "
                        "industrial crane: nominal, drives x0.5 / x1.5, load -+30 %%, wind without and with the swing "
                        "sensor; writes robustness.md/.json/.png (--conditions then names these conditions)")
    r.add_argument("--cranes", help="comma-separated subset of lab, industrial (--robustness)")
    r.add_argument("--seeds", type=int, default=6, help="wind seeds per wind condition (--robustness; default "
                   "%(default)s)")
    ap.add_argument("--out-dir", default="results/compare", help="folder for the outputs (default %(default)s)")
    ap.set_defaults(run=run)


def select_cases(args) -> list:
    cases = compare.default_cases(args.quick)
    filters = (("scenario", args.scenarios, compare.SCENARIOS), ("condition", args.conditions, compare.CONDITIONS),
               ("method", args.methods, compare.METHODS), ("feedback", args.feedback, compare.FEEDBACK))
    for attr, text, allowed in filters:
        if text:
            keep = _names(text, tuple(allowed), attr)
            cases = [c for c in cases if getattr(c, attr) in keep]
    if not cases:
        raise CLIError("the selection leaves no case to run")
    return cases


def _heatmaps(rows, panels, path: str, title: str) -> None:
    import matplotlib.colors as mcolors

    plt = pyplot()

    cols = list(dict.fromkeys((r["scenario"], r["condition"]) for r in rows))
    lines = list(dict.fromkeys((r["method"], r["feedback"]) for r in rows))
    fig, axes = plt.subplots(2, 2, figsize=(2 * (2.0 + 0.6 * len(cols)), 2 * (1.6 + 0.28 * len(lines))))
    for ax, (key, scale, name, log) in zip(axes.flat, panels):
        grid = np.full((len(lines), len(cols)), np.nan)
        for r in rows:
            grid[lines.index((r["method"], r["feedback"])), cols.index((r["scenario"], r["condition"]))] = \
                r[key] * scale
        finite = grid[np.isfinite(grid)]
        norm = None
        if log and finite.size and finite.max() > 0:
            lo = max(finite[finite > 0].min() if np.any(finite > 0) else 1e-3, finite.max() * 1e-4)
            norm = mcolors.LogNorm(vmin=lo, vmax=finite.max())
            grid_plot = np.where(np.isnan(grid), np.nan, np.maximum(grid, lo))
        else:
            grid_plot = grid
        ax.imshow(np.ma.masked_invalid(grid_plot), aspect="auto", cmap="viridis_r", norm=norm)
        for (i, j), v in np.ndenumerate(grid):
            ax.text(j, i, "-" if not math.isfinite(v) else f"{v:.3g}", ha="center", va="center", fontsize=6,
                    color="k" if math.isfinite(v) else "r")
        ax.set_xticks(range(len(cols)), [f"{s}\n{c}" for s, c in cols], fontsize=6, rotation=90)
        ax.set_yticks(range(len(lines)), [f"{m}+{f}" for m, f in lines], fontsize=7)
        ax.set_title(name, fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plotted_cases(cases) -> list:
    """The cases of compare_runs.png: the first scenario and condition without feedback (all of its cases if it
    has none without)."""
    first = (cases[0].scenario, cases[0].condition)
    same = [c for c in cases if (c.scenario, c.condition) == first]
    return [c for c in same if c.feedback == "none"] or same


def _run_plot(rows, path: str) -> None:
    """compare_runs.png from the rows that hold their run (run_comparison's ``keep``: the plotted_cases)."""
    first = (rows[0]["scenario"], rows[0]["condition"])
    runs = {f"{r['method']}+{r['feedback']}": r["run"] for r in rows if "run" in r}
    if runs:
        plot_runs(runs, path, f"{first[0]}, {first[1]}: servo-constraints vs flatness vs input shaping")


def write_rows(rows, out: str) -> None:
    keys = [k for k in rows[0] if k != "run"]
    with open(os.path.join(out, "compare.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    clean = [json_clean({k: v for k, v in r.items() if k != "run"}) for r in rows]
    with open(os.path.join(out, "compare.json"), "w") as fh:
        json.dump({"scenarios": compare.SCENARIOS, "conditions": {k: dict(tau_factor=f, gust=g) for k, (f, g) in
                                                                  compare.CONDITIONS.items()},
                   "rows": clean}, fh, indent=1)
    with open(os.path.join(out, "compare.md"), "w") as fh:
        fh.write(compare.markdown_table(rows) + "\n")


def run(args) -> int:
    if getattr(args, "crane", "lab") == "bridge":
        from . import bridge
        return bridge.run_compare(args)
    args.estimator = args.estimator or "ukf"
    if args.robustness:
        from . import robustness
        return robustness.run(args)
    cases = select_cases(args)
    if args.jobs < 0:
        raise CLIError("--jobs must be >= 0")
    out = ensure_dir(args.out_dir)
    print(f"crane-sc compare: {len(cases)} runs", file=sys.stderr)
    keep = () if args.no_plots else set(plotted_cases(cases))
    rows = compare.run_comparison(cases, args.jobs or None, args.dt, args.settle, estimator=args.estimator,
                                  keep=keep)
    write_rows(rows, out)
    if not args.no_plots:
        _heatmaps(rows, TRACKING, os.path.join(out, "compare_tracking.png"), "tracking and swing")
        _heatmaps(rows, EFFORT, os.path.join(out, "compare_effort.png"), "command effort and limits")
        _run_plot(rows, os.path.join(out, "compare_runs.png"))
    print(compare.markdown_table(rows))
    failed = [r for r in rows if r["error"]]
    for r in failed:
        print(f"failed: {r['scenario']} {r['condition']} {r['method']}+{r['feedback']}: {r['error']}",
              file=sys.stderr)
    print(f"wrote {os.path.join(out, 'compare')}.md/.json/.csv" + ("" if args.no_plots else " and plots"),
          file=sys.stderr)
    return 0
