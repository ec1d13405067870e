"""Servo-constraints against the baselines a crane engineer would pick instead, in the offline closed loop.

Methods (feedforward streams, all with the FeedforwardStream interface):

    gc3, rc3  servo-constraint feedforward (Sect. 3-4), implicit Euler, one Newton iteration
    flat      analytic flatness inverse u_flat (crane_sc.core.baselines.FlatnessStream)
    zv, zvd   input shaping of the load's velocity profile (crane_sc.core.baselines.ShapedStream), designed
              for the pendulum period at the mean of the start and goal rope lengths

each without feedback ('none'), with LQR (Eq. 37-39) and with SMC (Eq. 40-49) around it, on the simulated crane
(crane_sim.CranePlant, lab sensor noise, drive limits) with the UKF in the loop (without feedback the estimate
is unused and the run uses the true state, which gives the same motion). Conditions: nominal (plant = model),
true actuator time constants x1.5 ('slow-drives') or x0.5 ('fast-drives'), and a load gust ('gust').
A stream or controller that fails (SolverError, controller or plant error) gives a row with NaN metrics and
the reason under 'error'.

Fairness: ZV / ZVD lengthen the motion by T/2 / T. Every metric uses the method's own motion, which ends at
``motion_end = tf + extension``, and the same settling window after it; each run is simulated until
motion_end + settle. Metrics per run (SI units; lengths reported in mm in the table):

    path_err_max/rms  |z(t) - z_d(t)| over [0, motion_end]: tracking of the prescribed path in time
    path_dev_max      largest distance of the load from the geometric path (any time): what obstacle
                      clearance needs, and the only path measure by which a shaper can be judged at all
    final_err         |z - z_goal| at the end of the run
    residual_swing    max |phi| over [motion_end, motion_end + settle]
    completion        first time from which |z - z_goal| < 1 cm and |phi| < 0.5 deg hold to the end (NaN: never)
    peak_u, tv_u      peak and total variation of the applied commands (u_s, u_l)
    violations        samples outside the limits (commands, swing, rail, rope), crane_sc.analysis.metrics
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from scipy.spatial import cKDTree

from crane_sim.plant import Gust, PlantError

from ..core.baselines import FlatnessStream, ShapedStream
from ..core.control import ControllerError
from ..core.feasibility import min_transition_time
from ..core.feedforward import FeedforwardStream
from ..core.params import CraneParams, Limits
from ..core.solvers import SolverError, make_solver
from ..core.trajectory import PAPER_TRAJECTORIES, line, paper_trajectory
from .closed_loop import lab_plant_config, run_closed_loop
from .metrics import settling_time
from .parallel import default_jobs, run_all

__all__ = ["METHODS", "FEEDBACK", "SCENARIOS", "CONDITIONS", "Case", "make_stream", "scenario_trajectory",
           "default_cases", "run_case", "METRIC_KEYS", "run_comparison", "path_deviation", "markdown_table", "TABLE_COLUMNS", "GOAL_TOL_M", "GOAL_TOL_DEG"]

METHODS = ("gc3", "rc3", "flat", "zv", "zvd")
#: feedback name -> controller name of crane_sc.analysis.closed_loop
FEEDBACK = {"none": "sc", "lqr": "sc+lqr", "smc": "smc"}
#: scenario -> description; the trajectories are built by ``scenario_trajectory``
SCENARIOS = {
    "paper1": "trajectory 1 of Sect. 6 (line, lowers 4 -> 7 m, tf = 10 s)",
    "paper2": "trajectory 2 (line, tf = 15 s, initial trolley error 0.5 m)",
    "paper3": "trajectory 3 (semicircle over the top, tf = 9 s)",
    "fast": "trajectory 1 at its minimum feasible transition time (5.1 s)",
    "rope10": "pure travel 8 m on a 10 m rope, tf = 10 s (pendulum period 6.3 s)",
    "lift": "lifting while travelling: (4, 10) -> (12, 4) m, tf = 12 s",
}
#: condition -> (factor on the true actuator time constants, load gust on); sensor noise is on in all of them
CONDITIONS = {"nominal": (1.0, False), "slow-drives": (1.5, False), "fast-drives": (0.5, False), "gust": (1.0, True)}
#: the gust: 5 N along +x for 0.5 s from the middle of the motion (about 1.5 deg of swing at l = 5.5 m)
GUST_AMPLITUDE, GUST_DURATION = 5.0, 0.5
GOAL_TOL_M, GOAL_TOL_DEG = 0.01, 0.5
#: numeric metrics of a row (SI units: m, deg, s, m/s)
METRIC_KEYS = ("path_err_max", "path_err_rms", "path_dev_max", "final_err", "residual_swing", "peak_swing",
               "completion", "peak_u_s", "peak_u_l", "tv_u_s", "tv_u_l", "violations", "phi_est_rms")


@dataclass(frozen=True)
class Case:
    scenario: str
    condition: str
    method: str
    feedback: str

    @property
    def label(self) -> str:
        return f"{self.scenario} {self.condition} {self.method}+{self.feedback}"


@lru_cache(maxsize=None)
def scenario_trajectory(name: str):
    """(trajectory, initial trolley error in m) of a scenario in SCENARIOS."""
    p, lim = CraneParams(), Limits()
    if name in PAPER_TRAJECTORIES:
        return paper_trajectory(name), PAPER_TRAJECTORIES[name]["trolley_error"]
    if name == "fast":
        tf, _ = min_transition_time(lambda tf: paper_trajectory("paper1", tf), p, lim)
        return paper_trajectory("paper1", tf), 0.0
    if name == "rope10":
        return line((4.0, 10.0), (12.0, 10.0), 10.0, "rope10"), 0.0
    if name == "lift":
        return line((4.0, 10.0), (12.0, 4.0), 12.0, "lift"), 0.0
    raise ValueError(f"unknown scenario {name!r}; choose from {sorted(SCENARIOS)}")


def make_stream(method: str, params: CraneParams, dt: float, traj):
    """Feedforward stream of ``method`` for ``traj`` (the shapers need its start and goal rope lengths)."""
    if method in ("gc3", "rc3"):
        return FeedforwardStream(make_solver(method, params, dt))
    if method == "flat":
        return FlatnessStream(params, dt)
    if method in ("zv", "zvd"):
        return ShapedStream(params, dt, method, rope_length=0.5 * (traj.start[1] + traj.goal[1]))
    raise ValueError(f"unknown method {method!r}; choose from {METHODS}")


def default_cases(quick: bool = False) -> list:
    """The default comparison (162 runs) or the ``quick`` subset (10 runs on trajectory 1)."""
    if quick:
        return ([Case("paper1", "nominal", m, f) for m in ("gc3", "flat", "zv", "zvd") for f in ("none", "lqr")]
                + [Case("paper1", "slow-drives", m, "lqr") for m in ("gc3", "zvd")])
    cases = [Case(s, "nominal", m, f) for s in SCENARIOS for m in METHODS for f in FEEDBACK]
    cases += [Case(s, c, m, f) for s in ("paper1", "fast") for c in ("slow-drives", "fast-drives", "gust")
              for m in ("gc3", "flat", "zv", "zvd") for f in FEEDBACK]
    return cases


def path_deviation(points, path_points) -> np.ndarray:
    """Distance (m) of each point (N, 2) from the polyline through ``path_points`` (M, 2)."""
    pts, poly = np.asarray(points, float), np.asarray(path_points, float)
    _, idx = cKDTree(poly).query(pts)
    best = np.full(len(pts), np.inf)
    for j in (-1, 0):  # the two segments that meet at the nearest vertex
        a = poly[np.clip(idx + j, 0, len(poly) - 2)]
        b = poly[np.clip(idx + j, 0, len(poly) - 2) + 1]
        ab = b - a
        w = np.clip(np.einsum("ij,ij->i", pts - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        best = np.minimum(best, np.hypot(*(pts - a - w[:, None] * ab).T))
    return best


def run_case(case: Case, dt: float = 0.01, settle: float = 5.0, keep_run: bool = False,
             estimator: str = "ukf") -> dict:
    """Simulate one case and return its row of metrics (plus the LoopResult under 'run' if ``keep_run``).

    ``estimator`` ('ukf' or 'truth') is what the feedback sees; without feedback the true state is used.
    """
    t_wall = time.perf_counter()
    params, limits = CraneParams(), Limits()
    traj, trolley_error = scenario_trajectory(case.scenario)
    factor, gust = CONDITIONS[case.condition]
    dist = Gust(0.5 * traj.tf, GUST_DURATION, GUST_AMPLITUDE) if gust else None
    cfg = lab_plant_config(params, limits, dt, tau_factor=factor, disturbance=dist)
    stream = make_stream(case.method, params, dt, traj)
    extension = 0.0
    if isinstance(stream, ShapedStream):
        stream.start(0.0, traj.sample(0.0))  # to learn its extension; run_closed_loop restarts it
        extension = stream.extension
    motion_end = traj.tf + extension
    estimator = "truth" if case.feedback == "none" else estimator
    base = dict(asdict(case), estimator=estimator, tf=traj.tf, extension=extension, motion_end=motion_end, error="")
    try:
        res = run_closed_loop(traj, FEEDBACK[case.feedback], estimator, params=params, limits=limits,
                              plant_config=cfg, dt=dt, initial_trolley_error=trolley_error,
                              t_settle=extension + settle, stream=stream, metrics_tf=motion_end)
    except (SolverError, ControllerError, PlantError) as exc:
        return dict(base, **{k: math.nan for k in METRIC_KEYS}, violated="", error=f"{type(exc).__name__}: {exc}",
                    wall_s=time.perf_counter() - t_wall)
    res.meta.update(formulation=case.method, scenario=case.scenario, condition=case.condition)
    m = res.metrics   # taken over the method's own motion (metrics_tf)
    path = np.array([traj.sample(t)[0] for t in np.linspace(0.0, traj.tf, 4001)])
    goal_err = np.hypot(*(res.z - np.asarray(traj.goal)).T)
    row = dict(base, path_err_max=m["max_load_error_m"], path_err_rms=m["rms_load_error_m"],
               path_dev_max=float(path_deviation(res.z, path).max()), final_err=float(goal_err[-1]),
               residual_swing=m["residual_swing_deg"], peak_swing=m["peak_swing_deg"],
               completion=settling_time(res.t, goal_err, res.y[:, 2], 0.0, GOAL_TOL_M, GOAL_TOL_DEG),
               peak_u_s=m["peak_command_m_s"][0], peak_u_l=m["peak_command_m_s"][1],
               tv_u_s=m["command_total_variation_m_s"][0], tv_u_l=m["command_total_variation_m_s"][1],
               violations=sum(m["limit_violations"].values()),
               violated=",".join(sorted(m["limit_violations"])),
               phi_est_rms=(math.nan if estimator == "truth" else res.metrics["phi_estimate_rms_deg"]),
               wall_s=time.perf_counter() - t_wall)
    if keep_run:
        row["run"] = res
    return row


#: (header, row key, scale, format) of the markdown table
TABLE_COLUMNS = (("scenario", "scenario", None, "s"), ("condition", "condition", None, "s"),
                 ("method", "method", None, "s"), ("feedback", "feedback", None, "s"),
                 ("motion s", "motion_end", 1.0, ".1f"), ("path max mm", "path_err_max", 1e3, ".1f"),
                 ("path RMS mm", "path_err_rms", 1e3, ".1f"), ("dev max mm", "path_dev_max", 1e3, ".1f"),
                 ("final mm", "final_err", 1e3, ".1f"), ("resid. swing deg", "residual_swing", 1.0, ".3f"),
                 ("done s", "completion", 1.0, ".2f"), ("peak u_s m/s", "peak_u_s", 1.0, ".3f"),
                 ("TV u_s m/s", "tv_u_s", 1.0, ".2f"), ("TV u_l m/s", "tv_u_l", 1.0, ".2f"),
                 ("viol.", "violations", 1.0, ".0f"))


def _cell(row, key, scale, fmt) -> str:
    val = row.get(key)
    if scale is None:
        return str(val)
    if val is None or (isinstance(val, float) and math.isnan(val)):
        return "FAIL" if row.get("error") else "-"
    return format(val * scale, fmt)


def markdown_table(rows) -> str:
    """The rows as a markdown table (lengths in mm; '-' = not reached within the run, FAIL = run failed)."""
    lines = ["| " + " | ".join(c[0] for c in TABLE_COLUMNS) + " |",
             "|" + "|".join("---" if c[2] is None else "---:" for c in TABLE_COLUMNS) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r, *c[1:]) for c in TABLE_COLUMNS) + " |")
    return "\n".join(lines)


def _describe(row: dict) -> str:
    if row.get("error"):
        return f"FAILED: {row['error']}"
    return (f"path {1e3 * row['path_err_max']:.1f} mm, dev {1e3 * row['path_dev_max']:.1f} mm, residual swing "
            f"{row['residual_swing']:.3f} deg, done {row['completion']:.2f} s ({row['wall_s']:.1f} s)")


def run_comparison(cases, jobs: int | None = None, dt: float = 0.01, settle: float = 5.0, quiet: bool = False,
                   estimator: str = "ukf", stream=None, keep=()) -> list:
    """Run all cases (``jobs`` worker processes; default: up to 2) and return the rows in case order; the rows of
    the cases in ``keep`` also hold their LoopResult under 'run' (run_case's ``keep_run``).

    One progress line per finished case goes to ``stream`` (default: standard error) unless ``quiet``.
    """
    cases = list(cases)
    stream = None if quiet else (stream or sys.stderr)

    def report(i, done, row):
        if stream is not None:
            print(f"[{done:3d}/{len(cases)}] {cases[i].label}: {_describe(row)}", file=stream, flush=True)

    return run_all(run_case, [(c, dt, settle, c in keep, estimator) for c in cases],
                   jobs or default_jobs(2), report)
