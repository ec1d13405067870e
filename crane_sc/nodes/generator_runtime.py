"""The trajectory generator's policy without ROS: the reference grid, plans in and out, resync and outcomes.

- Grid (``on_tick``): period k at origin + k dt on the node clock. A tick of the same period again is a duplicate;
  a late one publishes the periods it missed first, in order, at most ``max_catch_up`` (the rest are lost and the
  feedforward restarts); a clock that went back (a restarted simulation) shifts every plan so that z_d continues in
  plan time.
- Plans (``schedule`` then ``install``): a goal or request is planned from the reference state where it will start
  (crane_sc.nodes.reference_planner.plan_job, in a worker process in the node, at once offline). At rest the plan
  starts when it is ready (the period after the next); moving, a re-plan starts ``planning.lead_time`` ahead (at
  least two periods) from the state there, and a plan that comes back after that start is refused. A request
  needs rest (a goal re-plans smoothly while moving). A newer goal supersedes one still being planned.
- Outcome: when the reference reaches the end of a plan it is ``finished`` if the latest state estimate (younger
  than resync.estimate_timeout) puts the load within planning.goal_tolerance of the goal, else ``failed``.
- Controller (``on_controller_state``, /crane/controller_state): while the feedback controller is known not to
  track, a goal or request waits (``admit``, status ``waiting``) up to planning.hold_time for it to track (an
  ~/enable whose state message is still on its way) and is then planned (``release``) or refused with the
  controller's reason; a newer one supersedes a waiting one. An armed controller (autostart) or none known (not
  crane_sc's) holds nothing. A controller that stops while a plan runs fails that plan at once (no outcome at
  its end).
- ``resync``: hold the reference where the load rests now (after a stop away from the plan), only with a recent
  estimate of a load at rest (its speed and the peak speed of its swing below resync.max_speed, its swing known).

- ``path``: the load path of a plan just installed (/crane/planned_path, for viewers): one sample per
  PATH_STEP_NS, at most PATH_POSES, and its end; an empty path after a resync.

Every outcome is a status (event, plan id, text) in ``statuses``, drained by the node (/crane/plan_status).
Times are integer ns on the node clock.
"""
from __future__ import annotations

import math

from ..core.model import load_state, output
from ..core.records import Estimate, ReferenceSample
from ..interfaces import controller_state_of
from .generator_params import planning_options
from .parameters import crane_params, limits
from .reference_planner import ReferencePlanner, goal_range_reason, is_at_rest

__all__ = ["GeneratorRuntime", "COUNTERS", "PATH_STEP_NS", "PATH_POSES"]

#: the planned path's sampling: every 0.1 s, at most 200 poses (a long plan is sampled coarser)
PATH_STEP_NS, PATH_POSES = 100_000_000, 200

COUNTERS = ("published", "accepted", "refused", "superseded", "finished", "failed", "duplicate_ticks",
            "missed_ticks", "caught_up_ticks", "clock_jumps", "resyncs")


