"""Cost of one servo-constraint step versus one flatness evaluation at one instant (Sect. 6.2, Fig. 6).

Both take the same precomputed reference samples (z_d and its derivatives), so trajectory evaluation is not
counted for either. Calls are interleaved in rounds so that machine noise hits all candidates alike; the table
reports medians and the ratio to u_flat measured in the same run.
"""
import time
import tracemalloc

import numpy as np

from crane_sc.core.bridge import BridgeParams, bridge_flat_state, line3, make_bridge_solver
from crane_sc.core.flatness import flat_state
from crane_sc.core.params import CraneParams
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory

DT = 0.01


def _time_solver(formulation, newton_max, refs, p):
    s = make_solver(formulation, p, DT, newton_max)
    s.reset(0.0, refs[0])
    out = np.empty(len(refs) - 1)
    iters = 0
    clock = time.perf_counter_ns
    for k in range(1, len(refs)):
        t0 = clock()
        r = s.step(refs[k])
        out[k - 1] = clock() - t0
        iters += r.iterations
    return out, iters / (len(refs) - 1)


def _time_flat(refs, p):
    out = np.empty(len(refs) - 1)
    clock = time.perf_counter_ns
    for k in range(1, len(refs)):
        t0 = clock()
        flat_state(refs[k], p)
        out[k - 1] = clock() - t0
    return out


def _retained_bytes(formulation, refs, p):
    """Memory still allocated after 1000 steps minus after 100 (a real-time loop must not grow)."""
    s = make_solver(formulation, p, DT, 1)
    s.reset(0.0, refs[0])
    tracemalloc.start()
    for k in range(1, 101):
        s.step(refs[k])
    a = tracemalloc.get_traced_memory()[0]
    for k in range(101, 1001):
        s.step(refs[k])
    b = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    return b - a


def run(rounds: int = 7):
    p = CraneParams()
    traj = paper_trajectory("paper1")
    refs = [traj.sample(k * DT) for k in range(int(traj.tf / DT) + 1)]
    cands = [("u_flat", None, None), ("GC3 i=1", "gc3", 1), ("GC3 i<=10", "gc3", 10),
             ("RC3 i=1", "rc3", 1), ("RC3 i<=10", "rc3", 10)]
    samples = {c[0]: [] for c in cands}
    iters = {}
    for _ in range(rounds):
        for name, f, nm in cands:
            if f is None:
                samples[name].append(_time_flat(refs, p))
            else:
                t, it = _time_solver(f, nm, refs, p)
                samples[name].append(t)
                iters[name] = it
    med = {k: float(np.median(np.concatenate(v))) / 1e3 for k, v in samples.items()}
    p99 = {k: float(np.percentile(np.concatenate(v), 99)) / 1e3 for k, v in samples.items()}
    rows = []
    for name, f, _ in cands:
        rows.append(dict(name=name, median_us=med[name], p99_us=p99[name], ratio=med[name] / med["u_flat"],
                         iterations=iters.get(name, 0.0),
                         retained=_retained_bytes(f, refs, p) if f else 0))
    return rows + _bridge_rows(rounds)


def _bridge_rows(rounds: int):
    """The bridge crane's steps (crane_sc.core.bridge: complex-step Jacobians) on its diagonal move with hoisting,
    against its own flatness inverse, in the same run."""
    p = BridgeParams()
    traj = line3((10.0, 4.0, 5.0), (13.0, 6.0, 4.0), 6.0)
    refs = [traj.sample(k * DT) for k in range(int(traj.tf / DT) + 1)]
    clock = time.perf_counter_ns
    samples = {"bridge u_flat": [], "bridge GC3": [], "bridge RC3": []}
    for _ in range(rounds):
        out = np.empty(len(refs) - 1)
        for k in range(1, len(refs)):
            t0 = clock()
            bridge_flat_state(refs[k], p)
            out[k - 1] = clock() - t0
        samples["bridge u_flat"].append(out)
        for f in ("gc3", "rc3"):
            s = make_bridge_solver(f, p, DT)
            s.reset(0.0, refs[0])
            out = np.empty(len(refs) - 1)
            for k in range(1, len(refs)):
                t0 = clock()
                s.step(refs[k])
                out[k - 1] = clock() - t0
            samples["bridge " + f.upper()].append(out)
    med = {k: float(np.median(np.concatenate(v))) / 1e3 for k, v in samples.items()}
    return [dict(name=k, median_us=med[k], p99_us=float(np.percentile(np.concatenate(v), 99)) / 1e3,
                 ratio=med[k] / med["bridge u_flat"], iterations=0.0 if k.endswith("flat") else 1.0, retained=0)
            for k, v in samples.items()]


def print_table(rows):
    print("Feedforward cost per control step, trajectory 1, dt = 10 ms (same reference samples for all)")
    print(f"{'method':<12}{'median us':>11}{'p99 us':>9}{'x u_flat':>10}{'mean iter':>11}{'growth B/900 steps':>20}")
    for r in rows:
        print(f"{r['name']:<12}{r['median_us']:>11.1f}{r['p99_us']:>9.1f}{r['ratio']:>10.2f}{r['iterations']:>11.2f}"
              f"{r['retained']:>20d}")
    base = {r["name"]: r for r in rows}
    for f in ("GC3", "RC3"):
        slow = base[f + " i<=10"]["median_us"] / base[f + " i=1"]["median_us"] - 1.0
        print(f"{f}: Newton to convergence is {100 * slow:.0f} % slower than one step (paper: at most 22 %)")
    print("paper (LabVIEW real-time target): GC3 1.74x, RC3 2.13x of u_flat; target here: <= 1.5x and < 50 us")
    print("bridge rows: the spatial crane's diagonal move with hoisting, x its own flatness inverse")
