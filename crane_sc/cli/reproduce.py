"""``crane-sc reproduce FIG``: the paper's figures, recomputed (tables, JSON and PNG plots)."""
from __future__ import annotations

import json
import os
import sys

from ..analysis import accuracy
from ..core.params import CraneParams
from .common import ensure_dir

FIGURES = {}


def figure(name):
    def deco(fn):
        FIGURES[name] = fn
        return fn
    return deco


def add_parser(sub) -> None:
    ap = sub.add_parser("reproduce", help="reproduce a figure of the paper (fig2, fig3, ...)")
    ap.add_argument("figure", choices=sorted(FIGURES) or None)
    ap.add_argument("--out-dir", default="results", help="folder for JSON and PNG files (default %(default)s)")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    ap.set_defaults(run=lambda args: FIGURES[args.figure](args))


def progress_printer(quiet: bool):
    if quiet:
        return None

    def show(done, total, what):
        print(f"\r[{done:3d}/{total}] {what:<40}", end="" if done < total else "\n", file=sys.stderr, flush=True)
    return show


@figure("fig2")
def fig2(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = accuracy.emax_sweep(progress=progress_printer(args.quiet))
    dts = accuracy.FIG2_DTS
    print("e_max (Eq. 54) in m/s versus step size, trajectory 1; DIV = refused as diverged")
    print(f"{'formulation':<12}" + "".join(f"{dt * 1e3:>10g}ms" for dt in dts))
    series = {}
    for r in rows:
        series.setdefault((r["formulation"], r["newton_max"]), []).append(r)
    for (f, nm), rs in series.items():
        cells = "".join(f"{r['e_max']:>12.3e}" if r["e_max"] is not None else f"{'DIV':>12}" for r in rs)
        print(f"{f.upper() + (' i<=10' if nm > 1 else ' i=1'):<12}{cells}")
    out = ensure_dir(args.out_dir)
    with open(os.path.join(out, "fig2.json"), "w") as fh:
        json.dump({"trajectory": "paper1", "rows": rows}, fh, indent=1)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for (f, nm), rs in series.items():
        pts = [(r["dt"], r["e_max"]) for r in rs if r["e_max"] is not None]
        ax.loglog([p[0] * 1e3 for p in pts], [p[1] for p in pts], marker="o" if nm == 1 else "x",
                  linestyle="-" if nm == 1 else "--", label=f"{f.upper()} $i_{{max}}$={nm}")
    ax.set_xlabel("step size $\\Delta t$ in ms")
    ax.set_ylabel("$e_{max}$ in m/s")
    ax.set_title("Fig. 2: servo-constraints vs. flatness, trajectory 1")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig2.png"), dpi=120)
    print(f"wrote {os.path.join(out, 'fig2.json')} and fig2.png")
    return 0


@figure("fig3")
def fig3(args) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = accuracy.drift_study(CraneParams())
    out = ensure_dir(args.out_dir)
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    summary = {"tf": res["tf"], "formulations": {}}
    print(f"Fig. 3: trajectory 1 driven back and forth for {res['tf']:g} s at dt = 10 ms")
    for f, d in res["formulations"].items():
        ax.semilogy(d["t"], d["e"] + 1e-12, label=f.upper(), lw=0.8)
        summary["formulations"][f] = {k: d[k] for k in ("segment_emax", "position_residual_max", "first_last_ratio")}
        se = d["segment_emax"]
        print(f"  {f.upper()}: e_max first cycle {max(se[:2]):.3e} m/s, last cycle {max(se[-2:]):.3e} m/s "
              f"(ratio {d['first_last_ratio']:.4f}); max |h(y) - z_d| = {d['position_residual_max']:.2e} m")
    ax.set_xlabel("t in s")
    ax.set_ylabel("e(t) in m/s")
    ax.set_title("Fig. 3: no drift of the servo-constraint error over time")
    ax.legend()
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "fig3.png"), dpi=120)
    with open(os.path.join(out, "fig3.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    print(f"wrote {os.path.join(out, 'fig3.json')} and fig3.png")
    return 0