class GeneratorRuntime:
    """See the module docstring. ``values``: the node's parameter values (crane_sc.nodes.generator_params);
    ``origin_ns``: the grid's origin on the node clock."""

    def __init__(self, values: dict, dt_ns: int, origin_ns: int):
        self.dt_ns, self.origin_ns = int(dt_ns), int(origin_ns)
        self.configure(values)
        self.planner = ReferencePlanner((values["initial_load.x"], values["initial_load.z"]))
        self.k_last = None
        self.generation = 0          # bumped by every plan or resync: a plan computed before is superseded
        self.plan_id = 0
        self.latest_estimate = None  # (arrival ns, Estimate) of the latest valid state estimate
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.statuses = []           # (event, plan id, text), drained by the node
        self.last_status = ""
        self.controller = None       # (state, text) of the controller's last /crane/controller_state, None: unknown
        self.held = None             # (deadline ns, pid, what, job, need_rest) of the request waiting for it
        self._failed = set()         # plans failed before their end (the controller stopped): no outcome then
        self.path = None             # (times ns, loads) of the plan installed last, () after a resync; node takes it

    def configure(self, v: dict) -> None:
        """The values that may change at run time."""
        self.values = v
        self.crane, self.limits, self.options = crane_params(v), limits(v), planning_options(v)
        self.lead_ticks = max(2, math.ceil(v["planning.lead_time"] / (self.dt_ns * 1e-9) - 1e-9))

    def new_id(self) -> int:
        self.plan_id += 1
        return self.plan_id

    def status(self, event: str, pid: int, text: str, count: bool = True) -> None:
        """A plan status; counted under its event (accepted, refused, ...) unless ``count`` is false."""
        self.last_status = f"{event} {pid}: {text}"
        self.statuses.append((event, pid, text))
        if count and event in self.counts:
            self.counts[event] += 1

    # ------------------------------------------------------------------------------------------ grid
    def on_tick(self, now_ns: int) -> list:
        """The references to publish for a tick at now_ns: [ReferenceSample] (points (3, 5, 2): z_d and four
        derivatives at t, t + dt, t + 2 dt), the periods missed first."""
        k = (now_ns - self.origin_ns) // self.dt_ns
        out = []
        if self.k_last is not None:
            if k == self.k_last:
                self.counts["duplicate_ticks"] += 1
                return out
            if k < self.k_last:   # the clock went back (sim restarted): keep z_d continuous in plan time
                self.planner.shift((k - self.k_last - 1) * self.dt_ns)
                self.generation += 1   # a plan being computed refers to the old time line
                self.counts["clock_jumps"] += 1
            elif k > self.k_last + 1:
                missed = k - self.k_last - 1
                caught = min(missed, self.values["max_catch_up"])
                self.counts["missed_ticks"] += missed - caught
                self.counts["caught_up_ticks"] += caught
                out.extend(self._period(j) for j in range(k - caught, k))   # the periods missed first, in order
        self.k_last = k
        out.append(self._period(k))
        return out

    def _period(self, k: int) -> ReferenceSample:
        t_ns = self.origin_ns + k * self.dt_ns
        finished = self.planner.advance(t_ns)
        ref = ReferenceSample(t_ns, self.planner.samples(t_ns, self.dt_ns, 3))
        for pid in finished:
            if pid in self._failed:
                self._failed.discard(pid)
                continue
            self._outcome(pid, ref.points[0][0], t_ns)
        self.counts["published"] += 1
        return ref

    def next_tick(self, now_ns: int) -> int:
        if self.k_last is not None:
            return self.k_last + 1
        return (now_ns - self.origin_ns) // self.dt_ns + 1

    def next_period_ns(self, now_ns: int) -> int:
        """The node-clock time of the next period the grid will publish."""
        return self.origin_ns + self.next_tick(now_ns) * self.dt_ns

    def _outcome(self, pid: int, goal, t_ns: int) -> None:
        """The reference reached the end of plan ``pid``: finished if the estimated load is at the goal, else
        failed (a plan used to be reported finished while the crane stood still)."""
        goal_text = "({:.3f}, {:.3f}) m".format(*goal)
        latest = self.latest_estimate
        if latest is None or t_ns - latest[0] > self.values["resync.estimate_timeout"] * 1e9:
            self.status("failed", pid, f"the reference is at rest at {goal_text}, but there is no recent state "
                                       "estimate to tell where the load is")
            return
        x2, z2 = output(latest[1].y)
        off = math.hypot(x2 - goal[0], z2 - goal[1])
        where = f"load at ({x2:.3f}, {z2:.3f}) m, {1e3 * off:.0f} mm from the goal {goal_text} (estimate)"
        if off <= self.values["planning.goal_tolerance"]:
            self.status("finished", pid, f"at rest at {goal_text}; {where}")
        else:
            self.status("failed", pid, f"the reference reached {goal_text} but the crane did not follow: {where}")

    # ------------------------------------------------------------------------------------------ estimates
    def on_estimate(self, now_ns: int, est: Estimate) -> str | None:
        """A state estimate; the reason it is not kept (stale or future stamp, no rope), or None."""
        if abs(now_ns - est.t_ns) > self.values["resync.estimate_timeout"] * 1e9:
            return "stamp too far from the clock"
        if not est.y[1] > 0.0:   # the resync's load position and swing need a rope
            return f"rope length {est.y[1]!r} m is not positive"
        self.latest_estimate = (min(now_ns, est.t_ns), est)
        return None

    def load_estimate(self):
        """(arrival ns, load (x, z) in m (Eq. 50), load speed in m/s, peak load speed of the swing in m/s) of the
        latest valid estimate, or None."""
        if self.latest_estimate is None:
            return None
        arrival, est = self.latest_estimate
        y, v = est.y, est.v
        x2, z2, dx2, dz2 = load_state(y, v)
        # peak load speed of the swing (pendulum of length l, omega = sqrt(g / l)): at a turning point of the
        # swing the load stands still for an instant, far from where it will hang at rest
        swing = y[1] * math.hypot(math.sqrt(self.crane.g / y[1]) * y[2], v[2])
        return arrival, (x2, z2), math.hypot(dx2, dz2), swing

    # ------------------------------------------------------------------------------------------ the controller
    def on_controller_state(self, now_ns: int, text: str) -> None:
        """The feedback controller's state ('<state>: <reason>', crane_sc.interfaces.CONTROLLER_STATES); a stop
        fails the plans that run or wait to start at once."""
        state = controller_state_of(text)
        self.controller = (state, text)
        if state in ("stopping", "stopped"):
            for pid in self.planner.plan_ids(now_ns):
                if pid not in self._failed:
                    self._failed.add(pid)
                    self.status("failed", pid, f"the controller stopped while the plan ran ({text})")

    def _not_tracking(self) -> str | None:
        """The controller's state text while it is known not to track (armed: it will), else None."""
        if self.controller is None or self.controller[0] in ("tracking", "armed"):
            return None
        return self.controller[1]

    def admit(self, now_ns: int, pid: int, what: str, job, need_rest: bool) -> bool:
        """True: plan ``pid`` now (``schedule``); False: it waits for the controller (module docstring). A
        waiting one is superseded either way."""
        if self.held is not None:
            self.status("superseded", self.held[1], f"{self.held[2]}: a newer goal or request arrived first")
            self.held = None
        why = self._not_tracking()
        if why is None:
            return True
        hold = self.values["planning.hold_time"]
        self.held = (now_ns + int(round(hold * 1e9)), pid, what, job, need_rest)
        self.status("waiting", pid, f"{what}: the controller does not track ({why}); it is planned once it tracks "
                                    f"(~/enable), refused after {hold:g} s")
        return False

    def release(self, now_ns: int):
        """(pid, what, job, need_rest) of the waiting request to plan now that the controller tracks, else None
        (refused once planning.hold_time is over)."""
        if self.held is None:
            return None
        deadline, pid, what, job, need_rest = self.held
        if self._not_tracking() is None:
            self.held = None
            return pid, what, job, need_rest
        if now_ns >= deadline:
            self.held = None
            self.status("refused", pid, f"{what}: the controller did not track within "
                                        f"{self.values['planning.hold_time']:g} s ({self.controller[1]}); call "
                                        "/feedback_controller/enable first")
        return None

    # ------------------------------------------------------------------------------------------ plans
    def schedule(self, now_ns: int, pid: int, what: str, need_rest: bool):
        """Prepare the planning of plan ``pid``: (reference state to plan from, t_start or None: when ready,
        generation) or None after a refusal status."""
        t_probe = self.next_period_ns(now_ns)
        idle = not self.planner.busy(t_probe) and is_at_rest(self.planner.sample(t_probe))
        if need_rest and not idle:
            self.status("refused", pid, f"{what}: a plan is running; wait until it finishes or send a /crane/goal")
            return None
        # at rest the plan does not depend on its start time (start when ready); moving, it must start at a fixed
        # time from the state there
        t_start = None if idle else t_probe + self.lead_ticks * self.dt_ns
        initial = self.planner.sample(t_probe if idle else t_start)
        self.generation += 1
        self.status("planning", pid, what)
        return initial, t_start, self.generation

    def install(self, now_ns: int, pid: int, what: str, plan, error: str | None, t_start, generation: int,
                elapsed_s: float = 0.0) -> int | None:
        """The planning of ``pid`` ended (``plan`` or the refusal ``error``): install it if still wanted and still
        in time; its start (ns) if installed (status accepted, with the start time), else None."""
        if generation != self.generation:
            self.status("superseded", pid, f"{what}: a newer goal arrived first")
            return None
        if error is not None:
            self.status("refused", pid, f"{what}: {error}")
            return None
        first = self.next_period_ns(now_ns) + self.dt_ns
        if t_start is None:
            t_start = first
        elif first > t_start:
            self.status("refused", pid, f"{what}: planning took {elapsed_s:.3f} s of wall time and missed the planned "
                                        f"start by {(first - t_start) * 1e-9:.3f} s of node time (raise "
                                        "planning.lead_time)")
            return None
        plan.plan_id = pid
        self.planner.install(plan, t_start)
        self.path = self._path(t_start, int(round(plan.tf * 1e9)))
        self.status("accepted", pid, f"{plan.description}; starts at t = {t_start * 1e-9:.3f} s (planned in "
                                     f"{elapsed_s * 1e3:.0f} ms)")
        return t_start

    def goal_reason(self, goal) -> str | None:
        return goal_range_reason(goal, self.limits)

    # ------------------------------------------------------------------------------------------ resync
    def resync(self, now_ns: int) -> tuple:
        """Hold the reference where the load rests (module docstring): (True, message) or (False, why not)."""
        v = self.values
        est = self.load_estimate()
        outside = None if est is None else goal_range_reason(est[1], self.limits)
        if est is None or now_ns - est[0] > v["resync.estimate_timeout"] * 1e9:
            return False, "no recent state estimate: cannot tell where the load is"
        if est[2] > v["resync.max_speed"]:
            return False, f"the load still moves at {est[2]:.3f} m/s; stop the crane first"
        if est[3] > v["resync.max_speed"]:
            return False, (f"the load swings (peak speed {est[3]:.3f} m/s); wait until the swing is damped "
                           "(feedback_controller stop.damp_swing)")
        std = self.latest_estimate[1].std
        if std is not None and std[2] > v["resync.max_swing_std"]:
            return False, (f"the swing is unknown (estimate std {std[2]:.3g} rad): feedback_controller ~/damp "
                           "resolves it with a small trolley motion")
        if outside:
            return False, "load outside the workspace: " + outside
        self.generation += 1   # plans being computed refer to the old reference
        self.planner.hold(est[1])
        self.path = ((), ())
        self.counts["resyncs"] += 1
        self.status("accepted", self.new_id(), "resync: at rest at ({:.3f}, {:.3f}) m".format(*est[1]), count=False)
        return True, "holding at ({:.3f}, {:.3f}) m".format(*est[1])

    def _path(self, t_start: int, duration_ns: int) -> tuple:
        step = max(PATH_STEP_NS, -(-duration_ns // PATH_POSES))
        times = [t_start + min(k * step, duration_ns) for k in range(-(-duration_ns // step) + 1)]
        return times, [tuple(map(float, self.planner.sample(t)[0])) for t in times]

    def drain_statuses(self):
        """The statuses since the last call (the node asks every tick: nothing allocated when there are none)."""
        if not self.statuses:
            return ()
        out, self.statuses = self.statuses, []
        return out
