"""The figure of a partition between the control host and the driver host (docs/deployment.md).

Reads the CSV that ``crane_bringup --without crane_sim`` wrote on the control host while the link was cut (as
test/graph/test_two_hosts.py does it) and draws the drives' speeds, the commands the recorder saw and the swing, with
the cut shaded (nothing is drawn inside it: no sample of the driver's crossed the link then):

    python docs/partition_plot.py RUN.csv --cut 4.03 5.08 --out docs/figures/partition.png

``--cut`` takes the start and end of a cut in seconds from the plan's start (the CSV's time base), once per cut
(test_two_hosts' bad-network test prints the command for its run).
"""
from __future__ import annotations

import argparse

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("csv")
    ap.add_argument("--cut", nargs=2, type=float, required=True, metavar=("FROM", "TO"), action="append")
    ap.add_argument("--out", default="partition.png")
    ap.add_argument("--title", default="paper1 across two hosts, the link cut at speed")
    args = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crane_sc.bringup.report import read_csv
    d = read_csv(args.csv)
    # no line across the cut: the recorder on the control host got no samples then (NaN rows break the lines)
    gaps = np.flatnonzero(np.diff(d["t"]) > 0.015) + 1
    d = {n: np.insert(c, gaps, np.nan) for n, c in d.items()}
    t = d["t"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax in (ax1, ax2):
        for i, cut in enumerate(args.cut):
            ax.axvspan(*cut, color="0.85", label="link cut" if i == 0 else None)
        ax.grid(alpha=0.3)
    ax1.plot(t, d["ds"], label="trolley speed s' (true)")
    ax1.plot(t, d["dl"], label="hoist speed l' (true)")
    ax1.plot(t, d["u_s"], "--", lw=0.8, label="command u_s (as recorded)")
    ax1.plot(t, d["u_l"], "--", lw=0.8, label="command u_l (as recorded)")
    ax1.set_ylabel("m/s")
    ax1.legend(fontsize=7, loc="upper right")
    ax1.set_title(args.title)
    ax2.plot(t, np.degrees(d["phi"]), label="swing (true)")
    ax2.plot(t, np.degrees(d["phi_hat"]), ":", label="swing (estimate)")
    ax2.set_ylabel("deg")
    ax2.set_xlabel("t in s from the plan's start")
    ax2.legend(fontsize=7, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
