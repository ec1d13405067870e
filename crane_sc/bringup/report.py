"""The bringup's result: evaluation of the recording, the printed summary and the CSV / JSON / PNG files."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..analysis.metrics import format_metrics
from ..interfaces import DIAGNOSTIC_HARDWARE_ID
from .processes import log_tail
from .recorder import CSV_COLUMNS, control_period, evaluate, evaluate_timing

__all__ = ["finish", "format_timing", "controller_fault", "read_csv", "write_csv"]


def controller_fault(rec) -> str | None:
    """Why the feedback controller stopped on a fault, from its latest diagnostics, or None."""
    st = rec.diagnostics.get(f"{DIAGNOSTIC_HARDWARE_ID}/feedback_controller")
    if st is None:
        return "no diagnostics from feedback_controller"
    trips = st["values"].get("watchdog_trips", "0")
    if st["level"] == 2 or trips != "0" or st["values"].get("controller_errors", "0") != "0":
        return f"feedback_controller: {st['message']}"
    return None


#: node -> counters whose change over the run is reported (node_counters)
COUNTERS = {"crane_sim": ("steps", "missed_steps", "commands_received", "invalid_commands", "watchdog_stops",
                          "skipped_periods", "catch_up_steps", "commands DDS deadline missed",
                          "commands DDS liveliness lost"),
            "swing_estimator": ("received", "published", "dropped", "resets", "rope_force_implausible", "weighings",
                                "overloads", "swing_readings", "swing_missing", "swing_invalid",
                                "joint_states DDS deadline missed", "joint_states DDS liveliness lost"),
            "feedback_controller": ("estimates", "commands", "tracking_commands", "ramp_commands", "unanswered",
                                    "dropped", "watchdog_trips", "saturated", "advanced", "waited",
                                    "disturbance_estimates", "disturbance_stale")}


def node_counters(rec) -> dict:
    """Change of the nodes' counters between the plan's acceptance and the end (authoritative counts)."""
    out = {}
    for node, keys in COUNTERS.items():
        name = f"{DIAGNOSTIC_HARDWARE_ID}/{node}"
        end, base = rec.diagnostics.get(name), rec.diag_base.get(name)
        if end is None:
            continue
        b = base["values"] if base else {}
        out[node] = {k: int(end["values"][k]) - int(b.get(k, 0)) for k in keys if k in end["values"]}
    return out


def _ms(d: dict) -> str:
    return "/".join("-" if math.isnan(d[k]) else f"{d[k]:.3f}" for k in ("p50", "p99", "max"))


def format_timing(t: dict, counters: dict | None = None) -> str:
    lines = []
    if counters:
        sim, ctl = counters.get("crane_sim", {}), counters.get("feedback_controller", {})
        lines.append(f"nodes during the run: crane_sim {sim.get('steps', '-')} steps, {sim.get('missed_steps', '-')} "
                     f"lockstep timeouts, {sim.get('catch_up_steps', '-')} catch-up steps, "
                     f"{sim.get('commands_received', '-')} commands received; "
                     f"feedback_controller {ctl.get('estimates', '-')} estimates -> {ctl.get('commands', '-')} "
                     f"commands, {ctl.get('unanswered', '-')} unanswered, watchdog trips "
                     f"{ctl.get('watchdog_trips', '-')}")
    return "\n".join(lines + [
        f"recorded command stream: {t['commands']} commands for {t['periods_judged']} judged periods of "
        f"{t['periods']} (recorder lost {t['recorder_lost']} estimates), missed cycles {t['missed_cycles']}, "
        f"extra commands {t['extra_commands']}",
        f"command period (publish times) p50/p99/max {_ms(t['command_period_ms'])} ms; jitter |period - dt| "
        f"p50/p99/max {_ms(t['command_jitter_ms'])} ms (the driver's /joint_states: {_ms(t['joint_states_jitter_ms'])} ms)",
        f"latency /joint_states -> command p50/p99/max {_ms(t['latency_joint_states_to_command_ms'])} ms "
        f"({t['latency_joint_states_to_command_ms']['n']} matched; estimator hop "
        f"{_ms(t['latency_joint_states_to_estimate_ms'])}, controller hop {_ms(t['latency_estimate_to_command_ms'])} ms)",
    ])


def _write_csv(path: Path, run) -> None:
    write_csv(path, np.column_stack([run.t, run.z_d, run.z, run.y, run.v, run.y_hat, run.u, run.u_d]))


def write_csv(path, rows) -> None:
    """Rows with the columns of CSV_COLUMNS (a run's CSV, which ``read_csv`` and ``crane-sc plot`` read)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for row in rows:
            w.writerow([f"{x:.10g}" for x in row])


def read_csv(path) -> dict:
    """A run's CSV as written here: column name (CSV_COLUMNS) -> array."""
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(CSV_COLUMNS)}


