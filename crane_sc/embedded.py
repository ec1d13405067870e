"""The whole control graph of one period as one object, without ROS: for another simulator or a PLC gateway.

``EmbeddedController`` runs, once per control period and in this order, what the four controller nodes run
(trajectory generator, servo-constraint feedforward, swing estimator, feedback controller), with the same objects
and the same parameters: the reference planner (crane_sc.nodes.reference_planner), the feedforward stream and its
recovery rules (crane_sc.nodes.feedforward_stream), the UKF and its policy (crane_estimator.runtime) and the
feedback law with its supervisor (watchdog, supervision, swing-aware stops; crane_sc.nodes.feedback_supervisor).
Each is built from the node's own parameter table (the ``SPECS`` of the params modules in crane_sc.registry), so a
value means here what it means in the node graph, and a params file of the graph configures it unchanged::

    from crane_sc.embedded import EmbeddedController, Measurement

    ctrl = EmbeddedController(params_file="config/industrial_crane.yaml", params={"mode": "smc"})
    cmd = ctrl.step(t0, read_driver())   # a Measurement; the load at rest at initial_load (or resync() later)
    ok, why = ctrl.enable()              # tracking starts from a consistent state, as ~/enable
    ctrl.goal(25.0, 9.0)                 # or ctrl.request(...), ctrl.follow(trajectory); refused: PlanRefused
    while True:                          # every dt = 1 / rate_hz, on the driver's clock
        cmd = ctrl.step(t, read_driver())          # -> Command: u = (u_s, u_l) in m/s, held until the next step
        write_driver(cmd.u)

One ``step(t, measurement)`` is one period at time t (s, the driver's clock; rounded to the nearest period of the
grid that starts at the first step):

1. the generator's reference for the period (and, after missed periods, those missed first, as the node catches
   up) -> one servo-constraint step -> the feedforward u_d, y_d, v_d, v_d' for [t, t + dt);
2. the measurement (s, l, s', l', rope force, and the swing sensor's angle where the crane has one) -> the UKF,
   predicted with the command the drives held since the previous step -> the state estimate;
3. the feedback controller answers the estimate with the command for [t, t + dt) (tracking, a stop plan, the
   ramp, the damped hold); with no estimate in a period (a rejected measurement) its timer coasts on the
   feedforward, and after ``input_timeout`` the watchdog stops the crane, swing-aware where it can;
4. the command goes back to the estimator as the drives' command for its next prediction.

Bad input never raises from ``step``: a measurement that is not finite, a stamp that does not advance or a
rejected reference is counted (``diagnostics()``), its reason kept (``rejections``), and the period goes on as the node
graph would (coast, then a stop ending on an exact zero command). Wrong types and bad parameters raise at once
(ConfigurationError, TypeError). Times are seconds in the API and integer ns inside (the nodes' stamps).
"""
from __future__ import annotations

import math
from collections import deque

import yaml

from crane_estimator.params import SPECS as ESTIMATOR_SPECS
from crane_estimator.params import estimator_from_params, settings_from_params
from crane_estimator.params import validate as validate_estimator
from crane_estimator.runtime import EstimatorRuntime, MeasurementRejected

from .core.model import output
from .core.solvers import SolverError
from .nodes.feedback_params import SPECS as FEEDBACK_SPECS
from .nodes.feedback_params import build_law, supervisor_settings
from .core.records import Command, ForceSample, JointSample, Measurement
from .nodes.feedback_supervisor import TRACKING, FeedbackSupervisor, InputRejected
from .nodes.feedforward_params import SPECS as FEEDFORWARD_SPECS
from .nodes.feedforward_params import solver_from_params
from .nodes.feedforward_params import validate as validate_feedforward
from .nodes.feedforward_stream import ReferenceFollower, ReferenceRejected
from .nodes.generator_params import SPECS as GENERATOR_SPECS
from .nodes.generator_params import validate as validate_generator
from .nodes.generator_runtime import GeneratorRuntime
from .nodes.parameters import ConfigurationError, crane_params, dt_ns, file_values, limits, seconds_ns, spec_values
from .registry import NODES as REGISTRY
from .nodes.reference_planner import Plan, PlanRefused, check_plan, is_at_rest, plan_job

