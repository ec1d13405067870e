"""Soak of the whole graph (issue 5): 10 minutes of sim time with random feasible goals (seeded), re-plans while
moving, gusts on the load and the laboratory sensor noise; no memory growth, no missed cycle, no limit violation.

Opt-in (about 5 min of wall time): ``make soak`` or CRANE_SC_SOAK=1; CRANE_SC_SOAK_SECONDS sets the sim time
(default 600 s). The graph of test_faults.py: five nodes in one process, crane_sim the /clock source in lockstep,
so the memory of this process is the memory of all five nodes (sampled every 30 s of sim time as RSS, as the
number of allocated Python memory blocks, sys.getallocatedblocks, and as the number of live objects the garbage
collector tracks). The test's own records are evaluated and cleared after each goal.

Gusts are small (2 N on the 12.9 kg load for 1 s, during motion): the swing they leave is hardly observable
once the trolley stands (the rope force is even in phi: README, limits), so it is damped only while the crane moves
and each gust adds to what earlier ones left; see the printout for the load error this costs.
"""
from __future__ import annotations

import gc
import math
import os
import sys
import time

import numpy as np
import pytest
from std_srvs.srv import Trigger

from test_faults import LIM, S_NS, CraneGraph, assert_commands_safe, assert_state_within_limits

pytestmark = [pytest.mark.soak,
              pytest.mark.skipif(os.environ.get("CRANE_SC_SOAK") != "1", reason="opt-in: make soak (CRANE_SC_SOAK=1)")]

