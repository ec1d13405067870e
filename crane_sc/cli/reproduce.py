"""``crane-sc reproduce FIG``: the paper's figures, recomputed (tables, JSON and PNG plots)."""
from __future__ import annotations

import json
import os
import sys

from ..analysis import accuracy
from ..analysis.plots import pyplot
from ..core.params import CraneParams
from ..core.trajectory import PAPER_TRAJECTORIES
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
    plt = pyplot()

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
    plt = pyplot()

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


def _closed_loop_figure(args, fig: str, trajectory: str, paper_says: str, error: float = 0.0) -> int:
    from ..analysis import closed_loop
    from ..analysis.plots import plot_runs
    from ..core.trajectory import paper_trajectory

    traj = paper_trajectory(trajectory)
    runs, summary = {}, {}
    show = progress_printer(args.quiet)
    for i, c in enumerate(("sc", "sc+lqr", "smc")):
        runs[c.upper()] = res = closed_loop.run_closed_loop(traj, c, "ukf", initial_trolley_error=error)
        summary[c] = res.metrics
        if show:
            show(i + 1, 3, f"{fig}: {c}")
    out = ensure_dir(args.out_dir)
    plot_runs(runs, os.path.join(out, f"{fig}.png"),
              f"{fig}: {trajectory} in simulation (UKF in the loop, lab sensor noise)")
    with open(os.path.join(out, f"{fig}.json"), "w") as fh:
        json.dump({"trajectory": trajectory, "initial_trolley_error_m": error, "metrics": summary}, fh, indent=1)
    print(f"{fig}: {trajectory}, initial trolley error {error:g} m, GC3 feedforward, UKF, lab sensor noise")
    print(f"{'controller':<10}{'max err mm':>11}{'RMS mm':>8}{'final mm':>9}{'peak deg':>9}{'resid deg':>10}")
    for c, m in summary.items():
        print(f"{c.upper():<10}{1e3 * m['max_load_error_m']:>11.2f}{1e3 * m['rms_load_error_m']:>8.2f}"
              f"{1e3 * m['final_load_error_m']:>9.2f}{m['peak_swing_deg']:>9.2f}{m['residual_swing_deg']:>10.3f}")
    print(f"paper: {paper_says}")
    print(f"wrote {os.path.join(out, fig)}.json and .png")
    return 0


@figure("fig5")
def fig5(args) -> int:
    return _closed_loop_figure(args, "fig5", "paper1", "all three controllers follow trajectory 1")


@figure("fig7")
def fig7(args) -> int:
    return _closed_loop_figure(args, "fig7", "paper2", "SC alone keeps the 0.5 m initial error; LQR removes it "
                               "fast with some swing, SMC more slowly with less swing", error=PAPER_TRAJECTORIES["paper2"]["trolley_error"])


@figure("fig8")
def fig8(args) -> int:
    return _closed_loop_figure(args, "fig8", "paper3", "all follow the semicircle; SC+LQR tracks it best")


@figure("fig4")
def fig4(args) -> int:
    from ..analysis import closed_loop
    from ..analysis.plots import plot_swing_damping

    runs, summary = {}, {}
    for c in ("free", "lqr", "smc"):
        runs[c.upper()] = res = closed_loop.run_swing_damping(c, "ukf")
        summary[c] = res.metrics
    out = ensure_dir(args.out_dir)
    t_on = next(iter(runs.values())).tf
    plot_swing_damping(runs, os.path.join(out, "fig4.png"), "Fig. 4: swing damping (simulation, UKF)", t_on)
    with open(os.path.join(out, "fig4.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    sw = summary["lqr"]["swing_at_switch_on_deg"]
    print(f"Fig. 4: u_s = -0.5 m/s for 3 s, 3 s free swing (amplitude {sw:.2f} deg), then feedback on")
    print(f"{'':<6}{'to 0.5 deg s':>13}{'to 0.1 deg s':>13}{'resid deg':>10}{'peak u_s':>9}")
    for c, m in summary.items():
        print(f"{c.upper():<6}{m['time_to_0.5deg_s']:>13.2f}{m['time_to_0.1deg_s']:>13.2f}"
              f"{m['residual_swing_deg']:>10.3f}{m['peak_command_m_s'][0]:>9.3f}")
    print("paper: both feedback laws damp much faster than the free swing; SMC faster than LQR")
    print(f"wrote {os.path.join(out, 'fig4')}.json and .png")
    return 0