__all__ = ["EmbeddedController", "Measurement", "Command", "PlanRefused", "ConfigurationError", "NODES"]

#: the nodes this object runs, each with its parameter table and cross-field rule
NODES = {"trajectory_generator": (GENERATOR_SPECS, validate_generator),
         "sc_feedforward": (FEEDFORWARD_SPECS, validate_feedforward),
         "swing_estimator": (ESTIMATOR_SPECS, validate_estimator),
         "feedback_controller": (FEEDBACK_SPECS, None)}
#: parameters that must agree between the nodes (one crane, one period, one set of limits)
_SHARED_PREFIXES = ("crane.", "limits.", "hardware.", "driver.")


def _problem(m) -> tuple | None:
    """(kind, reason) if ``m`` is not a usable Measurement, else None."""
    if not isinstance(m, Measurement):
        raise TypeError(f"step() needs a crane_sc.core.records.Measurement, got {type(m).__name__}")
    for name in ("s", "l", "ds", "dl"):
        x = getattr(m, name)
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            return "nonfinite", f"measurement {name} = {x!r} is not a finite number"
    return None


class EmbeddedController:
    """The controller nodes' period in one object; see the module docstring.

    ``params``: ``name -> value`` given to every node that declares the name (as the ``/**`` section of a params
    file does), or ``node -> {name: value}`` for one node; ``params_file``: a params file of the node graph (its
    ``/**`` and per-node sections). ``params`` win over the file. A name no node declares, or a value a node would
    refuse, raises ConfigurationError with the reason; so does a shared parameter (crane.*, limits.*, driver.*,
    rate_hz) that differs between the nodes.
    """

    def __init__(self, params: dict | None = None, params_file: str | None = None, history: int = 50):
        self.values = self._values(params or {}, params_file)
        self._history = int(history)
        self.reset()

    # ------------------------------------------------------------------------------------------ set-up
    @staticmethod
    def _values(params: dict, params_file: str | None) -> dict:
        doc = {}
        if params_file is not None:
            with open(params_file) as f:
                doc = yaml.safe_load(f) or {}
        given = {node: file_values(doc, node) for node in NODES}
        # (use_sim_time is rclpy's own: here the caller's clock is the time base)
        everyone = {s.name for n in REGISTRY for s in n.specs()} | {"use_sim_time"}
        unknown = sorted(set(file_values(doc, "/**")) - everyone)
        for node in NODES:   # a typo in the file would be lost without a word (rclpy ignores undeclared names)
            section = file_values({node: doc.get(node)}, node) if isinstance(doc, dict) else {}
            unknown += [f"{node}.{k}" for k in section if k not in {s.name for s in NODES[node][0]}]
        if unknown:
            raise ConfigurationError(f"{params_file}: parameters no node declares: {', '.join(unknown)}")
        for key, value in params.items():
            if key in NODES and isinstance(value, dict):
                given[key].update(value)
                continue
            takers = [n for n, (specs, _) in NODES.items() if any(s.name == key for s in specs)]
            if not takers:
                raise ConfigurationError(f"no node declares parameter {key!r}")
            for n in takers:
                given[n][key] = value
        out = {}
        for node, (specs, validate) in NODES.items():
            declared = {s.name for s in specs}
            # a params file's /** section holds the rows of every node: each node takes those it declares
            mine = {k: v for k, v in given[node].items() if k in declared}
            out[node] = spec_values(specs, mine, node, validate)
        for node, v in out.items():
            for other, w in out.items():
                for key in v.keys() & w.keys():
                    if (key == "rate_hz" or key.startswith(_SHARED_PREFIXES)) and v[key] != w[key]:
                        raise ConfigurationError(f"{key} differs between {node} ({v[key]!r}) and {other} "
                                                 f"({w[key]!r}); the nodes of one crane share it")
        return out

    def reset(self) -> None:
        """Start afresh: new planner, solver, filter and controller from the parameters; the next ``step`` is the
        first (its measurement initialises the filter; the reference rests at initial_load.x, z)."""
        gen, ffv, est, fb = (self.values[n] for n in NODES)
        self.dt_ns = dt_ns(fb)
        self.dt = self.dt_ns * 1e-9
        self.crane, self.limits = crane_params(gen), limits(gen)
        self.follower = ReferenceFollower(solver_from_params(ffv), self.dt_ns, seconds_ns(ffv["stamp_tolerance"]))
        self.estimator = EstimatorRuntime(estimator_from_params(est), settings_from_params(est))
        # each step is one period of the caller's clock: periods without a command are judged on the stamps, as
        # in the graph under sim time (Supervision.stamp_clock), so a rejected measurement coasts at once
        self.supervisor = FeedbackSupervisor(build_law(fb), self.dt_ns, seconds_ns(fb["stamp_tolerance"]),
                                             autostart=fb["autostart"], **supervisor_settings(fb, sim_time=True))
        self.generator = None         # GeneratorRuntime, from the first step (its grid's origin)
        self.t_ns = None              # stamp of the last step
        self.last_estimate = None     # crane_estimator.runtime.Estimate of the last fused period
        self.last_command = None      # Command of the last step
        self.last_feedforward = None  # FeedforwardSample of the last period
        self.plan_start = None        # start of the last plan installed, s
        self.plan_status = deque(maxlen=self._history)  # (event, plan id, text) as /crane/plan_status has them
        self.outcomes = deque(maxlen=self._history)     # (plan id, 'finished' | 'failed', text)
        self.rejections = deque(maxlen=self._history)   # (t in s, input, kind, reason)
        self.events = deque(maxlen=self._history)       # (level, text) of the estimator and the controller
        self.counts = {"steps": 0}
        self._reported = None

    # ------------------------------------------------------------------------------------------ one period
    def step(self, t: float, measurement: Measurement) -> Command:
        """One control period at time ``t`` in s (module docstring); returns the command to hold until the next."""
        problem = _problem(measurement)
        now = int(round(float(t) * 1e9))
        self.counts["steps"] += 1
        if self.generator is None:
            if problem is not None:   # nothing to start from: no command but zero
                self._reject(now, "measurement", *problem)
                return self._answer(now, None)
            # the grid starts here; the reference rests where the generator's initial_load says until the first
            # plan, as the node's does (a crane elsewhere: enable() refuses, resync() holds it where the load rests)
            self.generator = GeneratorRuntime(self.values["trajectory_generator"], self.dt_ns, now)
        self.t_ns = now
        cmd = self._references(now)
        if problem is None:
            cmd = self._measure(now, measurement) or cmd
        else:
            self._reject(now, "measurement", *problem)
        tick = self.supervisor.tick(now)
        return self._answer(now, cmd or tick)

    def _references(self, now: int) -> Command | None:
        """The generator's references of the periods up to ``now`` (those missed first, as the node catches up)
        through the feedforward into the supervisor."""
        # (the caller's time is rounded to the nearest period of the grid: a clock that jitters stays on it)
        refs = self.generator.on_tick(now + self.dt_ns // 2)
        cmd = None
        for ref in refs:
            try:
                ff = self.follower.on_reference(ref)
            except (ReferenceRejected, SolverError) as exc:
                self._reject(now, "reference", getattr(exc, "kind", "solver_error"), str(exc))
                continue
            self.last_feedforward = ff
            cmd = self.supervisor.on_feedforward(now, ff) or cmd
        self._statuses()
        return cmd

    def _statuses(self) -> None:
        for event, pid, text in self.generator.drain_statuses():
            self.plan_status.append((event, pid, text))
            if event in ("finished", "failed"):
                self.outcomes.append((pid, event, text))

    def _measure(self, now: int, m: Measurement) -> Command | None:
        est_rt, sup = self.estimator, self.supervisor
        try:
            est_rt.on_rope_force(now, ForceSample(now, float(m.rope_force)))
        except (MeasurementRejected, TypeError, ValueError) as exc:
            self._reject(now, "rope_force", getattr(exc, "kind", "nonfinite"), str(exc))
        try:   # (an invalid swing reading is counted by the runtime and the sample fused without it)
            est = est_rt.on_joint_states(now, JointSample(now, (float(m.s), float(m.l)), (float(m.ds), float(m.dl)),
                                                          m.swing))
        except MeasurementRejected as exc:
            self._reject(now, "measurement", exc.kind, str(exc))
            est = None
        self.events.extend(est_rt.drain_events())
        if est is None:
            return None
        self.last_estimate = est
        self.generator.on_estimate(now, est)   # (the node subscribes to it too)
        fb, ukf = self.values["feedback_controller"], est_rt.ukf
        sup.a_d = ukf.disturbance_accel if fb["disturbance.compensate"] else 0.0
        if fb["drives.use_estimate"] and ukf.tracks_drives:
            sup.law.set_drive_time_constants(*ukf.identified_time_constants())
        try:
            return sup.on_estimate(now, est)
        except InputRejected as exc:
            self._reject(now, "estimate", exc.kind, str(exc))
            return None

    def _answer(self, now: int, cmd: Command | None) -> Command:
        if cmd is None:   # nothing new this period: the drives hold the last command
            cmd = Command(self.supervisor.previous, "hold", None, False)
        if self.generator is not None:
            self.estimator.on_command(now, cmd.u)
        state = (self.supervisor.state, self.supervisor.reason)
        if state != self._reported:
            self._reported = state
            self.events.append(("info" if state[0] == TRACKING else "warn", f"{state[0]}: {state[1]}"))
        self.last_command = cmd
        return cmd

    def _reject(self, now: int, what: str, kind: str, reason: str) -> None:
        key = f"rejected_{what}_{kind}"
        self.counts[key] = self.counts.get(key, 0) + 1
        self.rejections.append((now * 1e-9, what, kind, reason))

    # ------------------------------------------------------------------------------------------ operator
    def enable(self) -> tuple:
        """Start tracking (the controller's ~/enable): (True, message) or (False, the reason)."""
        if self.t_ns is None:
            return False, "no step yet: nothing measured"
        return self.supervisor.enable(self.t_ns)

    def stop(self, reason: str = "stopped by the caller") -> None:
        """A controlled stop (swing-aware where the inputs allow it), as ~/stop; enable() starts again."""
        self.supervisor.stop(reason)

    def goal(self, x: float, z: float) -> str:
        """Plan the load to rest at (x, z) in m, as /crane/goal (at rest: from the period after the next; moving: a
        smooth re-plan planning.lead_time ahead); returns the plan's description, the start is ``plan_start``.
        Raises PlanRefused with the reason (out of range, infeasible, not tracking). A goal where the reference
        rests is no move: its message says so."""
        goal = (float(x), float(z))
        self._require_tracking()
        reason = self.generator.goal_reason(goal)
        if reason:
            raise PlanRefused(reason)
        t_next = self.generator.next_period_ns(self.t_ns)
        rest = self.planner.sample(t_next)
        if not self.planner.busy(t_next) and is_at_rest(rest) and math.dist(rest[0], goal) < 1e-6:
            return "already at rest at the goal ({:.3f}, {:.3f}) m".format(*goal)
        return self._plan(f"goal ({goal[0]:.3f}, {goal[1]:.3f}) m", ("goal", goal), need_rest=False)

    def request(self, text: str) -> str:
        """Plan a request of the generator's grammar (e.g. 'paper1', 'semicircle R TF DIR'), as /crane/
        trajectory_request (only at rest); returns the plan's description or raises PlanRefused."""
        self._require_tracking()
        return self._plan(f"request {str(text).strip()!r}", ("request", str(text)), need_rest=True)

    def follow(self, trajectory, name: str = "trajectory") -> str:
        """Run a load trajectory of one's own (crane_sc.core.trajectory: ``sample(t)`` -> (5, 2), ``tf``) as a plan:
        it must start at rest where the reference rests (within planning.start_tolerance) and keep every limit on
        the control grid, as the generator checks its plans. Returns the description; PlanRefused with the
        reason."""
        self._require_tracking()
        gen = self.generator
        pid = gen.new_id()
        prepared = gen.schedule(self.t_ns, pid, name, need_rest=True)
        if prepared is None:
            return self._refused()
        initial, t_start, generation = prepared
        start = trajectory.sample(0.0)
        off = math.dist(initial[0], start[0])
        error = None
        if not is_at_rest(start) or off > gen.options.start_tolerance:
            error = f"it does not start at rest where the load rests ({off:.4f} m away, or moving): goal() first"
        else:
            try:
                check_plan(trajectory, self.crane, self.limits, self.dt)
            except PlanRefused as exc:
                error = str(exc)
        plan = Plan([trajectory], f"{name} in {trajectory.tf:.2f} s")
        return self._installed(gen.install(self.t_ns, pid, name, plan, error, t_start, generation), plan)

    def _require_tracking(self) -> None:
        if self.generator is None:
            raise PlanRefused("no step yet: the load position is unknown")
        if self.supervisor.state != TRACKING:
            raise PlanRefused(f"the controller is not tracking ({self.supervisor.state}: {self.supervisor.reason}); "
                              "enable() first")

    def _plan(self, what: str, job: tuple, need_rest: bool) -> str:
        """The generator's scheduling and installation (GeneratorRuntime) around plan_job, run at once."""
        gen = self.generator
        pid = gen.new_id()
        prepared = gen.schedule(self.t_ns, pid, what, need_rest)
        if prepared is None:
            return self._refused()
        initial, t_start, generation = prepared
        plan, error, _ = plan_job(job[0], job[1], initial, gen.crane, gen.limits, gen.options, self.dt)
        return self._installed(gen.install(self.t_ns, pid, what, plan, error, t_start, generation), plan)

    def _installed(self, t_start, plan) -> str:
        if t_start is None:
            return self._refused()
        self.plan_start = t_start * 1e-9
        self._statuses()
        return plan.description

    def _refused(self):
        last = self.generator.last_status
        self._statuses()
        raise PlanRefused(last.split(": ", 1)[1] if ": " in last else last)

    def resync(self) -> tuple:
        """Hold the reference where the load rests now (the generator's ~/resync, after a stop away from the
        plan): (True, message) or (False, why not: no recent estimate, the load moves or swings, its swing is
        unknown, it is outside the workspace)."""
        if self.generator is None:
            return False, "no step yet"
        ok, why = self.generator.resync(self.t_ns)
        self._statuses()
        return ok, why

    @property
    def planner(self):
        """The generator's ReferencePlanner (the desired load trajectory on the step clock), None before a step."""
        return None if self.generator is None else self.generator.planner

    # ------------------------------------------------------------------------------------------ state
    @property
    def state(self) -> str:
        """The controller's state: tracking, stopping or stopped."""
        return self.supervisor.state

    @property
    def reason(self) -> str:
        return self.supervisor.reason

    @property
    def load_position(self) -> tuple | None:
        """The estimated load position (x, z) in m (Eq. 50), None before the first estimate."""
        return None if self.last_estimate is None else output(self.last_estimate.y)

    def diagnostics(self) -> dict:
        """Every counter: this object's, the generator's (``generator.``), the estimator's (``estimator.``) and the
        controller's (``controller.``)."""
        out = dict(self.counts)
        if self.generator is not None:
            out.update({f"generator.{k}": v for k, v in self.generator.counts.items()})
        out.update({f"estimator.{k}": v for k, v in self.estimator.counts.items()})
        out.update({f"controller.{k}": v for k, v in self.supervisor.counts.items()})
        return out
