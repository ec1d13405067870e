"""``crane-sc plot RUN.csv [RUN2.csv ...]``: the standard figures of runs written by ``crane-sc simulate``."""
from __future__ import annotations

import csv
import os
from types import SimpleNamespace

import numpy as np

from ..analysis.closed_loop import LoopResult
from ..analysis.plots import plot_runs
from .common import CLIError

#: attributes plot_runs needs -> their CSV columns (LoopResult.COLUMNS)
FIELDS = {"t": ("t",), "z_d": ("zd_x", "zd_z"), "z": ("z_x", "z_z"), "y": ("s", "l", "phi"),
          "y_hat": ("s_hat", "l_hat", "phi_hat"), "u": ("u_s", "u_l")}


def add_parser(sub) -> None:
    ap = sub.add_parser("plot", help="plot runs from CSV files written by crane-sc simulate",
                        description="Load path (desired vs actual, x-z plane), swing angle, inputs and tracking "
                                    "error of one or more runs (CSV columns as LoopResult.COLUMNS).")
    ap.add_argument("csv", nargs="+", help="run CSV file(s)")
    ap.add_argument("--out", help="PNG file (default: the first CSV with .png)")
    ap.add_argument("--title", help="figure title (default: the file names)")
    ap.set_defaults(run=run)


def load_run(path: str) -> SimpleNamespace:
    """A run CSV as an object with the arrays plot_runs needs (t, z_d, z, y, y_hat, u)."""
    try:
        with open(path, newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = list(reader)
    except OSError as exc:
        raise CLIError(f"cannot read {path}: {exc}") from None
    if not header:
        raise CLIError(f"{path} is empty; expected a CSV written by crane-sc simulate")
    need = [c for cols in FIELDS.values() for c in cols]
    missing = [c for c in need if c not in header]
    if missing:
        raise CLIError(f"{path} lacks the column(s) {', '.join(missing)} of a crane-sc simulate run "
                       f"(expected {', '.join(LoopResult.COLUMNS)})")
    try:
        data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    except ValueError:
        raise CLIError(f"{path}: every row must have {len(header)} numeric values") from None
    if len(data) < 2:
        raise CLIError(f"{path}: need at least two samples, got {len(data)}")
    idx = {c: i for i, c in enumerate(header)}
    run = {k: data[:, [idx[c] for c in cols]] for k, cols in FIELDS.items()}
    run["t"] = run["t"][:, 0]
    return SimpleNamespace(**run)


def run(args) -> int:
    runs = {}
    for path in args.csv:
        label = os.path.splitext(os.path.basename(path))[0]
        while label in runs:
            label += "'"
        runs[label] = load_run(path)
    out = args.out or os.path.splitext(args.csv[0])[0] + ".png"
    plot_runs(runs, out, args.title or ", ".join(runs))
    print(f"wrote {out}")
    return 0