def finish(rec, args, limits, failure, cpu, pids, exit_codes, logs) -> bool:
    """Evaluate, print and write the results; True if the run succeeded."""
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    what = "goal_{:g}_{:g}".format(*args.goal) if args.goal is not None else args.trajectory
    stem = f"graph_{what}_{args.controller.replace('+', '-')}"
    run, metrics = None, {}
    try:
        if getattr(args, "record", "all") == "timing":
            metrics = {"timing": evaluate_timing(rec, control_period(rec))}
        else:
            run, metrics = evaluate(rec, control_period(rec), limits, args.settle)
    except ValueError as exc:
        failure = failure or f"cannot evaluate the run: {exc}"
    if failure is None:
        failure = controller_fault(rec)
    metrics["node_counters"] = node_counters(rec)
    bound = getattr(args, "max_error", None)
    if failure is None and bound is not None and "max_load_error_m" in metrics \
            and not metrics["max_load_error_m"] <= bound:
        failure = (f"the largest load error along the path, {1e3 * metrics['max_load_error_m']:.1f} mm, exceeds the "
                   f"bound of {1e3 * bound:.1f} mm (--max-error)")
    ok = failure is None
    result = {
        "ok": ok, "failure": failure,
        "meta": {"trajectory": None if args.goal is not None else args.trajectory,
                 "goal": list(args.goal) if args.goal is not None else None, "controller": args.controller,
                 "sim_time": bool(args.sim_time), "rate_hz": args.rate_hz, "settle_s": args.settle},
        "metrics": metrics, "cpu_percent": cpu, "pids": pids, "exit_codes": exit_codes,
        "diagnostics": rec.diagnostics, "plan_status": [t for _, t in rec.plan_status],
        "logs": {n: str(p) for n, p in logs.items()},
    }
    (out / f"{stem}.json").write_text(json.dumps(result, indent=1, default=str))
    base = "sim time" if args.sim_time else "real time"
    judged = "" if bound is None else f" (bound: load error <= {1e3 * bound:g} mm)"
    print(f"\ncrane_bringup: {what}, {args.controller.upper()}, {base}{judged}: "
          + ("ok" if ok else f"FAILED: {failure}"))
    if run is not None:
        _write_csv(out / f"{stem}.csv", run)
        print(format_metrics(metrics))
    if "timing" in metrics:
        print(format_timing(metrics["timing"], metrics["node_counters"]))
    if run is not None:
        if not args.no_plot:
            from ..analysis.plots import plot_runs
            plot_runs({f"graph {args.controller.upper()}": run}, str(out / f"{stem}.png"),
                      f"{what}, {args.controller.upper()}, ROS graph ({base})")
    if cpu:
        print("CPU per node [%]: " + ", ".join(f"{n} {c:.1f}" for n, c in cpu.items()))
    for name, code in exit_codes.items():
        if code not in (0, None):
            print(f"{name} exited with code {code}; last log lines:\n{log_tail(logs.get(name), 12)}")
    print(f"wrote {out / stem}.json" + (f"/.csv{'' if args.no_plot else '/.png'}" if run is not None else ""))
    return ok