SIM_S = float(os.environ.get("CRANE_SC_SOAK_SECONDS", "600"))
WARMUP_S = 60.0          #: memory is compared with its value after this much sim time (caches, first plans)
GUST_N = 2.0             #: N, horizontal force on the 12.9 kg load for 1 s (0.16 m/s^2)


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def test_soak_ten_minutes_of_random_goals_gusts_and_noise(ros):  # noqa: F811
    rng = np.random.default_rng(2024)
    g = CraneGraph(ros, crane_sim={"gust.amplitude": GUST_N, "gust.duration": 1.0, "noise_seed": 11})
    g.clients["gust"] = ros.helper.create_client(Trigger, "/crane_sim/apply_gust")
    g.run_until(lambda: g.ctl.supervisor.state == "tracking", 20.0)
    wall0, t0 = time.monotonic(), g.t_ns
    memory = []                       # (sim s, RSS MB, allocated Python blocks, live objects)
    n = dict(goals=0, refused=0, replans=0, gusts=0, finished=0)
    reasons = []
    err_clean, err_after, force_min, windows, swing_left = 0.0, 0.0, math.inf, 0, 0.0
    sim0 = dict(g.sim.diag.counters)
    next_sample = 0.0

    def sample():
        gc.collect()
        memory.append(((g.t_ns - t0) * 1e-9, rss_mb(), sys.getallocatedblocks(), len(gc.get_objects())))

    while g.t_ns - t0 < SIM_S * S_NS:
        if (g.t_ns - t0) * 1e-9 >= next_sample:
            sample()
            next_sample += 30.0
        x, z = float(rng.uniform(8.0, 18.0)), float(rng.uniform(3.5, 7.5))
        n0 = g.goal(x, z)
        n["goals"] += 1
        g.run_until(lambda: g.events("accepted", n0) or g.events("refused", n0), 30.0)
        if g.events("refused", n0):
            n["refused"] += 1
            reasons.append(g.events("refused", n0)[0].split(": ", 1)[-1])
            continue
        t_win = g.t_ns
        gust_at = t_win + int(rng.uniform(0.5, 3.0) * S_NS) if rng.random() < 0.3 else None
        if gust_at is not None:
            g.run_until(lambda: g.t_ns >= gust_at or g.events("finished", n0), 60.0)
            if not g.events("finished", n0):
                assert g.call("gust", Trigger.Request()).success
                n["gusts"] += 1
        if rng.random() < 0.2 and not g.events("finished", n0):   # a new goal while moving: C4 re-plan
            g.run(float(rng.uniform(0.2, 1.0)))
            x, z = float(rng.uniform(8.0, 18.0)), float(rng.uniform(3.5, 7.5))
            n0 = g.goal(x, z)
            n["goals"] += 1
            n["replans"] += 1
            g.run_until(lambda: g.events("accepted", n0) or g.events("refused", n0), 30.0)
        g.run_until(lambda: g.events("finished", n0) or g.events("refused", n0) or g.events("superseded", n0), 120.0)
        n["finished"] += bool(g.events("finished", n0))
        g.run(float(rng.uniform(0.5, 2.0)))
        # evaluate this goal's window, then forget it (bounded test memory)
        err = g.load_errors(t_win)
        if n["gusts"] == 0:
            err_clean = max(err_clean, float(err.max()))
        else:
            err_after = max(err_after, float(err.max()))
        _, y, v = g.states(t_win)
        assert_state_within_limits(y, v)
        swing_left = math.sqrt(y[-1, 2] ** 2 + v[-1, 2] ** 2 * y[-1, 1] / g.sim.plant.config.params.g)
        assert_commands_safe(g.cmds)
        force_min = min(force_min, g.sim.runtime.measurement.rope_force)
        g.truth.clear()
        g.ref.clear()
        del g.cmd_times[:-1]
        windows += 1
    sample()
    wall = time.monotonic() - wall0
    sim = {k: g.sim.diag.counters[k] - sim0[k] for k in ("steps", "commands_received", "missed_steps",
                                                          "watchdog_stops", "invalid_commands")}
    sup = g.ctl.supervisor
    after = [m for m in memory if m[0] >= WARMUP_S]
    growth = (after[-1][1] - after[0][1], after[-1][2] - after[0][2], after[-1][3] - after[0][3])
    print(f"\nsoak: {(g.t_ns - t0) * 1e-9:.0f} s sim in {wall:.0f} s wall; goals {n}; {windows} windows; "
          f"load error max {1e3 * err_clean:.2f} mm until the first {GUST_N:g} N gust, {1e3 * err_after:.1f} mm "
          f"after (swing amplitude left at the end {swing_left:.4f} rad); "
          f"simulator {sim}; controller {sup.counts}; estimator resets {g.est.diag.counters['resets']}, "
          f"sc_feedforward restarts {g.ff.diag.counters['restarts']}")
    print("memory (sim s, RSS MB, Python blocks, objects): " + "; ".join(
        f"{m[0]:.0f} {m[1]:.1f} {m[2]} {m[3]}" for m in memory))
    print(f"refused: {reasons}")
    print(f"growth after {WARMUP_S:g} s: RSS {growth[0]:+.1f} MB, Python blocks {growth[1]:+d}, objects "
          f"{growth[2]:+d}")
    assert (g.t_ns - t0) * 1e-9 >= SIM_S and n["finished"] >= SIM_S / 10.0
    # no missed cycle: every step answered by one command, no lockstep timeout, no watchdog anywhere
    assert sim["missed_steps"] == 0 and sim["commands_received"] == sim["steps"] and sim["watchdog_stops"] == 0
    assert sup.state == "tracking" and sup.counts["watchdog_trips"] == 0 and sup.counts["controller_errors"] == 0
    assert g.gen.diag.counters["missed_ticks"] == 0 and g.est.diag.counters["resets"] == 0
    # no limit violation (checked per window above: commands, rail, rope, swing, velocities) and a taut rope
    assert force_min > LIM.min_rope_force
    # tracking as in the clean graph (test_graph's 5 mm) until the first gust
    assert err_clean < 5e-3, err_clean
    # memory after the warm-up: RSS within 5 MB, fewer than 5000 more Python memory blocks and tracked objects
    # (the nodes keep fixed-size ring buffers; a leak of one object per period would be 54000 over 9 min; the
    # test's own /crane/plan_status recorder keeps a few messages per goal). Measured over 10 min: +1.4 MB,
    # +720 blocks, +262 objects
    assert growth[0] < 5.0 and growth[1] < 5000 and growth[2] < 5000, growth
