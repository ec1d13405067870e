"""``crane-sc plot RUN [RUN2 ...]``: the standard figures of runs; a RUN is a CSV written by ``crane-sc simulate``
(or the bringup) or a rosbag2 bag directory (``crane_bringup --bag``, ``ros2 bag record``), both loaded into the
same object (t, z_d, z, y, y_hat, u), so one plotting path follows."""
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
    ap = sub.add_parser("plot", help="plot runs from CSV files (crane-sc simulate) or rosbag2 bags",
                        description="Load path (desired vs actual, x-z plane), swing angle, inputs and tracking "
                                    "error of one or more runs: CSV files (columns as LoopResult.COLUMNS) or "
                                    "rosbag2 directories with /crane/reference, /crane_sim/true_state (else the "
                                    "state estimate is taken as the actual state), /crane/state_estimate and "
                                    "/velocity_controller/commands.")
    ap.add_argument("csv", nargs="+", metavar="RUN", help="run CSV file(s) or bag directories")
    ap.add_argument("--out", help="PNG file (default: the first RUN with .png)")
    ap.add_argument("--title", help="figure title (default: the file names)")
    ap.add_argument("--params-file", default=None, help="bags: the params file whose /** and feedback_controller "
                    "limits.* the run is judged against (default: the limits crane_bringup --bag stored in the bag, "
                    "else the shipped config/crane_sc.yaml)")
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


def load_bag_run(path: str, params_file=None) -> SimpleNamespace:
    """A bag as the object load_run returns (the bringup's evaluation of its messages); prints its metrics."""
    from ..analysis.metrics import format_metrics
    from ..bringup.bag import BagError, run_from_bag

    try:
        run, metrics, rec = run_from_bag(path, params_file)
    except BagError as exc:
        raise CLIError(str(exc)) from None
    note = " (no /crane_sim/true_state: 'actual' is the state estimate)" if rec.truth_is_estimate else ""
    print(f"{path}: {len(run.t)} samples{note}; limits of {rec.limits_source}\n{format_metrics(metrics)}")
    return SimpleNamespace(**{k: getattr(run, k) for k in FIELDS})


def load_any(path: str, params_file=None) -> SimpleNamespace:
    """load_bag_run for a directory, load_run for a file."""
    return load_bag_run(path, params_file) if os.path.isdir(path) else load_run(path)


def run(args) -> int:
    runs = {}
    for path in args.csv:
        label = os.path.splitext(os.path.basename(os.path.normpath(path)))[0]
        while label in runs:
            label += "'"
        runs[label] = load_any(path, args.params_file)
    out = args.out or os.path.splitext(os.path.normpath(args.csv[0]))[0] + ".png"
    plot_runs(runs, out, args.title or ", ".join(runs))
    print(f"wrote {out}")
    return 0
