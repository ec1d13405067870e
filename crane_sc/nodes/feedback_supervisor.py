"""The feedback controller's logic without ROS: input matching, enable / stop state machine and watchdog.

Matching (crane_sc.nodes.feedforward_matching): one command per state estimate, computed with the feedforward
sample of its period, advanced to the estimate's stamp if the grids are offset; whichever input arrives last
triggers it.

States: STOPPED (the command ramps to zero through the law's CommandLimiter, so within the rate limits, and is
then held at zero) and TRACKING (FeedbackLaw). STOPPED -> TRACKING only by ``enable`` (or ``autostart``, armed
until the first start or stop) and only from a consistent state: both inputs fresh and the estimate within
``EnableTolerances`` of the desired state. TRACKING -> STOPPED by ``stop`` (e-stop), by the watchdog (an input
older than ``input_timeout`` on the node clock, checked on ``tick`` and before waiting for a feedforward), by a
controller error or by a clock jump; a fault stop stays until the next ``enable``. ``tick`` (a steady timer at
the control rate) keeps publishing the ramp when estimates stop arriving. Every call first checks the gaps
(``_gaps``): an input older than ``input_timeout`` trips the watchdog in whichever call sees it first, and after
a long gap without commands (beyond ``driver_timeout`` + ``input_timeout``: a stalled process, a restarted driver
or sim-time clock source) the ramp continues from where the driver's watchdog and the drives' acceleration limit
have brought the drives, not from the last command.

Damped hold (``damp_swing``, after a stop from tracking): a stop at speed leaves the load swinging, and the model
has no damping of its own, so without feedback the swing would never decay and the load could never be brought
back to rest for a re-plan. Once the ramp reached zero and while estimates arrive, the law (lqr or smc; ``sc`` has
no feedback) holds the rest state y = (s_h, l_h, 0), v = 0 at the trolley position and rope length where the
drives came to rest, one command per estimate as in tracking (it waits for the feedforward only while that is
fresh: the feedforward may be the input that failed). The plan does not move the crane; the trolley moves only
to damp the swing around s_h. A stale estimate ends the hold (plain ramp to zero) and damping until the next
``enable``: estimates after a stale spell may come from a restarted estimator, whose swing is not to be trusted
(under a standing trolley the sign of the swing is not observable, NUMERICS.md; a restarted filter was seen to
lock onto the mirrored swing, and damping on it excited the swing from 0.13 to 0.31 rad).

Freshness: an input is current as of its arrival or, if older, its stamp (a delayed stream is stale); an
estimate stamped more than ``input_timeout`` before the clock is dropped. An estimate that arrives a period or
more after its stamp is compared with the desired state of its stamp, but the command, held from now on, gets
the feedforward u_d, dv of now (a late feedforward costs about 12 mm per period on trajectory 1, NUMERICS.md).
When estimates return after the watchdog ramped, an estimate of a period the ramp already answered gets no
second command (a driver would get two commands for one period; the sim-time lockstep would step twice).

Times are integer ns on the node clock; physical values SI with y = (s, l, phi).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..core.control import ControllerError
from .feedforward_matching import MATCH, WAIT, Desired, FeedforwardBuffer, InputRejected, advance

__all__ = ["FeedbackSupervisor", "EnableTolerances", "Command", "InputRejected", "STOPPED", "TRACKING"]

STOPPED, TRACKING = "stopped", "tracking"
_COUNT_OF_KIND = {"track": "tracking_commands", "ramp": "ramp_commands", "damp": "damp_commands"}


@dataclass(frozen=True)
class EnableTolerances:
    """Largest |estimate - desired| from which tracking may start."""

    position: float = 0.05      #: m, trolley s and rope length l
    angle: float = 0.05         #: rad, swing angle phi
    velocity: float = 0.05      #: m/s, s' and l'
    swing_rate: float = 0.1     #: rad/s, phi'


@dataclass(frozen=True)
class Command:
    """A command to publish: u = (u_s, u_l) in m/s; ``kind`` 'track', 'ramp' or 'damp'; ``t_ns`` the estimate
    stamp it answers (None for a watchdog tick)."""

    u: tuple
    kind: str
    t_ns: int | None
    saturated: bool


class _Rest:
    """The rest state of the damped hold at trolley position s and rope length l in m (what FeedbackLaw.command
    reads: y, v, dv, u)."""

    __slots__ = ("y", "v", "dv", "u")

    def __init__(self, s: float, l: float):
        self.y, self.v, self.dv, self.u = (s, l, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0)


class FeedbackSupervisor:
    """See the module docstring. ``law`` is a crane_sc.core.control.FeedbackLaw (its limiter also ramps)."""

    def __init__(self, law, dt_ns: int, tol_ns: int, input_timeout_ns: int, future_tol_ns: int,
                 tolerances: EnableTolerances = EnableTolerances(), autostart: bool = False,
                 hold_when_stopped: bool = True, damp_swing: bool = True, driver_timeout_ns: int = 30_000_000):
        self.law = law
        self.dt_ns, self.tol_ns, self.autostart = int(dt_ns), int(tol_ns), bool(autostart)
        self.rest = None             # _Rest of the damped hold, once it began
        self.configure(input_timeout_ns, future_tol_ns, tolerances, hold_when_stopped, damp_swing, driver_timeout_ns)
        self._damp_ok = False        # tracked since start, estimates without a stale spell since: may damp
        # keep the samples of twice the input timeout: a late estimate still finds the sample of its stamp
        self.buffer = FeedforwardBuffer(max(16, 2 * self.timeout_ns // self.dt_ns + 2))
        self.state, self.reason, self.faulted = STOPPED, "disabled (waiting for ~/enable)", False
        self._armed = self.autostart
        self.pending = None          # (t_ns, y, v, late) waiting for its feedforward
        self.last_estimate = None    # (t_ns, y, v)
        # node clock (ns) an input is current as of: its arrival, or its stamp if that is older (a delayed stream)
        self.est_arrival = self.ff_arrival = None
        self._ramp_ns = None         # node clock of the last watchdog ramp command (tick)
        self._emit_ns = None         # node clock of the last command emitted
        self._now_ns = None          # node clock of the call being handled
        self._now_max = None
        self.counts = dict.fromkeys(("commands", "tracking_commands", "ramp_commands", "saturated",
                                     "unanswered", "advanced", "waited", "watchdog_trips", "controller_errors",
                                     "clock_jumps", "ticks", "holds", "damp_commands",
                                     "answered_by_watchdog", "late_estimates", "ramp_restarts"), 0)

    # ------------------------------------------------------------------------------------------ set-up
    def configure(self, input_timeout_ns: int, future_tol_ns: int, tolerances: EnableTolerances,
                  hold_when_stopped: bool, damp_swing: bool, driver_timeout_ns: int) -> None:
        """Set the settings that may change at run time (the feedforward buffer keeps the size it got from the
        first ``input_timeout_ns``)."""
        self.timeout_ns, self.future_ns = int(input_timeout_ns), int(future_tol_ns)
        self.driver_timeout_ns = int(driver_timeout_ns)
        self.tolerances, self.hold, self.damp_swing = tolerances, bool(hold_when_stopped), bool(damp_swing)
        if not self.damp_swing:
            self.rest = None   # a hold in progress ends: ramp to zero from the current command

    def set_law(self, law) -> None:
        """Replace the law while stopped (mode or tuning change); the rate limit continues from the last command."""
        if self.state == TRACKING:
            raise RuntimeError("the feedback law can only change while stopped")
        prev = self.law.limiter.previous
        self.law, self.rest = law, None
        law.reset(prev)

    @property
    def previous(self) -> tuple:
        """The last command (m/s)."""
        return self.law.limiter.previous

    # ------------------------------------------------------------------------------------------ inputs
    def _clock(self, now_ns: int) -> None:
        if self._now_max is not None and now_ns < self._now_max - self.dt_ns:
            # the clock went back (simulation restarted): old stamps mean nothing any more
            self.counts["clock_jumps"] += 1
            self.buffer.clear()
            self.pending = self.last_estimate = self.rest = None
            self.est_arrival = self.ff_arrival = self._ramp_ns = None
            if self.state == TRACKING:
                self._stop("clock jumped back", fault=True)
        self._now_max = now_ns if self._now_max is None else max(self._now_max, now_ns)
        self._now_ns = now_ns
        self._gaps(now_ns)

    def _gaps(self, now_ns: int) -> None:
        """Run by every call before it looks at its input. An input that stopped for longer than input_timeout
        trips the watchdog whichever call sees it first (after a clock jump an input may arrive before the
        tick). A gap without commands beyond the driver's command watchdog (``driver_timeout_ns``) plus the
        input watchdog (a stalled controller, a restarted driver or sim-time clock source; not the normal
        watchdog stop, which ramps from the last command) means the driver zeroed the drives and their
        acceleration limit has slowed them since: the rate limit continues from where they are (zero after a
        long gap), so the ramp never sets slowed or stopped drives moving again."""
        if self.state == TRACKING:
            for arrival, what in ((self.est_arrival, "state estimate"), (self.ff_arrival, "feedforward")):
                if arrival is not None and now_ns - arrival > self.timeout_ns:
                    self.counts["watchdog_trips"] += 1
                    self._stop(f"watchdog: {what} older than {self.timeout_ns * 1e-9:g} s", fault=True)
                    break
        gap = None if self._emit_ns is None else now_ns - self._emit_ns
        if gap is not None and gap > self.driver_timeout_ns + self.timeout_ns \
                and self.law.limiter.previous != (0.0, 0.0):
            # the driver's watchdog zeroed the drives driver_timeout after the last command and their
            # acceleration limit (the rate limit's) has slowed them since: continue the ramp from there
            self.law.limiter.decay((gap - self.driver_timeout_ns) * 1e-9)
            self.counts["ramp_restarts"] += 1

    def _check_future(self, t_ns: int, now_ns: int, what: str) -> None:
        if t_ns > now_ns + self.future_ns:
            raise InputRejected("stamp_future", f"{what} stamp {t_ns * 1e-9:.6f} s is ahead of the clock "
                                                f"{now_ns * 1e-9:.6f} s")

    def on_feedforward(self, now_ns: int, ff) -> Command | None:
        """A feedforward sample (t_ns, y, v, dv, u) arrived; returns the command it completes, if any."""
        self._clock(now_ns)
        self._check_future(ff.t_ns, now_ns, "feedforward")
        self.buffer.add(ff)
        self.ff_arrival = min(now_ns, ff.t_ns)
        return self._try(now_ns) if self.pending is not None else None

    def on_estimate(self, now_ns: int, t_ns: int, y, v) -> Command | None:
        """A state estimate (y, v) stamped t_ns arrived; returns its command, or None while it waits."""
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
        self.last_estimate = (t_ns, y, v)
        self.pending = (t_ns, y, v, now_ns - t_ns >= self.dt_ns - self.tol_ns)   # late: a delayed stream
        self.est_arrival = min(now_ns, t_ns)
        if self._ramp_ns is not None and t_ns <= self._ramp_ns:
            # estimates are back after a stale spell, and the watchdog's ramp already answered this period: a
            # second command for it would reach the driver (in sim-time lockstep: step the simulator twice)
            self.pending = None
            self.counts["answered_by_watchdog"] += 1
            return None
        return self._try(now_ns)

    def tick(self, now_ns: int) -> Command | None:
        """Watchdog at the control rate: trips on stale inputs; returns a ramp command while estimates stop."""
        self._clock(now_ns)
        self.counts["ticks"] += 1
        # a stale input while tracking already tripped the watchdog in _clock -> _gaps (inputs are never missing
        # while tracking: a start needs both, a clock jump that forgets them stops)
        if self.est_arrival is not None and self._stale(self.est_arrival, now_ns):   # stopped (not: not started)
            self.pending = self.rest = None
            self._damp_ok = False   # the estimator may restart: its swing is unverified (module docstring)
            cmd = self._ramp(None)
            if cmd is not None:
                self._ramp_ns = now_ns
            return cmd
        return None

    def _stale(self, arrival, now_ns: int) -> bool:
        return arrival is None or now_ns - arrival > self.timeout_ns

    # ------------------------------------------------------------------------------------------ commands
    def _try(self, now_ns: int) -> Command | None:
        t_ns, y, v, late = self.pending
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
        if self._damping():
            return self._damp(t_ns, y, v)
        if status != MATCH:
            if self.state == TRACKING:
                self.counts["watchdog_trips"] += 1
                self._stop(f"no feedforward for the estimate at {t_ns * 1e-9:.6f} s", fault=True)
            return self._ramp(t_ns)
        desired = self._advance(ff, t_ns)
        if desired is not ff:
            self.counts["advanced"] += 1
        if ff_now is not None:
            now = self._advance(ff_now, now_ns)
            desired = Desired(t_ns, desired.y, desired.v, now.dv, now.u)
            self.counts["late_estimates"] += 1
        if self.state == STOPPED and self._armed and self.consistency_reason(y, v, desired) is None:
            self._start()
        if self.state == TRACKING:
            try:
                u = self.law.command(y, v, desired)
            except ControllerError as exc:
                self.counts["controller_errors"] += 1
                self._stop(f"controller error: {exc}", fault=True)
                return self._ramp(t_ns)
            return self._emit(u, "track", t_ns)
        return self._ramp(t_ns)

    def _damping(self) -> bool:
        return (self.state == STOPPED and self.damp_swing and self._damp_ok and self.law.mode != "sc"
                and (self.rest is not None or self.law.limiter.previous == (0.0, 0.0)))

    def _damp(self, t_ns: int, y, v) -> Command:
        """Damped hold (module docstring): the law's command towards rest at the point where the drives stopped."""
        if self.rest is None:
            self.rest = _Rest(float(y[0]), float(y[1]))
            self.counts["holds"] += 1
        try:
            u = self.law.command(y, v, self.rest)
        except ControllerError as exc:
            self.counts["controller_errors"] += 1
            self.rest, self._damp_ok = None, False   # no damping until the next start: plain ramp to zero
            self.reason += f"; swing damping failed: {exc}"
            return self._ramp(t_ns)
        return self._emit(u, "damp", t_ns)

    def _ramp(self, t_ns) -> Command | None:
        was_zero = self.law.limiter.previous == (0.0, 0.0)
        u = self.law.limiter.apply(0.0, 0.0)
        if was_zero and not self.hold:
            return None
        return self._emit(u, "ramp", t_ns)

    def _emit(self, u, kind: str, t_ns) -> Command:
        sat = kind == "track" and bool(self.law.limiter.saturated)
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
        checks = (("trolley position", y[0] - desired.y[0], tol.position, "m"),
                  ("rope length", y[1] - desired.y[1], tol.position, "m"),
                  ("swing angle", y[2] - desired.y[2], tol.angle, "rad"),
                  ("trolley velocity", v[0] - desired.v[0], tol.velocity, "m/s"),
                  ("rope velocity", v[1] - desired.v[1], tol.velocity, "m/s"),
                  ("swing rate", v[2] - desired.v[2], tol.swing_rate, "rad/s"))
        for name, err, lim, unit in checks:
            if not abs(err) <= lim:
                return f"{name} is {err:+.4g} {unit} off the desired state (limit {lim:g} {unit})"
        return None

    def enable(self, now_ns: int) -> tuple:
        """Request tracking: (True, message) or (False, reason)."""
        if self.state == TRACKING:
            return True, "already tracking"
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

    def stop(self, reason: str = "stopped by ~/stop") -> None:
        """E-stop: ramp to zero and stay stopped until ``enable``."""
        self._stop(reason, fault=False)

    def _start(self) -> None:
        self.law.reset(self.law.limiter.previous)
        self.state, self.reason, self.faulted, self._armed = TRACKING, "tracking", False, False
        self.rest, self._damp_ok = None, True

    def _stop(self, reason: str, fault: bool) -> None:
        self.state, self.reason, self._armed = STOPPED, reason, False
        self.faulted = self.faulted or fault
