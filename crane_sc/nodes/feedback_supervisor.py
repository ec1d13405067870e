"""The feedback controller's logic without ROS: input matching, the tracking / stopping / stopped state machine,
watchdog, supervision, swing-aware stops, damping and the operator's requests.

Matching (crane_sc.nodes.feedforward_matching): one command per state estimate, computed with the feedforward
sample of its period, advanced to the estimate's stamp if the grids are offset; whichever input arrives last
triggers it.

States
- TRACKING: the FeedbackLaw follows the feedforward. Entered only by ``enable`` (or ``autostart``, armed until
  the first start or stop) from a consistent state: both inputs fresh, the estimate within ``EnableTolerances``
  of the desired state, its swing known (std below ``max_swing_std``) and no foreign command publisher.
- STOPPING: a swing-aware stop (crane_sc.nodes.feedback_stop.PlannedStop, issue 10 case 7): the load follows a
  stop trajectory planned from the desired state at the stop, with the law on a verified estimate and open loop
  (u = u_d) otherwise, one command per period from the estimates or, when they stop, from the tick.
- STOPPED: the command ramps to zero through the law's CommandLimiter (within the rate limits) and ends on an
  exact zero, which is held (``hold_when_stopped``); then, if allowed, the damped hold (below).
Every stop while TRACKING (``stop``, the watchdog, supervision, a controller error) is a swing-aware stop when the
inputs allow it: a feedforward to plan from, the estimate near the desired state (the crane is where the plan
says) and a feasible stop within the limits and the rail; otherwise the plain ramp. A stop for a reason that
invalidates the plan (tracking error, saturation, foreign commands, a clock jump) always ramps. A fault stop
stays until the next ``enable``.

Watchdog. An input older than ``input_timeout`` (node clock; by arrival or by stamp: a delayed stream is stale
too) trips it whichever call sees it first (``_gaps``). Until then a late estimate does not leave the driver
without a command: a tick finding no command for ``dt + coast_grace`` coasts, u = u_d(now) + the last feedback
correction (the feedforward alone tracks to millimetres; the estimator also publishes predictions through late
measurements), so no single late or lost sample stops a moving crane and the driver's watchdog only fires when the
controller is dead. After a gap without commands beyond ``driver_timeout`` + ``input_timeout`` (a stalled
process, a restarted driver or clock source) the ramp continues from where the driver's watchdog and the drives'
acceleration limit have brought the drives, not from the last command. Likewise when estimates come back after a
spell longer than ``driver_timeout`` while not tracking (a lost link between controller and driver) and the drives
do not follow the last command (the driver's watchdog stopped them): a stop plan in progress is abandoned and the
ramp goes on from the measured drive speeds where they are nearer zero, so what was commanded blind never moves
the crane again; the estimator predicted with commands the drives did not get, so no damped hold follows either.

Supervision while tracking and stopping (issue 10, case 8): the load position of the estimate more than
``max_tracking_error`` from the desired one, the command saturated for ``max_saturation`` in a row, a feedforward
beyond this controller's velocity limits (the plan was made with other limits) or a swing estimate that became
unknown stop the crane with the reason.

Damped hold (``damp_swing``, after a stop from tracking) and damp-only requests (``damp``): a stop at speed leaves
the load swinging and the model has no damping of its own. Once the command is zero and while estimates with a
known swing arrive, the law's damping LQR (FeedbackLaw.damp_command, in the lqr and smc modes; ``sc`` has no
feedback) holds the rest state y = (s_h, l_h, 0), v = 0 where the drives came to rest and damps the swing, one
command per estimate. ``damp`` starts the same from any
stop, with probes while the swing is unknown (crane_sc.nodes.feedback_stop.DampRequest), and reports when the
load is at rest so that the generator's ``~/resync`` succeeds. A stale estimate ends the hold (plain ramp to zero)
until the next ``enable`` or ``damp``.

Freshness: an estimate stamped more than ``input_timeout`` before the clock is dropped; one that arrives a period
or more after its stamp is compared with the desired state of its stamp, but the command, held from now on, gets
the feedforward u_d, dv of now (a late feedforward costs about 12 mm per period on trajectory 1). A period
in which a tick already commanded (coast, stop plan, ramp) gets no second command from an estimate arriving in it in
sim time (the lockstep simulator would step twice; in real time the driver simply takes the newer command).

Activation (``activate`` / ``deactivate``; the node's lifecycle, crane_sc.nodes.feedback_controller): an inactive
supervisor may not move the crane. ``deactivate`` stops it as ``stop`` does (swing-aware where the inputs allow it)
and lets the command end on an exact zero; from then on nothing is emitted - not the held zero, no damped hold,
no arming - and ``enable`` and ``damp`` are refused until ``activate``. A supervisor is active from construction
unless ``active`` is false.

Disturbance (``a_d``, m/s^2, set by the caller from the estimator's disturbance estimate; 0: none): the law holds
the leaned load on the path (FeedbackLaw), and ``enable`` compares the estimate with the leaned desired state.

Times are integer ns on the node clock; physical values SI with y = (s, l, phi).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..core.control import ControllerError
from ..core.records import Command, Estimate, FeedforwardSample
from ..core.model import drive_speed_lags, output
from ..core.solvers import SolverError
from .feedback_stop import DampRequest, plan_stop_from, probe_planner, swing_peak_speed
from .feedforward_matching import MATCH, WAIT, FeedforwardBuffer, InputRejected, advance

__all__ = ["FeedbackSupervisor", "EnableTolerances", "Supervision", "DampSettings", "Command", "InputRejected",
           "STOPPED", "TRACKING", "STOPPING"]

STOPPED, TRACKING, STOPPING = "stopped", "tracking", "stopping"
_INACTIVE = "the controller is not active (lifecycle inactive): activate it first"
_KINDS = ("track", "stop", "coast", "ramp", "damp", "probe")
_COUNT_OF_KIND = {k: f"{k}_commands" for k in _KINDS} | {"track": "tracking_commands"}
#: supervision and stop reasons counted by kind
_STOP_KINDS = ("planned_stops", "ramp_stops", "tracking_error_stops", "saturation_stops", "limit_stops",
               "swing_unknown_stops", "foreign_stops", "limits_conflict_stops")


@dataclass(frozen=True)
class EnableTolerances:
    """Largest |estimate - desired| from which tracking may start, and the largest swing uncertainty."""

    position: float = 0.05      #: m, trolley s and rope length l
    angle: float = 0.05         #: rad, swing angle phi
    velocity: float = 0.05      #: m/s, s' and l'
    swing_rate: float = 0.1     #: rad/s, phi'
    swing_std: float = 0.01     #: rad, std of the estimated phi (a larger one: the swing is unknown)


@dataclass(frozen=True)
class Supervision:
    """Bounds that stop the crane while it tracks (module docstring)."""

    max_tracking_error: float = 0.25       #: m, |load position (estimate) - desired|
    max_saturation_ns: int = 500_000_000   #: ns of saturated commands in a row
    swing_aware_stop: bool = True          #: plan a stop of the load (False: always the ramp)
    #: a tick interval without an estimate's command and none for dt + this: the tick coasts; None: never
    coast_grace_ns: int | None = 5_000_000
    #: sim time: a tick interval without an estimate's command is enough (the clock source advances in whole
    #: periods, only after the answer to the previous one)
    stamp_clock: bool = False


@dataclass(frozen=True)
class DampSettings:
    """The damp-only request (crane_sc.nodes.feedback_stop.DampRequest)."""

    probe_distance: float = 0.1   #: m, the swing-free probe move of the load (and back)
    max_probes: int = 3
    rest_speed: float = 0.01      #: m/s, peak load speed of the swing below which the load is at rest
    rest_time_s: float = 1.0      #: s at rest before the request reports it


class _Rest:
    """The rest state of the damped hold at trolley position s and rope length l in m (what FeedbackLaw.command
    reads: y, v, dv, u)."""

    __slots__ = ("y", "v", "dv", "u")

    def __init__(self, s: float, l: float):
        self.y, self.v, self.dv, self.u = (s, l, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0)


@dataclass
class _Settings:
    timeout_ns: int
    future_ns: int
    tolerances: EnableTolerances
    hold: bool
    damp_swing: bool
    driver_timeout_ns: int
    supervision: Supervision = field(default_factory=Supervision)
    damp: DampSettings = field(default_factory=DampSettings)


class FeedbackSupervisor:
    """See the module docstring. ``law`` is a crane_sc.core.control.FeedbackLaw (its limiter also ramps)."""

    def __init__(self, law, dt_ns: int, tol_ns: int, input_timeout_ns: int, future_tol_ns: int,
                 tolerances: EnableTolerances = EnableTolerances(), autostart: bool = False,
                 hold_when_stopped: bool = True, damp_swing: bool = True, driver_timeout_ns: int = 100_000_000,
                 supervision: Supervision = Supervision(), damp: DampSettings = DampSettings(), active: bool = True):
        self.law = law
        self.dt_ns, self.tol_ns, self.autostart = int(dt_ns), int(tol_ns), bool(autostart)
        self.rest = None             # _Rest of the damped hold, once it began
        self.planned = None          # PlannedStop while STOPPING
        self.damp_request = None     # DampRequest of ~/damp
        self.configure(input_timeout_ns, future_tol_ns, tolerances, hold_when_stopped, damp_swing, driver_timeout_ns,
                       supervision, damp)
        self._damp_ok = False        # stopped from tracking, estimates without a stale spell since: may damp
        # keep the samples of twice the input timeout: a late estimate still finds the sample of its stamp
        self.buffer = FeedforwardBuffer(max(16, 2 * self.timeout_ns // self.dt_ns + 2))
        self.state, self.reason, self.faulted = STOPPED, "disabled (waiting for ~/enable)", False
        self.active = bool(active)   # may move the crane (module docstring, Activation)
        self._armed = self.autostart and self.active
        self.pending = None          # (t_ns, y, v, late) waiting for its feedforward
        self.last_estimate = None    # (t_ns, y, v)
        self.last_std = None         # std (s, l, phi) of the last estimate, None if its publisher gives none
        self.foreign = ()            # names of other publishers on the command topic
        self.limits_conflict = None  # why the nodes' limits conflict (crane_sc.nodes.limits_sync), or None
        # node clock (ns) an input is current as of: its arrival, or its stamp if that is older (a delayed stream)
        self.est_arrival = self.ff_arrival = None
        self._emit_ns = None         # node clock of the last command emitted
        self._tick_emitted = False   # ... and it was a tick's (coast, stop plan, ramp)
        self._answered_since_tick = False   # an estimate got its command since the last tick
        self._hold_zero = False      # the damped hold found the load at rest: exact zero until it swings again
        self._now_ns = None          # node clock of the call being handled
        self._now_max = None
        self._sat_since = None       # stamp of the first saturated tracking command of a run
        self._correction = (0.0, 0.0)   # last feedback correction u - u_d while tracking (coasting keeps it)
        self.halted = None           # why the controller was halted for good (halt), or None
        self.a_d = 0.0               # the disturbance acceleration of the load the law compensates, m/s^2 (+x)
        self.counts = dict.fromkeys(("commands", *(_COUNT_OF_KIND[k] for k in _KINDS), "saturated", "unanswered",
                                     "advanced", "waited", "watchdog_trips", "controller_errors", "clock_jumps",
                                     "ticks", "holds", "answered_by_watchdog", "late_estimates", "ramp_restarts",
                                     *_STOP_KINDS, "stop_plan_failures", "damp_requests", "damped_to_rest"), 0)

    # ------------------------------------------------------------------------------------------ set-up
    def configure(self, input_timeout_ns: int, future_tol_ns: int, tolerances: EnableTolerances,
                  hold_when_stopped: bool, damp_swing: bool, driver_timeout_ns: int,
                  supervision: Supervision = Supervision(), damp: DampSettings = DampSettings()) -> None:
        """Set the settings that may change at run time (the feedforward buffer keeps the size it got from the
        first ``input_timeout_ns``)."""
        self.timeout_ns, self.future_ns = int(input_timeout_ns), int(future_tol_ns)
        self.driver_timeout_ns = int(driver_timeout_ns)
        self.tolerances, self.hold, self.damp_swing = tolerances, bool(hold_when_stopped), bool(damp_swing)
        self.supervision, self.damp_settings = supervision, damp
        if not self.damp_swing:
            self.rest = None   # a hold in progress ends: ramp to zero from the current command

    def set_law(self, law) -> None:
        """Replace the law while stopped (mode or tuning change); the rate limit continues from the last command."""
        if self.state != STOPPED:
            raise RuntimeError("the feedback law can only change while stopped")
        prev = self.law.limiter.previous
        self.law, self.rest, self.damp_request = law, None, None
        law.reset(prev)

    @property
    def previous(self) -> tuple:
        """The last command (m/s)."""
        return self.law.limiter.previous

    @property
    def armed(self) -> bool:
        """Stopped with ``autostart`` armed: tracking starts with the first consistent inputs."""
        return self.state == STOPPED and self._armed

    @property
    def moving(self) -> bool:
        """Tracking or stopping: the controller is responsible for a crane in motion."""
        return self.state in (TRACKING, STOPPING)

    # ------------------------------------------------------------------------------------------ inputs
    def _clock(self, now_ns: int) -> None:
        if self._now_max is not None and now_ns < self._now_max - self.dt_ns:
            # the clock went back (simulation restarted): old stamps mean nothing any more
            self.counts["clock_jumps"] += 1
            self.buffer.clear()
            self.pending = self.last_estimate = self.rest = self.damp_request = None
            self.est_arrival = self.ff_arrival = self._emit_ns = None
            if self.moving:
                self._stop("clock jumped back", fault=True, plan=False)
        self._now_max = now_ns if self._now_max is None else max(self._now_max, now_ns)
        self._now_ns = now_ns
        self._gaps(now_ns)

    def _gaps(self, now_ns: int) -> None:
        """Run by every call before it looks at its input: the watchdog (module docstring) and the ramp after a
        long gap without commands."""
        if self.state == TRACKING:
            for arrival, what in ((self.est_arrival, "state estimate"), (self.ff_arrival, "feedforward")):
                if arrival is not None and now_ns - arrival > self.timeout_ns:
                    self.counts["watchdog_trips"] += 1
                    self._stop(f"watchdog: {what} older than {self.timeout_ns * 1e-9:g} s", fault=True,
                               t_ns=self._grid_now(now_ns))
                    break
        gap = None if self._emit_ns is None else now_ns - self._emit_ns
        if gap is not None and gap > self.driver_timeout_ns + self.timeout_ns \
                and self.law.limiter.previous != (0.0, 0.0):
            # the driver's watchdog zeroed the drives driver_timeout after the last command and their
            # acceleration limit (the rate limit's) has slowed them since: continue the ramp from there
            if self.state == STOPPING:
                self._end_stop("; the stop plan was abandoned after a gap without commands", failed=True)
            self.law.limiter.decay((gap - self.driver_timeout_ns) * 1e-9)
            self.counts["ramp_restarts"] += 1

    def _drives_seen_again(self, v, spell_ns: int) -> None:
        """Estimates came back after a spell longer than the driver's watchdog (a lost link, a stalled estimator):
        the driver may have stopped the drives meanwhile, and nothing this controller commanded without seeing them
        (an open-loop stop plan, a ramp from a speed they no longer have) may move them again. If the drives do not
        follow the last command, a stop plan in progress is abandoned, the ramp continues from their measured
        speed where that is nearer zero, and no damped hold follows until ``enable`` or ``damp`` (module
        docstring)."""
        prev, lim = self.law.limiter.previous, self.law.limits
        # a drive follows its command within its lag at full acceleration (twice it, and 2 % of its top speed for
        # the speed noise the controller does not know): beyond that it did not get it
        lags = drive_speed_lags(self.law.params, lim.accel)
        lag = (2.0 * lags[0] + 0.02 * lim.ds[1], 2.0 * lags[1] + 0.02 * lim.dl[1])
        if all(abs(float(w) - c) <= tol for w, c, tol in zip(v, prev, lag)):
            return   # the commands reached the drives: the stop goes on as planned
        # the estimator predicted with commands the drives never got: its swing is unverified, so no damped hold
        # either (it moved a crane stopped after a 150 ms loss at up to 1.6 m/s on a phantom swing of 26 deg)
        self.rest, self.damp_request, self._damp_ok = None, None, False
        if self.state == STOPPING:
            self._end_stop(f"; the estimates came back after {spell_ns * 1e-9:.2f} s with the drives not following "
                           "the commands (the driver stopped them): ramp from their speed", failed=True)
        ramp = tuple(0.0 if c * float(w) <= 0.0 else (float(w) if abs(w) < abs(c) else c) for c, w in zip(prev, v))
        if ramp != prev:
            self.law.limiter.reset(ramp)
            self.counts["ramp_restarts"] += 1

    def _check_future(self, t_ns: int, now_ns: int, what: str) -> None:
        if t_ns > now_ns + self.future_ns:
            raise InputRejected("stamp_future", f"{what} stamp {t_ns * 1e-9:.6f} s is ahead of the clock "
                                                f"{now_ns * 1e-9:.6f} s")

    def on_feedforward(self, now_ns: int, ff: FeedforwardSample) -> Command | None:
        """A feedforward sample (t_ns, y, v, dv, u) arrived; returns the command it completes, if any."""
        self._clock(now_ns)
        self._check_future(ff.t_ns, now_ns, "feedforward")
        self.buffer.add(ff)
        self.ff_arrival = min(now_ns, ff.t_ns)
        return self._try(now_ns) if self.pending is not None else None

    def on_estimate(self, now_ns: int, est: Estimate) -> Command | None:
        """A state estimate arrived (its ``std`` None: the estimator reports no uncertainty); returns its command,
        or None while it waits."""
        t_ns, y, v, std = est.t_ns, est.y, est.v, est.std
        self._clock(now_ns)
        self._check_future(t_ns, now_ns, "estimate")
        if self.last_estimate is not None and t_ns <= self.last_estimate[0]:
            kind = "stamp_duplicate" if t_ns == self.last_estimate[0] else "stamp_backwards"
            raise InputRejected(kind, f"estimate stamp {t_ns * 1e-9:.6f} s is not after the previous "
                                      f"{self.last_estimate[0] * 1e-9:.6f} s")
        if now_ns - t_ns > self.timeout_ns:
            # a delayed stream: the state it describes is too old to act on; the watchdog sees no fresh input
            raise InputRejected("stamp_stale", f"estimate stamp {t_ns * 1e-9:.6f} s is {(now_ns - t_ns) * 1e-9:.3f} "
                                               f"s old (input_timeout {self.timeout_ns * 1e-9:g} s)")
        if self.pending is not None:
            self.counts["unanswered"] += 1
        if self.state != TRACKING and self.est_arrival is not None \
                and now_ns - self.est_arrival > self.driver_timeout_ns:
            self._drives_seen_again(v, now_ns - self.est_arrival)
        self.last_estimate, self.last_std = (t_ns, y, v), std
        self.pending = (t_ns, y, v, now_ns - t_ns >= self.dt_ns - self.tol_ns)   # late: a delayed stream
        self.est_arrival = min(now_ns, t_ns)
        if self.supervision.stamp_clock and self._tick_emitted and self._emit_ns is not None \
                and now_ns - self._emit_ns < self.dt_ns:
            # sim time: a tick already commanded this period (coast, stop plan, ramp); a second command would step
            # the lockstep simulator twice (in real time the driver takes the newer command: no harm)
            self.pending = None
            self.counts["answered_by_watchdog"] += 1
            self._answered_since_tick = True   # the estimates flow: no coast at the next tick
            return None
        return self._try(now_ns)

    def set_foreign(self, names) -> None:
        """The other publishers on the command topic (node names; empty: none). Foreign commands reach the drives:
        a moving crane stops (ramp: its plan no longer describes the drives), nothing starts while they exist."""
        names = tuple(names)
        if names and not self.foreign and self.moving:
            self.counts["foreign_stops"] += 1
            self._stop(f"{len(names)} other publisher(s) on the command topic ({', '.join(names)}): their "
                       "commands reach the drives", fault=True, plan=False)
        if names:
            self.rest = self.damp_request = None
        self.foreign = names

    def set_limits_conflict(self, why: str | None) -> None:
        """Why the nodes' limits conflict (crane_sc.nodes.limits_sync), or None. Nothing starts while they do; a
        conflict that appears while tracking (a node started or restarted with other limits) stops the crane: it
        follows a plan that one of the nodes cannot execute."""
        if why and not self.limits_conflict and self.state == TRACKING:
            self.counts["limits_conflict_stops"] += 1
            self._stop(why, fault=True, t_ns=self._stop_t())
        self.limits_conflict = why or None

    def tick(self, now_ns: int) -> Command | None:
        """Timer at the control rate: the watchdog, coasting through a late estimate, the stop plan when
        estimates stop, and the ramp while they are stale."""
        self._clock(now_ns)
        self.counts["ticks"] += 1
        # no command for this period: no estimate's command since the last tick, and (real time) none for dt +
        # a grace or none since the tick's own of the last period
        grace = self.supervision.coast_grace_ns or 0
        since = None if self._emit_ns is None else now_ns - self._emit_ns
        silent = not self._answered_since_tick and (
            self.supervision.stamp_clock or since is None or since >= self.dt_ns + grace
            or (self._tick_emitted and since >= self.dt_ns // 2))
        self._answered_since_tick = False
        if self.state == STOPPING:
            if not silent:
                return None
            return self._stopping(self._grid_now(now_ns), None, None, tick=True)
        if self.state == TRACKING:
            # an estimate waiting for its feedforward is answered when that arrives (or goes stale): no coast
            coast = silent and self.pending is None and self.supervision.coast_grace_ns is not None
            return self._coast(now_ns) if coast else None
        if self.est_arrival is not None and self._stale(self.est_arrival, now_ns):   # stopped (not: not started)
            self.pending = self.rest = self.damp_request = None
            self._damp_ok = False   # the estimator may restart: its swing is unverified (module docstring)
            return self._ramp(None)
        return None

    def _stale(self, arrival, now_ns: int) -> bool:
        return arrival is None or now_ns - arrival > self.timeout_ns

    def _grid_now(self, now_ns: int) -> int:
        """The start of the current period on the estimates' grid (their stamps), for plans started by a tick."""
        if self.last_estimate is None:
            return now_ns
        t_last = self.last_estimate[0]
        return t_last + max(0, (now_ns - t_last) // self.dt_ns) * self.dt_ns

    def _swing_known(self, std=None) -> bool:
        std = self.last_std if std is None else std
        return std is None or float(std[2]) <= self.tolerances.swing_std

    # ------------------------------------------------------------------------------------------ commands
    def _try(self, now_ns: int) -> Command | None:
        t_ns, y, v, late = self.pending
        if self.state == STOPPING:
            self.pending = None
            return self._stopping(t_ns, y, v)
        status, ff = self.buffer.select(t_ns, self.dt_ns, self.tol_ns, self.timeout_ns)
        ff_now = None
        if status == MATCH and late:
            # the estimate arrived a period or more after its stamp (a delayed stream): the command is held from
            # now, so its feedforward u_d, dv is the sample of now; the error stays the one of the estimate's time
            status_now, ff_now = self.buffer.select(now_ns, self.dt_ns, self.tol_ns, self.timeout_ns)
            if status_now == WAIT:
                status = WAIT
        if status == WAIT and not self._stale(self.ff_arrival, now_ns):
            self.counts["waited"] += 1
            return None
        self.pending = None
        if self.state == STOPPED:
            if self.damp_request is not None:
                return self._damp_requested(t_ns, y, v)
            if self._damping():
                return self._damp(t_ns, y, v)
        if status != MATCH:
            if self.state == TRACKING:
                self.counts["watchdog_trips"] += 1
                self._stop(f"no feedforward for the estimate at {t_ns * 1e-9:.6f} s", fault=True, t_ns=t_ns)
                if self.state == STOPPING:
                    return self._stopping(t_ns, y, v)
            return self._ramp(t_ns)
        desired = self._advance(ff, t_ns)
        if desired is not ff:
            self.counts["advanced"] += 1
        if ff_now is not None:
            now = self._advance(ff_now, now_ns)
            desired = FeedforwardSample(t_ns, now.u, desired.y, desired.v, now.dv, desired.rope_force)
            self.counts["late_estimates"] += 1
        if self.state == STOPPED and self._armed and self.consistency_reason(y, v, desired) is None:
            self._start()
        if self.state != TRACKING:
            return self._ramp(t_ns)
        stop = self._supervise(y, v, desired)
        if stop is not None:
            kind, text, plan = stop
            self.counts[kind] += 1
            self._stop(text, fault=True, t_ns=t_ns, plan=plan)
            return self._stopping(t_ns, y, v) if self.state == STOPPING else self._ramp(t_ns)
        try:
            u = self.law.command(y, v, desired, self.a_d)
        except ControllerError as exc:
            self.counts["controller_errors"] += 1
            self._stop(f"controller error: {exc}", fault=True, t_ns=t_ns)
            return self._stopping(t_ns, None, None) if self.state == STOPPING else self._ramp(t_ns)
        if self.law.limiter.saturated:
            if self._sat_since is None:
                self._sat_since = t_ns
            elif t_ns - self._sat_since >= self.supervision.max_saturation_ns:
                self.counts["saturation_stops"] += 1
                self._stop(f"supervision: the command was saturated for {(t_ns - self._sat_since) * 1e-9:.2f} s "
                           "(the crane cannot follow the plan within the limits)", fault=True, plan=False)
                return self._ramp(t_ns)
        else:
            self._sat_since = None
        self._correction = (u[0] - float(desired.u[0]), u[1] - float(desired.u[1]))
        return self._emit(u, "track", t_ns)

    def _supervise(self, y, v, desired):
        """(counter, reason, plan a stop?) if tracking must stop, else None (module docstring)."""
        lim = self.law.limits
        for i, (name, (lo, hi), key) in enumerate((("u_s", lim.ds, "ds_max"), ("u_l", lim.dl, "dl_max"))):
            u = float(desired.u[i])
            if not lo - 1e-9 <= u <= hi + 1e-9:
                return ("limit_stops", f"supervision: the feedforward asks {name} = {u:.3f} m/s beyond this "
                                       f"controller's limits.{key} = {hi:g} m/s (the plan was made with other "
                                       "limits: set limits.* equal on every node)", True)
        x2, z2 = output(y)
        xd, zd = output(desired.y)
        err = math.hypot(x2 - xd, z2 - zd)
        if err > self.supervision.max_tracking_error:
            return ("tracking_error_stops", f"supervision: the load is {err:.3f} m off the desired position "
                                            f"(limit {self.supervision.max_tracking_error:g} m)", False)
        if not self._swing_known():
            return ("swing_unknown_stops", f"supervision: the swing estimate is unverified (std "
                                           f"{float(self.last_std[2]):.3g} rad > {self.tolerances.swing_std:g} rad; "
                                           "see the swing_estimator diagnostics)", True)
        return None

    def _coast(self, now_ns: int) -> Command | None:
        """No command for a period while tracking (a late estimate): the feedforward of now plus the last
        feedback correction, within the limits; a later estimate of this period gets no second command."""
        status, ff = self.buffer.select(now_ns, self.dt_ns, self.tol_ns, self.timeout_ns)
        if status != MATCH:
            # the feedforward of now is late too (a busy machine delays both): the newest, advanced
            ff = self.buffer.newest
            if ff is None or ff.t_ns > now_ns or now_ns - ff.t_ns > self.timeout_ns:
                return None
        d = self._advance(ff, now_ns)
        u = self.law.limiter.apply(float(d.u[0]) + self._correction[0], float(d.u[1]) + self._correction[1])
        return self._emit(u, "coast", None)

    def _stopping(self, t_ns: int, y, v, tick: bool = False) -> Command | None:
        """One command of the stop plan for the period of ``t_ns``: with the law on a verified estimate (y, v),
        the plan's u_d open loop without one; at the plan's end the crane is stopped. ``tick``: no estimate asks
        for it (the command answers none)."""
        ps = self.planned
        answers = None if tick else t_ns
        if ps.done(t_ns):
            goal = ps.goal
            self._end_stop(f"; stopped swing-aware at ({goal[0]:.3f}, {goal[1]:.3f}) m in {ps.duration_s:.2f} s")
            return self._ramp(answers)
        try:
            desired = ps.desired(t_ns)
        except SolverError as exc:
            self._end_stop(f"; the stop plan failed ({exc}): ramp", failed=True)
            return self._ramp(answers)
        if y is not None and self._swing_known() and self.law.mode != "sc":
            x2, z2 = output(y)
            xd, zd = output(desired.y)
            if math.hypot(x2 - xd, z2 - zd) > self.supervision.max_tracking_error:
                self._end_stop("; the load left the stop plan: ramp", failed=True)
                return self._ramp(t_ns)
            try:
                u = self.law.command(y, v, desired, self.a_d)
            except ControllerError as exc:
                self.counts["controller_errors"] += 1
                self._end_stop(f"; controller error in the stop ({exc}): ramp", failed=True)
                return self._ramp(t_ns)
        else:
            if self.last_estimate is not None:   # the travel guard on the desired position (no fresh estimate)
                self.law.limiter.set_position(float(desired.y[0]), float(desired.y[1]))
            u = self.law.limiter.apply(float(desired.u[0]), float(desired.u[1]))
        return self._emit(u, "stop", answers)

    def _end_stop(self, suffix: str, failed: bool = False) -> None:
        self.state, self.planned = STOPPED, None
        self.reason += suffix
        if failed:
            self.counts["stop_plan_failures"] += 1

    def _damping(self) -> bool:
        return (self.state == STOPPED and self.damp_swing and self._damp_ok and not self.halted and self.active
                and self.law.mode != "sc"
                and not self.foreign and self._swing_known()
                and (self.rest is not None or self.law.limiter.previous == (0.0, 0.0)))

    def _damp(self, t_ns: int, y, v) -> Command:
        """Damped hold (module docstring): the law's command towards rest at the point where the drives stopped;
        an exact zero while the load is at rest (a velocity drive holds its last command: no creeping hold): from
        below half damp.rest_speed, damping again once the swing exceeds damp.rest_speed. The band lies below the
        rest speed of the damp request (DampRequest.update_rest), so a swing is either damped or counted at rest,
        never left in between (it was: a hold up to twice the rest speed left ~/damp waiting at random)."""
        if self.rest is None:
            self.rest = _Rest(float(y[0]), float(y[1]))
            self.counts["holds"] += 1
        rest = self.damp_settings.rest_speed
        speed = max(swing_peak_speed(y, v, self.law.params.g), math.hypot(v[0], v[1]))
        self._hold_zero = speed < (rest if self._hold_zero else 0.5 * rest)
        if self._hold_zero:
            return self._emit(self.law.limiter.apply(0.0, 0.0), "damp", t_ns)
        try:
            u = self.law.damp_command(y, v, self.rest, self.a_d)
        except ControllerError as exc:
            self.counts["controller_errors"] += 1
            self.rest, self._damp_ok, self.damp_request = None, False, None   # no damping until asked again
            self.reason += f"; swing damping failed: {exc}"
            return self._ramp(t_ns)
        return self._emit(u, "damp", t_ns)

    def _damp_requested(self, t_ns: int, y, v) -> Command | None:
        """The damp-only request: probe while the swing is unknown, damp with the law, report at rest."""
        req = self.damp_request
        if req.update_rest(t_ns, y, v, self.law.params.g, self._swing_known()):
            if req.done_ns == t_ns:
                self.counts["damped_to_rest"] += 1
                self.reason = (f"damped: the load is at rest at s = {y[0]:.3f} m, l = {y[1]:.3f} m after "
                               f"{(t_ns - req.t_start) * 1e-9:.1f} s (~/resync, then ~/enable)")
            return self._damp(t_ns, y, v)
        try:
            probe = req.probe(t_ns, self._swing_known(), y)
        except SolverError as exc:
            req.failed = f"the probe move failed: {exc}"
        if req.failed:
            self.reason, self.damp_request = f"~/damp gave up: {req.failed}", None
            return self._ramp(t_ns)
        if probe is None:
            return self._damp(t_ns, y, v)
        self.law.limiter.set_position(float(y[0]), float(y[1]))
        u = (0.0, 0.0) if probe == 0 else (float(probe.u[0]), float(probe.u[1]))
        return self._emit(self.law.limiter.apply(*u), "probe", t_ns)

    def _ramp(self, t_ns) -> Command | None:
        was_zero = self.law.limiter.previous == (0.0, 0.0)
        u = self.law.limiter.apply(0.0, 0.0)
        if was_zero and not (self.hold and self.active):
            return None
        return self._emit(u, "ramp", t_ns)

    def _emit(self, u, kind: str, t_ns) -> Command:
        sat = kind == "track" and bool(self.law.limiter.saturated)
        self._tick_emitted = t_ns is None
        self._answered_since_tick = self._answered_since_tick or t_ns is not None
        self._emit_ns = self._now_ns
        self.counts["commands"] += 1
        self.counts[_COUNT_OF_KIND[kind]] += 1
        if sat:
            self.counts["saturated"] += 1
        return Command((float(u[0]), float(u[1])), kind, t_ns, sat)

    def _advance(self, ff, t_ns: int):
        if t_ns == ff.t_ns:
            return ff
        return advance(ff, t_ns, self.buffer.before(ff, self.dt_ns, self.tol_ns), self.dt_ns)

    # ------------------------------------------------------------------------------------------ state
    def consistency_reason(self, y, v, desired) -> str | None:
        """Why tracking may not start from estimate (y, v) against the desired state, or None."""
        tol = self.tolerances
        if self.foreign:
            return f"other publishers on the command topic: {', '.join(self.foreign)}"
        if self.limits_conflict:
            return self.limits_conflict
        if not self._swing_known():
            return (f"the swing is unknown (estimate std {float(self.last_std[2]):.3g} rad > {tol.swing_std:g} rad): "
                    "~/damp resolves it with a small trolley motion")
        yd = desired.y if self.a_d == 0.0 or self.law.mode == "sc" else self.law.leaned(desired.y, self.a_d)
        checks = (("trolley position", y[0] - yd[0], tol.position, "m"),
                  ("rope length", y[1] - yd[1], tol.position, "m"),
                  ("swing angle", y[2] - yd[2], tol.angle, "rad"),
                  ("trolley velocity", v[0] - desired.v[0], tol.velocity, "m/s"),
                  ("rope velocity", v[1] - desired.v[1], tol.velocity, "m/s"),
                  ("swing rate", v[2] - desired.v[2], tol.swing_rate, "rad/s"))
        for name, err, lim, unit in checks:
            if not abs(err) <= lim:
                return f"{name} is {err:+.4g} {unit} off the desired state (limit {lim:g} {unit})"
        return None

    def enable(self, now_ns: int) -> tuple:
        """Request tracking: (True, message) or (False, reason)."""
        if self.halted:
            return False, f"halted for good: {self.halted}"
        if not self.active:
            return False, _INACTIVE
        if self.state == TRACKING:
            return True, "already tracking"
        if self.state == STOPPING:
            return False, "a swing-aware stop is in progress; enable once it has ended"
        for name, arrival in (("state estimate", self.est_arrival), ("feedforward", self.ff_arrival)):
            if self._stale(arrival, now_ns):
                age = "never received" if arrival is None else f"{(now_ns - arrival) * 1e-9:.3f} s old"
                return False, f"{name} is stale ({age}; timeout {self.timeout_ns * 1e-9:g} s)"
        t_ns, y, v = self.last_estimate
        status, ff = self.buffer.select(t_ns, self.dt_ns, self.tol_ns)
        if status != MATCH:
            ff = self.buffer.newest
            if ff.t_ns > t_ns:
                return False, "the feedforward is ahead of the last estimate (estimate lags); retry"
        reason = self.consistency_reason(y, v, self._advance(ff, t_ns))
        if reason:
            return False, "inconsistent state: " + reason
        self._start()
        return True, "tracking"

    def damp(self, now_ns: int) -> tuple:
        """The operator's damp-only request (module docstring): (True, message) or (False, reason)."""
        if self.halted:
            return False, f"halted for good: {self.halted}"
        if not self.active:
            return False, _INACTIVE
        if self.moving:
            return False, f"the controller is {self.state}; ~/damp is for a stopped crane"
        if self.law.mode == "sc":
            return False, "mode sc has no feedback to damp with (set mode lqr or smc)"
        if self.foreign:
            return False, f"other publishers on the command topic: {', '.join(self.foreign)}"
        if self._stale(self.est_arrival, now_ns) or self.last_estimate is None:
            return False, "no fresh state estimate to damp with"
        _, y, _ = self.last_estimate
        d = self.damp_settings
        planner = probe_planner(self.law.params, self.law.limits, self.dt_ns, d.probe_distance)
        self.damp_request = DampRequest(now_ns, planner, max_probes=d.max_probes, rest_speed=d.rest_speed,
                                        rest_time_s=d.rest_time_s)
        self.rest, self._damp_ok = _Rest(float(y[0]), float(y[1])), True
        self.counts["damp_requests"] += 1
        self.reason = f"damping the swing at s = {y[0]:.3f} m, l = {y[1]:.3f} m (~/damp)"
        if not self._swing_known():
            return True, (f"damping at s = {y[0]:.3f} m; the swing is unknown, so a probe comes first (a swing-free "
                          f"move of the load by {100 * d.probe_distance:.0f} cm and back)")
        return True, f"damping the swing at s = {y[0]:.3f} m, l = {y[1]:.3f} m"

    def stop(self, reason: str = "stopped by ~/stop") -> None:
        """Stop: swing-aware when the inputs allow it, else the ramp; stay stopped until ``enable``."""
        self.damp_request = None
        if self.state == STOPPING:
            return
        self._stop(reason, fault=False, t_ns=self._stop_t())

    def deactivate(self, reason: str) -> None:
        """No longer allowed to move the crane (module docstring, Activation): a stop as ``stop``, then silence."""
        self.active = False
        self._withdraw(reason, fault=False)

    def activate(self) -> tuple:
        """Allowed to move the crane again: (True, message), or (False, reason) when halted for good. Tracking
        still starts only with ``enable`` (or ``autostart``, armed again here)."""
        if self.halted:
            return False, f"halted for good: {self.halted}"
        self.active = True
        if self.state == STOPPED:
            self._armed = self.autostart
            if not self.faulted:
                self.reason = "disabled (waiting for ~/enable)"
        return True, "active: " + ("armed, follows the plan once the inputs are consistent" if self.armed else
                                   "waiting for ~/enable")

    def halt(self, reason: str) -> None:
        """Stop for good: part of the graph failed and the process ends after this stop (crane_sc.nodes.runner).
        A fault stop, swing-aware when the inputs allow it (one in progress goes on), and no damped hold or
        ~/damp after it: the command ends on an exact zero whatever the swing; ``enable`` is refused."""
        self.halted = reason
        self._withdraw(reason, fault=True)

    def _withdraw(self, reason: str, fault: bool) -> None:
        """The stop of ``halt`` and ``deactivate``: no damped hold, ~/damp or arming after it; a stop in progress goes
        on (with ``reason`` added), a tracking crane stops (swing-aware where it can), a stopped one keeps its zero."""
        self.rest, self.damp_request, self._damp_ok, self._armed = None, None, False, False
        if self.state == STOPPING:
            self.reason, self.faulted = f"{self.reason}; {reason}", self.faulted or fault
        elif self.state == TRACKING or fault:
            self._stop(reason, fault=fault, t_ns=self._stop_t())
        else:
            self.reason = f"{self.reason}; {reason}" if self.faulted else reason

    def _stop_t(self) -> int | None:
        """The period a stop asked for now starts at (on the estimates' grid), None before the first call."""
        return self._grid_now(self._now_ns) if self._now_ns is not None else None

    def _start(self) -> None:
        self.law.reset(self.law.limiter.previous)
        self.state, self.reason, self.faulted, self._armed = TRACKING, "tracking", False, False
        self.rest, self._damp_ok, self.damp_request, self._sat_since = None, True, None, None
        self._correction = (0.0, 0.0)

    def _stop(self, reason: str, fault: bool, t_ns: int | None = None, plan: bool = True) -> None:
        was = self.state
        self.state, self.reason, self._armed, self.planned = STOPPED, reason, False, None
        self.faulted = self.faulted or fault
        if was != TRACKING:
            return
        why = "ramp"
        if not plan:
            why = "ramp (the plan no longer describes the crane)"
        elif not self.supervision.swing_aware_stop:
            why = "ramp (stop.swing_aware is off)"
        else:
            why = self._plan_stop(t_ns)
            if why is None:
                self.counts["planned_stops"] += 1
                ps = self.planned
                self.state = STOPPING
                self.reason += (f"; swing-aware stop to ({ps.goal[0]:.3f}, {ps.goal[1]:.3f}) m in "
                                f"{ps.duration_s:.2f} s")
                return
            why = f"ramp ({why})"
        self.counts["ramp_stops"] += 1
        self.reason += f"; {why}"

    def _plan_stop(self, t_ns) -> str | None:
        """Plan the swing-aware stop from the desired state at t_ns; None on success, else why not."""
        if t_ns is None or self.last_estimate is None:
            return "no estimate grid to plan on"
        samples = self.buffer.recent(5, self.dt_ns, self.tol_ns)
        if not samples:
            return "no feedforward to stop from"
        if t_ns - samples[-1].t_ns > 2 * self.timeout_ns:   # (a feedforward watchdog trips at timeout)
            return "the last feedforward is too old to plan from"
        t_est, y, v = self.last_estimate
        x2, z2 = output(y)
        # compared at the estimate's own stamp: a watchdog stop comes with an estimate input_timeout old, and the
        # plan has moved on meanwhile (0.05 m in 0.1 s at 0.5 m/s)
        status, ref = self.buffer.select(t_est, self.dt_ns, self.tol_ns, reach_ns=2 * self.timeout_ns)
        if status != MATCH:
            ref = samples[-1]
        xd, zd = output(self._advance(ref, max(ref.t_ns, t_est)).y)
        if math.hypot(x2 - xd, z2 - zd) > self.tolerances.position:
            return "the crane is not where the plan says"
        planned, why = plan_stop_from(samples, t_ns, self.dt_ns, self.law.params, self.law.limits)
        if planned is None:
            self.counts["stop_plan_failures"] += 1
            return why
        self.planned = planned
        return None

    def swing_peak_speed(self) -> float | None:
        """Peak load speed of the swing of the last estimate in m/s (None before one)."""
        if self.last_estimate is None:
            return None
        _, y, v = self.last_estimate
        return swing_peak_speed(y, v, self.law.params.g)
