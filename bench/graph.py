"""Real-time ROS graph (crane_bringup): command period jitter, latency, CPU per process, in both modes.

Modes: the five nodes as five processes (``processes``) and in one crane_graph process (``one-process``,
``crane_bringup --one-process``), side by side in one run. For each control rate the whole graph runs in real time
on paper trajectory 1 (SC+LQR) and is recorded for the duration after the plan was accepted, with the light
recorder (``--record timing``: /joint_states, the state estimate and the commands only). Jitter = |command period
- dt| from the controller's publish times (DDS source timestamps); latency = publish time of a command minus that
of the /joint_states message of the estimate it answered (driver -> estimator -> controller); CPU = (utime +
stime) / wall of each process from /proc/<pid>/stat; missed = periods whose measurement got no command (estimate
skipped or unanswered); driver p99 = the period jitter of /joint_states itself (crane_sim's timer), the floor of
the command jitter; watchdog = the controller's watchdog trips. Each rate runs under normal scheduling and
SCHED_FIFO (``crane_bringup --rt-priority``; root or CAP_SYS_NICE, else skipped), and the first rate also with the
machine deliberately loaded: one busy process per core (normal scheduling, nice 0, started before the graph, each
with its own deadline), as a control PC that also runs other work. The first rate runs once more on rclpy's own
executor (CRANE_SC_EXECUTOR=rclpy) in each mode, to show what crane_sc.nodes.executor saves. Rates above the first
run in one process only (five Python processes cannot hold 500 Hz on two cores: measured, README).

    python bench/graph.py [--duration 60] [--quick] [--rates 100 500 1000] [--no-load] [--modes ...]
"""
import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from crane_sc.registry import GRAPH_EXECUTABLE, NODE_NAMES

REPO = Path(__file__).resolve().parents[1]
RATES = (100.0, 500.0, 1000.0)
MODES = ("processes", "one-process")
RECORDER = "crane_bringup (recorder)"
#: the columns of the CPU table: the node processes (or the one graph process), then the bringup's own recorder
NODES = (*NODE_NAMES, GRAPH_EXECUTABLE, RECORDER)


def _bringup(rate: float, duration: float, out: Path, rt_priority=None, mode: str = "processes",
             executor: str = "lean") -> dict:
    env = dict(os.environ)
    env["CRANE_SC_EXECUTOR"] = executor
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))   # no crosstalk with another run at once
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    cmd = [sys.executable, "-m", "crane_sc.bringup", "--rate-hz", str(rate), "--duration", str(duration),
           "--record", "timing", "--no-plot", "--out-dir", str(out), "--deadline", str(duration + 120.0)]
    if rt_priority is not None:
        cmd += ["--rt-priority", str(rt_priority)]
    if mode == "one-process":
        cmd += ["--one-process"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=duration + 180.0)
    path = out / "graph_paper1_sc-lqr.json"
    if not path.is_file():
        raise RuntimeError(f"bringup at {rate:g} Hz wrote no result:\n{proc.stdout[-2000:]}")
    return json.loads(path.read_text())


@contextlib.contextmanager
def busy_machine(seconds: float, n: int | None = None):
    """One busy-looping process per core (or ``n``) for at most ``seconds`` (each ends itself at its deadline)."""
    code = f"import time\nend = time.monotonic() + {float(seconds)!r}\nwhile time.monotonic() < end:\n    pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n or os.cpu_count() or 1)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
            p.wait()


