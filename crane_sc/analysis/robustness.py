"""The methods on both shipped cranes under model mismatch and wind (``crane-sc compare --robustness``).

For each crane (crane_sc.cranes: the lab crane and the industrial 5 t crane, each with its own sensors, estimator
noise and LQR weights) one transfer (ROBUST_SCENARIOS) under the conditions of ROBUST_CONDITIONS: nominal, the
drives' time constants x0.5 / x1.5, the load 30 % lighter / heavier than the model, and wind (mean ``WIND_MEAN``
along +x with ``WIND_TURBULENCE`` Dryden turbulence, one run per seed) without and with the swing sensor and the
disturbance estimate (the crane file's ``disturbance.lean_std``). The offline loop does not weigh the load (the
node does at rest): the mass cases are the estimator's worst case.

Rows (ROBUST_ROWS): ZV and ZVD shaping and the flatness inverse without feedback (an engineer's alternatives), the
servo-constraint feedforward alone (SC), and SC+LQR and SMC each on the UKF and on the true state. Metrics as
crane_sc.analysis.compare (path error in time, final error, residual swing) plus the load's mean offset over the
last seconds (final_mean_err: where the controller holds a load that turbulence swings) and the estimated and the
true mean disturbance force after the motion. Runs of several seeds are summarised by median and range.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from crane_sim.plant import PlantError
from crane_sim.wind import WindSettings

from ..core.baselines import ShapedStream
from ..core.control import ControllerError
from ..core.feasibility import min_transition_time
from ..core.solvers import SolverError
from ..core.trajectory import line, paper_trajectory
from ..cranes import load_crane
from .closed_loop import lab_plant_config, run_closed_loop
from .compare import make_stream, path_deviation
from .parallel import default_jobs, run_all

__all__ = ["ROBUST_SCENARIOS", "ROBUST_CONDITIONS", "ROBUST_ROWS", "RobustCase", "robust_cases", "run_robust_case",
           "run_robustness", "summarise", "robust_markdown", "row_name", "WIND_MEAN", "WIND_TURBULENCE"]

#: crane -> (description, trajectory factory name)
ROBUST_SCENARIOS = {
    "lab": "trajectory 1 of the paper (lowering 4 -> 7 m, 10 s)",
    "industrial": "20 m transfer on a 10 m rope at the minimum feasible time (85 s at 0.5 m/s)",
}
#: condition -> (tau factor, mass factor, wind, swing sensor + disturbance estimate)
ROBUST_CONDITIONS = {
    "nominal": (1.0, 1.0, False, False),
    "fast-drives": (0.5, 1.0, False, False),
    "slow-drives": (1.5, 1.0, False, False),
    "light-load": (1.0, 0.7, False, False),
    "heavy-load": (1.0, 1.3, False, False),
    "wind": (1.0, 1.0, True, False),
    "wind+sensor": (1.0, 1.0, True, True),
}
#: (method, feedback, estimator) of each row; estimator None: open loop (the state is not used)
ROBUST_ROWS = (("zv", "none", None), ("zvd", "none", None), ("flat", "none", None), ("gc3", "none", None),
               ("gc3", "lqr", "ukf"), ("gc3", "lqr", "truth"), ("gc3", "smc", "ukf"), ("gc3", "smc", "truth"))
_FEEDBACK = {"none": "sc", "lqr": "sc+lqr", "smc": "smc"}
#: the wind of the wind conditions: m/s along +x, turbulence intensity
WIND_MEAN, WIND_TURBULENCE = 5.0, 0.15
#: numeric metrics of a row (SI: m, deg, N)
METRICS = ("path_err_max", "path_err_rms", "path_dev_max", "final_err", "final_mean_err", "residual_swing",
           "phi_est_rms", "force_est_mean", "force_true_mean")


@dataclass(frozen=True)
class RobustCase:
    crane: str
    condition: str
    method: str
    feedback: str
    estimator: str | None
    seed: int = 1

    @property
    def label(self) -> str:
        est = "" if self.estimator is None else f" on {self.estimator}"
        return f"{self.crane} {self.condition} seed {self.seed} {self.method}+{self.feedback}{est}"


def robust_cases(cranes=tuple(ROBUST_SCENARIOS), conditions=tuple(ROBUST_CONDITIONS), seeds: int = 6,
                 rows=ROBUST_ROWS) -> list:
    """Every row under every condition on every crane; the wind conditions once per seed 1..``seeds``."""
    out = []
    for crane in cranes:
        for cond in conditions:
            for seed in range(1, (seeds if ROBUST_CONDITIONS[cond][2] else 1) + 1):
                out += [RobustCase(crane, cond, m, f, e, seed) for m, f, e in rows]
    return out


@lru_cache(maxsize=None)
def _trajectory(crane: str):
    if crane == "lab":
        return paper_trajectory("paper1")
    c = load_crane(crane)
    make = lambda tf: line((10.0, 10.0), (30.0, 10.0), tf, "transfer20")  # noqa: E731
    tf, _ = min_transition_time(make, c.params, c.limits, 0.01)
    return make(tf)


def run_robust_case(case: RobustCase, dt: float = 0.01, settle: float = 10.0) -> dict:
    """One run: its row of metrics (SI units; NaN with the reason under 'error' when it fails)."""
    t_wall = time.perf_counter()
    crane = load_crane(case.crane)
    p, lim = crane.params, crane.limits
    tau, mass, windy, sensor = ROBUST_CONDITIONS[case.condition]
    traj = _trajectory(case.crane)
    wind = WindSettings(mean=WIND_MEAN, turbulence=WIND_TURBULENCE, drag_area=crane.drag_area, seed=case.seed) \
        if windy else None
    cfg = lab_plant_config(p, lim, dt, seed=case.seed, tau_factor=tau, mass_factor=mass, sensors=crane.sensors,
                           wind=wind, swing_sensor=sensor)
    process = crane.process_noise_for(sensor)
    stream = make_stream(case.method, p, dt, traj)
    extension = 0.0
    if isinstance(stream, ShapedStream):
        stream.start(0.0, traj.sample(0.0))
        extension = stream.extension
    base = dict(asdict(case), motion_end=traj.tf + extension, error="")
    try:
        res = run_closed_loop(traj, _FEEDBACK[case.feedback], case.estimator or "truth", params=p, limits=lim,
                              plant_config=cfg, dt=dt, t_settle=extension + settle, stream=stream,
                              metrics_tf=traj.tf + extension, measurement_noise=crane.measurement_noise,
                              process_noise=process, lqr=crane.lqr, schedule=True)
    except (SolverError, ControllerError, PlantError) as exc:
        return dict(base, **{k: math.nan for k in METRICS}, error=f"{type(exc).__name__}: {exc}",
                    wall_s=time.perf_counter() - t_wall)
    m = res.metrics
    goal_err = np.hypot(*(res.z - np.asarray(traj.goal)).T)
    path = np.array([traj.sample(t)[0] for t in np.linspace(0.0, traj.tf, 4001)])
    return dict(base, path_err_max=m["max_load_error_m"], path_err_rms=m["rms_load_error_m"],
                path_dev_max=float(path_deviation(res.z, path).max()),
                final_err=float(goal_err[-1]), final_mean_err=m["final_mean_load_error_m"],
                residual_swing=m["residual_swing_deg"],
                phi_est_rms=m["phi_estimate_rms_deg"] if case.estimator == "ukf" else math.nan,
                force_est_mean=m.get("disturbance_estimate_mean_n", math.nan) if case.estimator == "ukf" else math.nan,
                force_true_mean=float(np.mean(res.disturbance[res.t >= traj.tf])),
                wall_s=time.perf_counter() - t_wall)


def run_robustness(cases, jobs: int | None = None, quiet: bool = False, stream=None) -> list:
    """Run the cases in ``jobs`` worker processes (default: up to 2); rows in case order, one progress line each."""
    cases = list(cases)
    out = None if quiet else (stream or sys.stderr)

    def report(i, done, r):
        if out is not None:
            text = f"FAILED: {r['error']}" if r["error"] else (
                f"path RMS {1e3 * r['path_err_rms']:.1f} mm, final {1e3 * r['final_err']:.1f} mm, residual swing "
                f"{r['residual_swing']:.3f} deg ({r['wall_s']:.1f} s)")
            print(f"[{done:3d}/{len(cases)}] {cases[i].label}: {text}", file=out, flush=True)

    return run_all(run_robust_case, [(c,) for c in cases], jobs or default_jobs(2), report)


def summarise(rows) -> list:
    """One entry per (crane, condition, method, feedback, estimator): for each metric the median and the range over
    the seeds ({key: (median, min, max)}), the number of seeds and of failed runs."""
    groups = {}
    for r in rows:
        key = (r["crane"], r["condition"], r["method"], r["feedback"], r["estimator"])
        groups.setdefault(key, []).append(r)
    out = []
    for key, rs in groups.items():
        ok = [r for r in rs if not r["error"]]
        entry = dict(zip(("crane", "condition", "method", "feedback", "estimator"), key), seeds=len(rs),
                     failed=len(rs) - len(ok), errors=sorted({r["error"] for r in rs if r["error"]}))
        for k in METRICS:
            vals = np.array([r[k] for r in ok], dtype=float)
            vals = vals[np.isfinite(vals)]
            entry[k] = (float(np.median(vals)), float(vals.min()), float(vals.max())) if vals.size else None
        out.append(entry)
    return out


def row_name(e) -> str:
    name = {"gc3": "SC", "flat": "flatness", "zv": "ZV", "zvd": "ZVD"}[e["method"]]
    if e["feedback"] != "none":
        name = "SMC" if e["feedback"] == "smc" else name + "+" + e["feedback"].upper()
        name += " (UKF)" if e["estimator"] == "ukf" else " (true state)"
    return name


def _cell(v, scale: float, fmt: str) -> str:
    if v is None:
        return "-"
    med, lo, hi = (x * scale for x in v)
    if math.isclose(lo, hi, rel_tol=1e-9, abs_tol=1e-12):
        return format(med, fmt)
    return f"{format(med, fmt)} ({format(lo, fmt)}-{format(hi, fmt)})"


#: (header, metric, scale, format) of the markdown table
_COLUMNS = (("path RMS mm", "path_err_rms", 1e3, ".1f"), ("path max mm", "path_err_max", 1e3, ".1f"),
            ("dev max mm", "path_dev_max", 1e3, ".1f"),
            ("final mm", "final_err", 1e3, ".1f"), ("held at mm", "final_mean_err", 1e3, ".1f"),
            ("resid. swing deg", "residual_swing", 1.0, ".3f"), ("swing est. RMS deg", "phi_est_rms", 1.0, ".3f"),
            ("force est. / true N", None, 1.0, ".1f"))


def robust_markdown(summary) -> str:
    """The summary as a markdown table: median (range over the seeds) per cell; FAIL for failed runs."""
    head = ("crane", "condition", "row", "seeds") + tuple(c[0] for c in _COLUMNS)
    lines = ["| " + " | ".join(head) + " |", "|---|---|---|---:|" + "---:|" * len(_COLUMNS)]
    for e in summary:
        cells = [e["crane"], e["condition"], row_name(e), str(e["seeds"])]
        for _, key, scale, fmt in _COLUMNS:
            if e["failed"] == e["seeds"]:
                cells.append("FAIL")
            elif key is None:
                est, true = e["force_est_mean"], e["force_true_mean"]
                cells.append("-" if true is None or true[0] == 0.0 else
                             ("-" if est is None else f"{est[0]:.1f}") + f" / {true[0]:.1f}")
            else:
                cells.append(_cell(e[key], scale, fmt))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
