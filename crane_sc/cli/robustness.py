"""``crane-sc compare --robustness``: the methods on both cranes under mismatch and wind (robustness.md/.json/.png).

The runs and the table are crane_sc.analysis.robustness; this module selects the cases from the arguments, writes
the files and draws the figure: per crane, the median path error and residual swing of each row under each
condition, with the range over the seeds.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

from ..analysis import robustness as rb
from ..analysis.plots import pyplot
from .common import CLIError, ensure_dir, json_clean
from .compare import _names as compare_names


def _names(text, allowed, what: str) -> tuple:
    """The comma-separated ``text`` checked against ``allowed`` (crane_sc.cli.compare), all of them if empty."""
    return compare_names(text, tuple(allowed), what) if text else tuple(allowed)


def select(args) -> list:
    if not 1 <= args.seeds <= 100:
        raise CLIError(f"--seeds must be in [1, 100], got {args.seeds}")
    cranes = _names(args.cranes, rb.ROBUST_SCENARIOS, "crane")
    conditions = _names(args.conditions, rb.ROBUST_CONDITIONS, "condition")
    return rb.robust_cases(cranes, conditions, args.seeds)


#: (metric, scale, axis label, floor of the log axis: smaller values are drawn at it) of the figure's rows
_PANELS = (("path_err_rms", 1e3, "path error RMS [mm]", 1e-2), ("final_mean_err", 1e3, "held off the goal [mm]", 1e-2),
           ("residual_swing", 1.0, "residual swing [deg]", 1e-3))


def plot(summary, path: str) -> None:
    plt = pyplot()
    cranes = list(dict.fromkeys(e["crane"] for e in summary))
    conds = list(dict.fromkeys(e["condition"] for e in summary))
    names = list(dict.fromkeys(rb.row_name(e) for e in summary))
    fig, axes = plt.subplots(len(_PANELS), len(cranes), figsize=(6.5 * len(cranes), 2.6 * len(_PANELS)),
                             squeeze=False)
    width = 0.8 / len(names)
    colours = plt.get_cmap("tab10")
    for j, crane in enumerate(cranes):
        for i, (key, scale, label, floor) in enumerate(_PANELS):
            ax = axes[i][j]
            for k, name in enumerate(names):
                med, err = [], [[], []]
                for c in conds:
                    e = next((e for e in summary if e["crane"] == crane and e["condition"] == c
                              and rb.row_name(e) == name), None)
                    v = None if e is None else e[key]
                    m = np.nan if v is None else max(v[0] * scale, floor)
                    med.append(m)
                    err[0].append(0.0 if v is None else m - max(v[1] * scale, floor))
                    err[1].append(0.0 if v is None else max(v[2] * scale, floor) - m)
                x = np.arange(len(conds)) + (k - 0.5 * (len(names) - 1)) * width
                ax.bar(x, med, width, yerr=err, color=colours(k % 10), label=name, error_kw=dict(lw=0.6))
            ax.set_yscale("log")
            ax.set_ylim(bottom=floor)
            ax.set_xticks(range(len(conds)), conds, fontsize=7)
            ax.set_ylabel(label, fontsize=8)
            if i == 0:
                ax.set_title(f"{crane}: {rb.ROBUST_SCENARIOS[crane]}", fontsize=8)
    axes[0][0].legend(fontsize=6, ncol=2)
    fig.suptitle("median over the seeds, bars: range (wind: 5 m/s + 15 % turbulence)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args) -> int:
    cases = select(args)
    out = ensure_dir(args.out_dir)
    print(f"crane-sc compare --robustness: {len(cases)} runs", file=sys.stderr)
    rows = rb.run_robustness(cases, args.jobs or None)
    summary = rb.summarise(rows)
    table = rb.robust_markdown(summary)
    with open(os.path.join(out, "robustness.json"), "w") as fh:
        json.dump({"scenarios": rb.ROBUST_SCENARIOS, "conditions": {
            k: dict(tau_factor=t, mass_factor=m, wind=w, swing_sensor=s)
            for k, (t, m, w, s) in rb.ROBUST_CONDITIONS.items()}, "wind": dict(mean=rb.WIND_MEAN,
                                                                                 turbulence=rb.WIND_TURBULENCE),
            "rows": [json_clean(r) for r in rows], "summary": [json_clean(e) for e in summary]}, fh, indent=1)
    with open(os.path.join(out, "robustness.md"), "w") as fh:
        fh.write(table + "\n")
    if not args.no_plots:
        plot(summary, os.path.join(out, "robustness.png"))
    print(table)
    for case, r in zip(cases, rows):
        if r["error"]:
            print(f"failed: {case.label}: {r['error']}", file=sys.stderr)
    print(f"wrote {os.path.join(out, 'robustness')}.md/.json" + ("" if args.no_plots else "/.png"), file=sys.stderr)
    return 0