def run(duration: float = 60.0, rates=RATES, load: bool = True, modes=MODES):
    rows = []
    fifo = 20 if _can_fifo() else None
    with tempfile.TemporaryDirectory(prefix="crane_sc_bench_graph_") as tmp:
        for i, rate in enumerate(rates):
            for mode in modes if i == 0 else [m for m in modes if m == "one-process"] or modes:
                for sched, prio in (("normal", None), ("fifo", fifo)):
                    if sched == "fifo" and prio is None:
                        continue
                    for loaded in ((False, True) if load and i == 0 else (False,)):
                        with busy_machine(duration + 180.0) if loaded else contextlib.nullcontext():
                            res = _bringup(rate, duration, Path(tmp) / f"{rate:g}{mode}{sched}{int(loaded)}", prio,
                                           mode)
                        rows.append(_row(res, rate, mode, sched + ("+load" if loaded else ""), duration))
            if i == 0:   # the same quiet run on rclpy's own executor: what LeanExecutor saves, side by side
                for mode in modes:
                    res = _bringup(rate, duration, Path(tmp) / f"{rate:g}{mode}rclpy", None, mode, "rclpy")
                    rows.append(_row(res, rate, mode, "normal, rclpy executor", duration))
    return rows


def _row(res: dict, rate: float, mode: str, sched: str, duration: float) -> dict:
    return dict(rate=rate, mode=mode, sched=sched, duration=duration, ok=res["ok"], failure=res["failure"],
                timing=res["metrics"].get("timing", {}), cpu=res["cpu_percent"],
                counters=res["metrics"].get("node_counters", {}))


def _can_fifo() -> bool:
    try:
        return os.sched_get_priority_max(os.SCHED_FIFO) > 0 and (os.geteuid() == 0)
    except (AttributeError, OSError):
        return False


def _f(d, key):
    v = d.get(key, float("nan")) if d else float("nan")
    return f"{v:.2f}"


def print_table(rows):
    print("ROS graph in real time (crane_bringup, paper1, SC+LQR): command jitter |period - dt|, "
          "/joint_states -> command latency, CPU per process")
    print(f"{'rate':>6}{'mode':>12}{'sched':>24}{'dur s':>7}{'jitter p50/p99/max ms':>24}"
          f"{'latency p50/p99/max ms':>25}{'missed/periods':>16}{'driver p99':>11}{'watchdog':>9}  controller")
    for r in rows:
        t = r["timing"]
        jit, lat = t.get("command_jitter_ms", {}), t.get("latency_joint_states_to_command_ms", {})
        trips = r.get("counters", {}).get("feedback_controller", {}).get("watchdog_trips", "-")
        print(f"{r['rate']:>5g}H{r['mode']:>12}{r['sched']:>24}{r['duration']:>7g}"
              f"{'/'.join(_f(jit, k) for k in ('p50', 'p99', 'max')):>24}"
              f"{'/'.join(_f(lat, k) for k in ('p50', 'p99', 'max')):>25}"
              f"{str(t.get('missed_cycles', '-')) + '/' + str(t.get('periods', '-')):>16}"
              f"{_f(t.get('joint_states_jitter_ms', {}), 'p99'):>11}{str(trips):>9}  "
              + ("ok" if r["ok"] else f"FAILED: {r['failure']}"))
    print(f"{'CPU %':>42}" + "".join(f"{n.split(' ')[0][:14]:>15}" for n in NODES))
    for r in rows:
        print(f"{r['rate']:>5g}H{r['mode']:>12}{r['sched']:>24}"
              + "".join(f"{r['cpu'].get(n, float('nan')):>15.1f}" for n in NODES))
    for r in rows:
        graph = sum(v for n, v in r["cpu"].items() if v == v and n != RECORDER)
        print(f"{r['rate']:g} Hz {r['mode']} {r['sched']}: the graph's processes together {graph:.0f} % of one core, "
              f"the recorder {r['cpu'].get(RECORDER, float('nan')):.0f} % ({os.cpu_count()} cores here)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="s recorded per rate (default %(default)s)")
    ap.add_argument("--quick", action="store_true", help="10 s per rate")
    ap.add_argument("--rates", type=float, nargs="+", default=list(RATES), help="control rates in Hz")
    ap.add_argument("--no-load", action="store_true", help="skip the runs on the deliberately loaded machine")
    ap.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES), help="graph modes to run")
    args = ap.parse_args()
    print_table(run(10.0 if args.quick else args.duration, args.rates, load=not args.no_load, modes=args.modes))


if __name__ == "__main__":
    main()
