"""Cost of one full control period offline: feedforward step + UKF predict/update + feedback law, per controller.

The same objects the nodes run (FeedforwardStream, SwingEstimator, FeedbackLaw), fed with a recorded plant run of
trajectory 1 so that only the controller side is timed; controllers interleaved in rounds, medians side by side.
"""
import time

import numpy as np

from crane_estimator.ukf import MeasurementNoise, SwingEstimator
from crane_sc.core.control import MODES, FeedbackLaw
from crane_sc.core.feedforward import FeedforwardStream
from crane_sc.core.params import CraneParams, Limits, SensorNoise
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory
from crane_sim.plant import CranePlant, PlantConfig

DT = 0.01


def _recording(p, lim, traj, n):
    sol = make_solver("gc3", p, DT).solve(traj, t_end=n * DT)
    plant = CranePlant(PlantConfig.for_crane(p, lim, DT, SensorNoise()))
    plant.reset(sol.y[0])
    meas, cmds, cost = [], [], np.empty(n)
    for k in range(n):
        u = sol.zoh_input(k * DT)
        cmds.append(u)
        t0 = time.perf_counter_ns()
        meas.append(plant.step(u))
        cost[k] = time.perf_counter_ns() - t0
    return meas, cmds, cost


def _time_mode(mode, p, lim, traj, meas, cmds):
    stream = FeedforwardStream(make_solver("gc3", p, DT))
    stream.start(0.0, traj.sample(0.0))
    est = SwingEstimator(p, DT, measurement_noise=MeasurementNoise.from_sensors(SensorNoise()))
    y0 = traj.sample(0.0)[0]   # the load at rest at the start: s = x2, l = z2
    est.reset((float(y0[0]), float(y0[1]), 0.0))
    law = FeedbackLaw(mode, p, lim, DT, schedule=True)
    refs = [traj.sample((k + 1) * DT) for k in range(len(meas))]
    out = {"total": np.empty(len(meas)), "feedforward": np.empty(len(meas)), "ukf": np.empty(len(meas)),
           "law": np.empty(len(meas))}
    clock = time.perf_counter_ns
    for k in range(len(meas)):
        t0 = clock()
        est.predict(cmds[k])   # meas[k] is the state the plant reached holding cmds[k]
        est.update(meas[k])
        t1 = clock()
        ff = stream.advance(refs[k])
        t2 = clock()
        law.command(est.y, est.v, ff)
        t3 = clock()
        out["ukf"][k], out["feedforward"][k], out["law"][k], out["total"][k] = t1 - t0, t2 - t1, t3 - t2, t3 - t0
    return out


def run(rounds: int = 3, n: int = 1000):
    p, lim, traj = CraneParams(), Limits(), paper_trajectory("paper1")
    meas, cmds, plant_ns = _recording(p, lim, traj, n)
    acc = {m: {k: [] for k in ("total", "feedforward", "ukf", "law")} for m in MODES}
    for _ in range(rounds):
        for m in MODES:
            for k, v in _time_mode(m, p, lim, traj, meas, cmds).items():
                acc[m][k].append(v)
    rows = []
    for m in MODES:
        a = {k: np.concatenate(v) / 1e3 for k, v in acc[m].items()}
        rows.append(dict(mode=m, **{f"{k}_median_us": float(np.median(v)) for k, v in a.items()},
                         total_p99_us=float(np.percentile(a["total"], 99))))
    rows.append(dict(mode="plant", plant_step_median_us=float(np.median(plant_ns)) / 1e3))
    return rows


def print_table(rows):
    print("One control period offline (GC3 feedforward step + UKF predict/update + feedback law), trajectory 1")
    print(f"{'mode':<6}{'total med us':>13}{'total p99 us':>13}{'feedforward':>12}{'UKF':>9}{'law':>8}{'% of 10 ms':>11}")
    for r in rows:
        if r["mode"] == "plant":
            print(f"simulated plant step (crane_sim: 10 RK4 substeps + sensor noise): {r['plant_step_median_us']:.1f} us "
                  f"median, {r['plant_step_median_us'] / 1e2:.2f} % of the 10 ms period")
            continue
        print(f"{r['mode']:<6}{r['total_median_us']:>13.1f}{r['total_p99_us']:>13.1f}{r['feedforward_median_us']:>12.1f}"
              f"{r['ukf_median_us']:>9.1f}{r['law_median_us']:>8.1f}{100 * r['total_median_us'] / 1e4:>11.2f}")
