"""The swing estimator's policy without ROS: which measurement is fused when, with which command, and when an
estimate is published, predicted, or withheld (the logic of crane_estimator.node; tested without rclpy).

``EstimatorRuntime`` wraps a SwingEstimator (crane_estimator.ukf). Times are integer ns on the node clock;
physical values SI. Inputs (the records of crane_sc.core.records), each validated by the caller's message
conversion first:

``on_command(now_ns, u, writers)``
    The latest velocity command the drives hold (clipped to the velocity limits as the drives do); each period
    [t - dt, t) is predicted with the command that was current then, zero once it was older than
    ``command_timeout`` (the driver's watchdog). ``writers`` is the number of publishers on the command topic:
    more than one means the drives may hold commands this filter never saw (a ros2_control controller obeys every
    writer), so the swing becomes *unverified* (below) while it lasts.
``on_rope_force(now_ns, ForceSample)``
    Kept in a short buffer by stamp and fused with the joint state of the same stamp (within ``force_tol``)
    whichever of the two arrives first; a force that arrives after its joint state is fused then, as a second
    (sequential) update of that period. A force the load cannot produce (outside ``force_range``, from Eq. 7 and
    the limits) is rejected: no plausible force for ``force_fault`` while joint states arrive makes the swing
    unverified (a broken or forged load cell) until plausible forces return.
``on_joint_states(now_ns, JointSample)``
    On the driver's stamp grid t_prev + n dt (within ``stamp_tol``; t_prev is the stamp of the last sample fused,
    so the grid follows a driver whose timer phase moves): n predicts, then the update; s and l pass an
    innovation gate (``gate`` sigma and ``gate_floor`` m: a forged or glitched sample is not fused;
    ``outlier_limit`` in a row re-initialise the filter with the swing unknown). A gated sample publishes no
    estimate: a second measurement of a stamp whose s, l were not fused (the first was gated - a forgery that won
    the race - or the period was predicted at its deadline) is fused and published (if it was not yet);
    otherwise a repeated stamp is a duplicate. Off-grid and backward stamps are dropped; only when nothing fitted
    the grid for ``resync_time`` while measurements kept arriving (a restarted driver on a new time base) does the
    filter re-initialise, so a flood of off-grid messages is dropped without restarting the filter. A gap above
    ``max_gap`` re-initialises.
    After a silence longer than ``command_timeout`` the driver's watchdog may have braked the drives or not (the
    commands the prediction used may not have reached them: a lost link). A first sample whose drive speeds differ
    from the prediction by more than a drive's lag (``_drives_disagree``) is compared with the silence predicted
    as the driver handled it (the command of its start until command_timeout, then zero: ``_as_braked``, from a
    snapshot of the filter at the silence's start): if that agrees, the filter takes it and keeps its swing;
    otherwise, or when s, l fail the gate, it re-initialises from the sample. Either way the sample is published
    at once, instead of ``outlier_limit`` gated samples without an estimate while a blind controller's commands
    reach the drives again.
    Its ``swing`` (rad, optional): the rope angle of a swing sensor (joint ``swing``), fused when the filter has the
    channel (SwingEstimator swing_sensor), through the same gate (``gate_floor`` read in rad); an initialisation
    with it starts from the measured swing, which is then known (no side to resolve).
``on_deadline(now_ns)``
    The next measurement is late (the caller's timer, dt + a grace after the last one): predict that period and
    publish the prediction, at most ``max_predictions`` periods in a row, so that one late or lost sample never
    leaves the controller without an estimate while a real loss of measurements still stops the crane.

Swing knowledge. Near rest, and whenever the trolley does not accelerate, the rope force and the joint readings
are the same for a swing and its mirror image (phi, phi' negated): after a re-initialisation the filter locks
onto one of the two at random (measured: half of the seeds) and reports a small, wrong uncertainty. So after a
re-initialisation without ``at_rest`` the swing is *ambiguous*: a mirrored filter runs beside the main one
whenever the trolley accelerates, their measurement log-likelihoods are summed, and at ``decide_llr`` the more
likely one wins. While ambiguous the published swing uncertainty is sqrt(sigma^2 + A^2), A the swing amplitude
sqrt(phi^2 + phi'^2 l / g) (the spread of the two mirror images over the cycle), so consumers see an unknown
swing. A swing too small to matter (amplitude below 2 sigma, sigma below half the unknown one) is not
ambiguous - once the trolley moved, or after a whole swing period of it under a standing trolley: a
re-initialised filter's amplitude grows from zero and passes below 2 sigma on the way. *Unverified* (foreign
commands, load-cell fault, drives that do not follow the commands) publishes UNKNOWN_SWING_STD. The controller
tracks and damps only on a known swing (crane_sc.nodes.feedback_supervisor).

The first initialisation takes ``at_rest_first`` (the operator's word that the load hangs still) - which a
restarted estimator repeats whatever the load does. So the claim is checked, passively, while the trolley stands:
a swing of amplitude A makes the rope force oscillate at twice the pendulum frequency with amplitude about
(3/4) A^2 m g, which the filter (believing phi = 0) leaves in its force innovations. A least-squares fit of that
oscillation over 2.5 swing periods (RestCheck) that stands out of the noise (4.5 standard errors, and A above
0.02 rad) makes the swing unknown. On the lab crane (1 N load-cell noise, 4 m rope: 10 s) that found every swing
of 3.4 deg (0.06 rad) and none of 2.3 deg in six seeds each, and never a swing of a load at rest: smaller swings
are below what the load cell can show.

The load's mass (``weighing``, crane_estimator.weighing): after each update with a rope force, the LoadWeigher's
rest window; a weighed mass that differs from the model's replaces it (the filter's mass ratio, which follows a
wrong mass by itself but slowly, is reset to 1). A weighed load above the rating is an *overload*: the swing is
unverified while it lasts.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from crane_sc.core.model import drive_speed_lags
from crane_sc.core.params import CraneParams, Limits
from crane_sc.core.records import Estimate, ForceSample, JointSample  # noqa: F401 - Estimate re-exported
from crane_sc.interfaces import Rejected

from .ukf import EstimatorDivergedError, SwingEstimator
from .weighing import LoadWeigher, WeighingSettings

__all__ = ["EstimatorSettings", "Estimate", "EstimatorRuntime", "MeasurementRejected", "UNKNOWN_SWING_STD",
           "rope_force_range", "COUNTERS"]

#: published swing standard deviation (rad) while the swing is unverified
UNKNOWN_SWING_STD = 1.0
#: m/s of estimated trolley speed above which the passive rest check stops (the lab crane's s' noise is 2 mm/s)
_REST_CHECK_SPEED = 0.02
#: ns the measured drive speeds may disagree with the commands' prediction before the drives count as not
#: following them (EstimatorRuntime._check_following)
FOLLOW_TIME_NS = 150_000_000
#: counters of the runtime (crane_estimator.node puts them on /diagnostics)
COUNTERS = ("received", "published", "predicts", "bridged_predicts", "predicted_estimates", "late_measurements",
            "updates_without_force", "late_force_updates", "gated_s", "gated_l", "gated_swing", "withheld_estimates",
            "outlier_reinits", "watchdog_gap_bridged", "reinit_watchdog_gap", "resets", "reinit_gap", "resyncs",
            "rope_forces", "rope_force_implausible", "rope_force_faults", "drives_not_following", "commands",
            "commands_clipped", "command_timeouts", "foreign_command_events", "foreign_commands", "swing_decisions",
            "swing_mirrored", "rest_checks_failed", "weighings", "overloads", "swing_readings", "swing_missing",
            "swing_invalid")


class MeasurementRejected(Rejected):
    """A measurement dropped by the runtime (stamps, a rope force the load cannot produce)."""

    KINDS = ("stamp_future", "stamp_duplicate", "stamp_backwards", "stamp_off_grid", "implausible")


def rope_force_range(params: CraneParams, limits: Limits, noise_std: float, margin: float = 0.2) -> tuple:
    """(lowest, highest) rope force in N the load can produce within ``limits`` (F_S of Eq. 7 at |phi| <= phi_max,
    |s''|, |l''| <= accel, |phi'| <= dphi_max, l <= l_max), widened by ``margin`` m g and 6 load-cell sigma."""
    m, g = params.load_mass, params.g
    phi, dphi = max(abs(x) for x in limits.phi), max(abs(x) for x in limits.dphi)
    a_s, a_l, l_max = limits.accel[0], limits.accel[1], limits.l[1]
    lo = m * (g * math.cos(phi) - a_s * math.sin(phi) - a_l)
    hi = m * (g + a_s * math.sin(phi) + a_l + l_max * dphi * dphi)
    pad = margin * m * g + 6.0 * noise_std
    return max(0.0, lo - pad), hi + pad


@dataclass(frozen=True)
class EstimatorSettings:
    """The runtime's parameters (ns unless stated; crane_estimator.node maps its ROS parameters onto them)."""

    dt_ns: int
    stamp_tol_ns: int = 1_000_000
    force_tol_ns: int = 2_000_000
    future_ns: int = 50_000_000
    max_gap_ns: int = 500_000_000
    resync_ns: int = 100_000_000
    command_timeout_ns: int = 100_000_000
    rearm_on_zero: bool = False  #: the driver, once its watchdog stopped the drives, waits for a zero command
    max_predictions: int = 5
    gate: float = 6.0
    gate_floor: float = 0.02     #: m: an s or l innovation below this is never an outlier (model mismatch)
    outlier_limit: int = 10
    force_range: tuple = (0.0, math.inf)   #: N
    force_fault_ns: int = 500_000_000
    velocity_limits: tuple = Limits().velocity   #: ((lo, hi) of u_s, (lo, hi) of u_l) in m/s
    at_rest_first: bool = True
    unknown_std: tuple = (2e-3, 2e-3, 0.05, 1e-3, 1e-3, 0.05)   #: initial std when the swing is unknown
    decide_llr: float = 10.0
    weighing: WeighingSettings | None = None   #: weigh the load at rest (crane_estimator.weighing); None: off


class RestCheck:
    """The passive check of an initialisation 'at rest' (module docstring): accumulate the force innovation r(t)
    while the trolley stands and fit r = a cos(2 w t) + b sin(2 w t) + c, w = sqrt(g / l)."""

    def __init__(self, t0_ns: int, periods: float = 2.5, min_swing: float = 0.02):
        self.t0_ns, self.periods, self.min_swing = t0_ns, float(periods), float(min_swing)
        self._ata = np.zeros((3, 3))
        self._atb = np.zeros(3)
        self._rr = 0.0
        self.n = 0
        self.swing = None       #: the detected swing amplitude in rad (None: none detected)

    def add(self, t_ns: int, r: float, l: float, g: float) -> None:
        w2 = 2.0 * math.sqrt(g / l)
        tt = (t_ns - self.t0_ns) * 1e-9
        row = np.array([math.cos(w2 * tt), math.sin(w2 * tt), 1.0])
        self._ata += np.outer(row, row)
        self._atb += row * r
        self._rr += r * r
        self.n += 1

    def due(self, t_ns: int, l: float, g: float) -> bool:
        """Enough data: ``periods`` swing periods since the start."""
        return (t_ns - self.t0_ns) * 1e-9 >= self.periods * 2.0 * math.pi * math.sqrt(l / g) and self.n > 20

    def decide(self, mass: float, g: float) -> float | None:
        """The swing amplitude in rad if the oscillation stands out of the noise, else None."""
        try:
            coef = np.linalg.solve(self._ata, self._atb)
        except np.linalg.LinAlgError:
            return None
        res = max(self._rr - coef @ self._atb, 0.0) / max(self.n - 3, 1)
        amp = math.hypot(coef[0], coef[1])
        se = math.sqrt(2.0 * res / self.n)
        swing = math.sqrt(4.0 * amp / (3.0 * mass * g))
        if amp > 4.5 * se and swing > self.min_swing:
            self.swing = swing
        return self.swing


class EstimatorRuntime:
    """Policy around ``estimator`` (a SwingEstimator); see the module docstring."""

    def __init__(self, estimator: SwingEstimator, settings: EstimatorSettings):
        self.ukf, self.cfg = estimator, settings
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.ready = False
        self.initialised = 0
        self.t_ns = None              # stamp of the filter's state
        self._fused = set()           # channels fused at t_ns
        self._published_t = None      # stamp of the last published estimate
        self._predicted_run = 0
        self._bad_since = None        # node time of the first off-grid / backward drop since an accepted one
        self._gated_run = 0
        self._forces = deque(maxlen=16)   # (stamp, N) of plausible forces, stamps increasing
        self._last_force_stamp = None
        self._last_plausible_ns = None    # node time of the last plausible force
        self._measuring_since = None      # node time joint states started to arrive without plausible forces
        self._cmds = deque(maxlen=128)    # (arrival ns, command)
        self._cmd_stale = False
        self._unarmed = False   # the driver's watchdog stopped the drives and no zero command re-armed them yet
        self._expect_seq = None           # publication sequence number of the next command of our writer
        self.foreign = False              # more than one command publisher right now
        self.force_fault = None           # reason while the load cell is faulted
        self.ambiguous = False            # swing sign unresolved (module docstring)
        self._mirror = None               # SwingEstimator of the mirrored hypothesis
        self.drives_not_following = None  # reason while the measured drives do not follow the commands
        self._disagree_since = None       # stamp since which they disagree with the prediction
        self._agree_since = None          # ... and since which they agree again, while not following
        self._spare = None                # SwingEstimator for a silence predicted as the driver's watchdog saw it
        self._snap_t = None               # stamp of the filter kept in _spare (the start of the silence)
        self._llr = 0.0                   # log-likelihood of main minus mirror, while ambiguous
        self._small_since = None          # stamp since which the ambiguous swing is below its uncertainty
        self._probed = False              # the trolley moved since the swing became ambiguous
        self.events = []                  # (level, text) for the node to log once; drained by the node
        self.diverged = 0
        self._rest_check = None           # RestCheck of an initialisation 'at rest', while it runs
        self._swing = None                # the swing sensor's reading of the sample being handled (rad)
        # how far a drive that gets the commands may be from the prediction (_drives_disagree): a tau + 6 sigma
        alim, noise, p = estimator.accel_limits, estimator.measurement_noise, estimator.p
        lags = None if alim is None else drive_speed_lags(p, alim)
        self._lag_tol = None if lags is None else (lags[0] + 6.0 * noise.ds, lags[1] + 6.0 * noise.dl)
        self.weigher = None if settings.weighing is None else LoadWeigher(
            settings.weighing, estimator.p.g, estimator.p.load_mass, estimator.measurement_std("rope_force"))

    # ------------------------------------------------------------------------------------------ state
    @property
    def swing_verified(self) -> bool:
        return not (self.foreign or self.force_fault or self.overload or self.drives_not_following)

    @property
    def overload(self) -> bool:
        """The load weighed at rest exceeds the rated load (crane_estimator.weighing): the crane must not move it."""
        return self.weigher is not None and self.weigher.overload

    def estimate(self, predicted: bool = False) -> Estimate:
        est = self.ukf
        std = est.std
        phi_std = float(std[2])
        if not self.swing_verified:
            phi_std = max(phi_std, UNKNOWN_SWING_STD)
        elif self.ambiguous:   # the two mirror images of the swing lie its amplitude apart, all along the cycle
            phi_std = math.sqrt(phi_std * phi_std + est.y[2] ** 2 + est.v[2] ** 2 * est.y[1] / est.p.g)
        return Estimate(self.t_ns, est.y, est.v, (float(std[0]), float(std[1]), phi_std), predicted)

    def _event(self, level: str, text: str) -> None:
        self.events.append((level, text))

    # ------------------------------------------------------------------------------------------ commands
    def on_command(self, now_ns: int, u, writers: int = 1, seq: int | None = None) -> None:
        """A velocity command; ``writers`` publishers on its topic, ``seq`` its DDS publication sequence number
        (None: unknown). With several writers, a command that does not continue the sequence of the writer seen
        first is not predicted with (in sim time crane_sim's lockstep ignores it too; in real time the swing is
        unverified anyway and the controller stops)."""
        lim = self.cfg.velocity_limits
        clipped = (min(max(float(u[0]), lim[0][0]), lim[0][1]), min(max(float(u[1]), lim[1][0]), lim[1][1]))
        if clipped != (float(u[0]), float(u[1])):
            self.counts["commands_clipped"] += 1
        self.counts["commands"] += 1
        ours = True
        if seq is not None:
            expect = self._expect_seq
            ours = writers <= 1 or expect is None or expect <= seq < expect + 16
            if ours:
                self._expect_seq = seq + 1
            else:
                self.counts["foreign_commands"] += 1
        if ours:
            self._cmds.append((now_ns, clipped))
            if clipped == (0.0, 0.0):
                self._unarmed = False   # re-arms the driver (EstimatorSettings.rearm_on_zero)
        if writers > 1 and not self.foreign:
            self.foreign = True
            self.counts["foreign_command_events"] += 1
            self._event("error", f"{writers} publishers on the command topic: the drives may hold commands this "
                                 "filter did not see; swing estimate unverified")
            if self.ready:
                self._unknown_swing()
        elif writers <= 1 and self.foreign:
            self.foreign = False
            self._event("warn", "one command publisher again; the swing stays unknown until it is resolved")

    def _held_command(self, t_end: int, now: int, late: bool) -> tuple:
        """The command the drives held over [t_end - dt, t_end): the newest, or for a ``late`` measurement (a
        delayed link) the latest that arrived before t_end; zero once it was older than command_timeout at the
        start of the period (the driver's watchdog stopped the drives), and then, with rearm_on_zero, until a zero
        command came (crane_sim.runtime: the driver ignores the others meanwhile)."""
        if late:
            cmd = next((c for c in reversed(self._cmds) if c[0] < t_end), None)
        else:
            cmd, t_end = (self._cmds[-1] if self._cmds else None), now
        stale = not self._watchdog_holds(cmd, t_end - self.cfg.dt_ns)
        if stale and cmd is not None and not self._cmd_stale:
            self.counts["command_timeouts"] += 1
            self._event("warn", "no velocity command within command_timeout: predicting with u = 0")
        self._cmd_stale = stale
        if stale:
            # (as the driver: only a command that went stale stops the drives; before the first one nothing moved)
            self._unarmed = self._unarmed or (cmd is not None and self.cfg.rearm_on_zero)
            return (0.0, 0.0)
        return (0.0, 0.0) if self._unarmed else cmd[1]

    # ------------------------------------------------------------------------------------------ rope force
    def on_rope_force(self, now_ns: int, sample: ForceSample) -> None:
        """A load-cell sample; raises MeasurementRejected for one that is not fused (stamp, implausible value)."""
        t_ns, force = sample.t_ns, sample.force
        cfg = self.cfg
        if self._last_force_stamp is not None and t_ns <= self._last_force_stamp:
            kind = "stamp_duplicate" if t_ns == self._last_force_stamp else "stamp_backwards"
            raise MeasurementRejected(kind, f"stamp {t_ns * 1e-9:.6f} s is not after the previous "
                                               f"{self._last_force_stamp * 1e-9:.6f} s")
        if now_ns and t_ns - now_ns > cfg.future_ns:
            raise MeasurementRejected("stamp_future", f"stamp {t_ns * 1e-9:.6f} s is ahead of the clock")
        lo, hi = cfg.force_range
        if not lo <= force <= hi:
            self.counts["rope_force_implausible"] += 1
            raise MeasurementRejected("implausible", f"{force:.4g} N is outside what the load can produce "
                                                     f"[{lo:.4g}, {hi:.4g}] N")
        self._last_force_stamp = t_ns
        self._forces.append((t_ns, float(force)))
        self._last_plausible_ns = now_ns
        self._measuring_since = None
        self.counts["rope_forces"] += 1
        if self.force_fault is not None:
            self._event("warn", f"plausible rope forces again after: {self.force_fault}")
            self.force_fault = None
        # the force of a period whose joint state came first: a second, sequential update of that period
        if self.ready and "rope_force" not in self._fused and self._fused \
                and abs(t_ns - self.t_ns) <= cfg.force_tol_ns:
            if self._update({"rope_force": float(force)}, late=True):
                self.counts["late_force_updates"] += 1

    def _force_for(self, t_ns: int):
        for stamp, f in reversed(self._forces):
            if abs(stamp - t_ns) <= self.cfg.force_tol_ns:
                return f
            if stamp < t_ns - self.cfg.force_tol_ns:
                return None
        return None

    def _check_force_fault(self, now_ns: int) -> None:
        """No plausible force for force_fault while joint states arrive: the load cell is faulted."""
        if self.force_fault is not None:
            return
        since = self._last_plausible_ns if self._last_plausible_ns is not None else self._measuring_since
        if since is None:
            self._measuring_since = now_ns
            return
        if now_ns - since > self.cfg.force_fault_ns:
            self.force_fault = f"no plausible rope force for {(now_ns - since) * 1e-9:.2f} s"
            self.counts["rope_force_faults"] += 1
            self._event("error", f"load cell fault: {self.force_fault}; swing estimate unverified")

    # ------------------------------------------------------------------------------------------ measurements
    def on_joint_states(self, now_ns: int, sample: JointSample) -> Estimate | None:
        """A /joint_states sample (its ``swing``: the swing sensor's valid angle in rad, or None); returns the
        estimate to publish (None: nothing new to publish). Raises MeasurementRejected for a dropped sample."""
        t, pos, vel, swing = sample.t_ns, sample.position, sample.velocity, sample.swing
        cfg = self.cfg
        self.counts["received"] += 1
        self._swing = self._swing_reading(swing) if self.ukf.swing_sensor else None
        if t - now_ns > cfg.future_ns:
            raise MeasurementRejected("stamp_future", f"stamp {t * 1e-9:.6f} s is {(t - now_ns) * 1e-9:.3f} s ahead "
                                                      "of the clock")
        self._check_force_fault(now_ns)
        if not self.ready:
            return self._initialise(now_ns, t, pos, vel)
        gap = t - self.t_ns
        n = (gap + cfg.dt_ns // 2) // cfg.dt_ns
        if abs(gap) <= cfg.stamp_tol_ns:
            if {"s", "l"} <= self._fused:
                raise MeasurementRejected("stamp_duplicate", f"stamp {t * 1e-9:.6f} s repeats the previous one")
            # this period was predicted at its deadline, or its first sample was gated: fuse this one
            late = self._published_t == self.t_ns
            ok = self._update(self._channels(pos, vel, t), late=late, vel=vel)
            if ok and self.ready:
                self._follow(t)
            self._accepted()
            if late:
                self.counts["late_measurements"] += 1
                return None
            return self._publish() if ok else None
        if gap < 0:
            return self._bad(now_ns, t, pos, vel, "stamp_backwards",
                             f"stamp {t * 1e-9:.6f} s is {-gap * 1e-9:.6f} s before the previous")
        if abs(gap - n * cfg.dt_ns) > cfg.stamp_tol_ns:
            return self._bad(now_ns, t, pos, vel, "stamp_off_grid",
                             f"gap {gap * 1e-9:.6f} s is not a multiple of dt = {cfg.dt_ns * 1e-9:g} s")
        self._accepted()
        if gap > cfg.max_gap_ns:
            self.counts["reinit_gap"] += 1
            self._event("warn", f"joint_states gap of {gap * 1e-9:.3f} s > max_gap: re-initialising")
            return self._initialise(now_ns, t, pos, vel)
        # late: stamped a period or more before the clock (stamps and clock of one machine, within max_gap)
        late = cfg.dt_ns - cfg.stamp_tol_ns <= now_ns - t <= cfg.max_gap_ns
        # silent for longer than the driver's watchdog (since the last fused sample, deadline predictions included)
        unseen = gap + self._predicted_run * cfg.dt_ns > cfg.command_timeout_ns
        if n > 1 and self._predicted_run == 0:
            self._snapshot()
        try:
            for i in range(n):   # the age at the start of each period, as the driver's watchdog judges it
                self._predict(self._held_command(self.t_ns + cfg.dt_ns, now_ns, late))
        except EstimatorDivergedError as exc:
            return self._diverged(exc)
        self.counts["predicts"] += n
        if n > 1:
            self.counts["bridged_predicts"] += n - 1
        if unseen and vel is not None and self._drives_disagree(vel, self.ukf.v):
            braked = self._as_braked(t)
            if braked is None or self._drives_disagree(vel, braked.v):
                return self._reinit_unseen(t, pos, vel)
            self._adopt_braked(braked)
        elif vel is not None:
            self._check_following(t, vel)
        self._update(self._channels(pos, vel, t), unseen=unseen, vel=vel)
        if not self.ready:   # diverged in the update
            return None
        self._follow(t)
        if not {"s", "l"} <= self._fused:
            # s or l failed the gate: a forged or glitched sample, possibly racing the real one - publish with the
            # second sample of this stamp, else at the deadline (a prediction; sim time: the lockstep times out)
            self.counts["withheld_estimates"] += 1
            return None
        return self._publish()

    def _swing_reading(self, swing) -> float | None:
        """The swing sensor's reading of a sample if it is a finite number, else None: the sample is fused without
        it (counted: swing_missing, swing_invalid; valid ones under swing_readings)."""
        if swing is None:
            self.counts["swing_missing"] += 1
            return None
        if isinstance(swing, bool) or not isinstance(swing, (int, float)) or not math.isfinite(swing):
            self.counts["swing_invalid"] += 1
            return None
        self.counts["swing_readings"] += 1
        return float(swing)

    def _follow(self, t: int) -> None:
        """The grid follows the driver's stamps: a real-time driver that learns or drifts its timer phase moves
        them by a fraction of stamp_tol now and then (crane_sim: its first tick is late). Once s and l of the
        sample stamped ``t`` are fused, the state and its estimate carry that stamp; a gated (forged) sample does
        not move the grid."""
        if {"s", "l"} <= self._fused:
            self.t_ns = t

    def on_deadline(self, now_ns: int) -> Estimate | None:
        """The next measurement is late: predict its period and return the prediction (module docstring)."""
        if not self.ready or self._predicted_run >= self.cfg.max_predictions:
            return None
        if self._predicted_run == 0:
            self._snapshot()
        try:
            self._predict(self._held_command(self.t_ns + self.cfg.dt_ns, now_ns, False))
        except EstimatorDivergedError as exc:
            return self._diverged(exc)
        self._predicted_run += 1
        self.counts["predicts"] += 1
        self.counts["predicted_estimates"] += 1
        return self._publish(predicted=True)

    # ------------------------------------------------------------------------------------------ helpers
    def _channels(self, pos, vel, t: int) -> dict:
        """The measurement channels of a sample at t not yet fused in this period (a second sample of a stamp
        adds only what the first did not: a channel is never fused twice)."""
        z = {"s": float(pos[0]), "l": float(pos[1])}
        if vel is not None and self.ukf.use_velocity:
            z["ds"], z["dl"] = float(vel[0]), float(vel[1])
        if self._swing is not None:
            z["swing"] = float(self._swing)
        f = self._force_for(t) if "rope_force" not in self._fused else None
        if f is not None:
            z["rope_force"] = f
        return {k: val for k, val in z.items() if k not in self._fused}

    def _accepted(self) -> None:
        self._bad_since = None

    def _bad(self, now_ns, t, pos, vel, kind: str, reason: str):
        """A sample off the grid or backwards: dropped; only such samples for resync_time re-initialise."""
        if self._bad_since is None:
            self._bad_since = now_ns
        elif now_ns - self._bad_since >= self.cfg.resync_ns:
            self.counts["resyncs"] += 1
            self._event("warn", f"{reason}; nothing on the grid for {(now_ns - self._bad_since) * 1e-9:.2f} s: "
                                "re-initialising (restarted driver)")
            self._bad_since = None
            return self._initialise(now_ns, t, pos, vel)
        raise MeasurementRejected(kind, reason)

    # ------------------------------------------------------------------------------------------ a silence
    def _snapshot(self) -> None:
        """Before the first period predicted without its measurement: keep the filter as it is, so that a silence
        beyond the driver's watchdog can be predicted again as the driver handled it (``_as_braked``). A copy is
        made once; later snapshots only assign state and covariance."""
        if self._spare is None:
            self._spare = _copy(self.ukf)
        self._spare.assign(self.ukf)
        self._snap_t = self.t_ns

    def _watchdog_holds(self, cmd, period_start: int) -> bool:
        """The driver's watchdog as this filter models it (crane_sim.runtime is the driver's own): the command
        ``cmd`` (arrival ns, u) holds the drives over a period that starts at most command_timeout after it
        arrived; no command holds nothing."""
        return cmd is not None and period_start - cmd[0] <= self.cfg.command_timeout_ns

    def _as_braked(self, t: int):
        """The silence from the snapshot to ``t`` predicted as the driver held the drives when no command reached
        it: the command in force at the silence's start until it was older than command_timeout, then zero (its
        watchdog). The spare filter, or None (no snapshot of this silence, or it diverged)."""
        cfg, t0 = self.cfg, self._snap_t
        if t0 is None or self._spare is None:
            return None
        cmd = next((c for c in reversed(self._cmds) if c[0] < t0 + cfg.dt_ns), None)
        try:
            for k in range(int(round((t - t0) / cfg.dt_ns))):
                start = t0 + k * cfg.dt_ns
                fresh = self._watchdog_holds(cmd, start) and not self._unarmed
                self._spare.predict(cmd[1] if fresh else (0.0, 0.0))
        except EstimatorDivergedError:
            return None
        return self._spare

    def _adopt_braked(self, braked) -> None:
        """The sample agrees with the drives braked by the driver's watchdog, not with the commands predicted with
        (a lost link): the filter takes that prediction and keeps its swing; the driver, if it re-arms only on a
        zero command, now waits for one."""
        self.ukf.assign(braked)
        self._mirror = None   # drawn again from the main filter
        self._snap_t = None
        self._unarmed = self.cfg.rearm_on_zero and not (self._cmds and self._cmds[-1][1] == (0.0, 0.0))
        self.counts["watchdog_gap_bridged"] += 1
        self._event("warn", "measurements back after a silence longer than the driver's watchdog, the drives slowed "
                            "as that watchdog brakes them (the commands sent meanwhile did not reach them): the "
                            "silence is predicted so")

    def _check_following(self, t: int, vel) -> None:
        """Measured drive speeds away from the predicted ones (``_drives_disagree`` with a quarter of the speed as
        slack) for FOLLOW_TIME: the drives do not follow the commands this filter predicts with (a driver that
        does not receive them, a wrong topic, a drive fault). The swing is unverified until they agree again for
        FOLLOW_TIME (the filter's re-initialisations on the gate make them agree for a moment), and unknown after
        it (it was predicted with those commands)."""
        if self._drives_disagree(vel, self.ukf.v, slack=0.25):
            self._agree_since = None
            if self._disagree_since is None:
                self._disagree_since = t
            if self.drives_not_following is None and t - self._disagree_since >= FOLLOW_TIME_NS:
                v = self.ukf.v
                self.drives_not_following = (
                    f"the drives do not follow the commands: measured s' {float(vel[0]):.3f}, l' {float(vel[1]):.3f} "
                    f"m/s, predicted from the commands {v[0]:.3f}, {v[1]:.3f} m/s for "
                    f"{(t - self._disagree_since) * 1e-9:.2f} s (does the driver receive them?)")
                self.counts["drives_not_following"] += 1
                self._event("error", self.drives_not_following + "; swing estimate unverified")
            return
        if self.drives_not_following is None:
            self._disagree_since = None
            return
        if self._agree_since is None:
            self._agree_since = t
        if t - self._agree_since >= FOLLOW_TIME_NS:
            self.drives_not_following = self._disagree_since = self._agree_since = None
            self._event("warn", "the drives follow the commands again; the swing is unknown until resolved")
            self._unknown_swing()

    def _drives_disagree(self, vel, v, slack: float = 0.0) -> bool:
        """A measured drive speed differs from the predicted one ``v`` by more than a tau + 6 sigma (+ ``slack``
        |v|; acceleration limit, time constant, velocity noise): a drive that got the commands the prediction used
        follows it closer (a time constant off by half costs a tau / 2), one its driver's watchdog braked is
        slower by a (silence - command_timeout) - tau."""
        tol = self._lag_tol
        if tol is None:
            return False
        return (abs(float(vel[0]) - v[0]) > tol[0] + slack * abs(v[0])
                or abs(float(vel[1]) - v[1]) > tol[1] + slack * abs(v[1]))

    def _reinit_unseen(self, t: int, pos, vel, publish: bool = True):
        """After a silence beyond the driver's watchdog the sample contradicts the prediction: the drives did not
        get the commands it was made with (a lost link; module docstring). Re-initialise from the sample at once."""
        self.counts["reinit_watchdog_gap"] += 1
        self._event("warn", "the first measurement after a silence longer than the driver's watchdog contradicts "
                            "the prediction (the drives did not get the commands it used): re-initialising from it "
                            "with the swing unknown")
        return self._initialise(None, t, pos, vel, publish=publish)

    def _predict(self, u) -> None:
        if self._fused and "rope_force" not in self._fused:   # the period that ends was fused without a force
            self.counts["updates_without_force"] += 1
        self.ukf.predict(u)
        if self._mirror is not None:
            try:
                self._mirror.predict(u)
            except EstimatorDivergedError:
                self._mirror = None
        self.t_ns += self.cfg.dt_ns
        self._fused = set()

    def _update(self, z: dict, late: bool = False, unseen: bool = False, vel=None) -> bool:
        """Fuse ``z`` (gate on s, l); False if the filter diverged (then not ready). ``unseen``: the prediction
        may rest on commands the drives did not get (module docstring): one sample outside the gate
        re-initialises. ``vel``: the sample's measured drive speeds (a re-initialisation starts from them)."""
        try:
            # the swing sensor's angle passes the same gate (its floor read in rad: a glitch of more than about a
            # degree from the prediction is not fused)
            rejected = self.ukf.update(z, gate=self.cfg.gate, gated=("s", "l", "swing"), gate_floor=self.cfg.gate_floor)
        except EstimatorDivergedError as exc:
            self._diverged(exc)
            return False
        if self._mirror is not None:
            try:
                self._mirror.update({k: v for k, v in z.items() if k not in rejected})
            except EstimatorDivergedError:
                self._mirror = None   # drawn again from the main filter at the next update
        for ch in rejected:
            self.counts["gated_" + ch] += 1
        self._fused |= set(z) - set(rejected)
        if rejected and unseen and {"s", "l"} & set(rejected):
            self._reinit_unseen(self.t_ns, (z["s"], z["l"]), vel, publish=False)
            return True
        if rejected and not late:
            self._gated_run += 1
            if self._gated_run >= self.cfg.outlier_limit:
                self.counts["outlier_reinits"] += 1
                self._event("error", f"{self._gated_run} measurements in a row outside the gate (s, l far from the "
                                     "model): re-initialising with the swing unknown")
                self._gated_run = 0
                self._initialise(None, self.t_ns, (z["s"], z["l"]), vel, publish=False)
                return True
        elif {"s", "l"} <= self._fused:
            self._gated_run = 0
            self._predicted_run = 0
        if self._rest_check is not None:
            self._check_rest()
        if self.weigher is not None and "rope_force" in z and "rope_force" not in rejected:
            self._weigh(z["rope_force"])
        self._resolve_swing()
        return True

    def _weigh(self, force: float) -> None:
        """Feed the rest window of the load weigher; adopt a new mass, report an overload (module docstring)."""
        est, w = self.ukf, self.weigher
        was = w.overload
        mass = w.add(self.t_ns, force, est._u if est._u is not None else (0.0, 0.0), est.y[:2])
        if mass is not None:
            self.counts["weighings"] += 1
            self._event("info", f"load weighed at rest: {mass:.4g} kg (the model had {est.p.load_mass:.4g} kg, "
                                f"the filter's mass estimate {est.load_mass:.4g} kg)")
            # the filter's mass ratio follows a wrong mass by itself (crane_estimator.ukf); the weighed one sets it
            # at once. The swing estimate stays: a restart at rest would lose a swing the window allowed (< 5 deg)
            est.set_load_mass(mass)
            self._spare = None   # copied again with the new mass
            if self._mirror is not None:
                self._mirror.set_load_mass(mass)
        if w.overload and not was:
            self.counts["overloads"] += 1
            self._event("error", f"overload: the load weighs {w.weighed:.4g} kg, more than "
                                 f"{w.cfg.overload:g} x the rated {w.cfg.rated_mass:.4g} kg; swing estimate "
                                 "unverified (the controller does not move it)")
        elif was and not w.overload:
            self._event("warn", f"no overload any more: the load weighs {w.weighed:.4g} kg")

    def _check_rest(self) -> None:
        """Feed the passive check of 'at rest' (RestCheck); a swing found makes the swing unknown."""
        chk, est = self._rest_check, self.ukf
        u = est._u if est._u is not None else (0.0, 0.0)
        # the trolley is driven (or still moving: 10 x the velocity noise): the model explains the force now
        if abs(u[0]) > 1e-3 or abs(est.v[0]) > _REST_CHECK_SPEED:
            self._rest_check = None
            return
        r = est.innovation("rope_force")
        if r is None:
            return
        p = est.p
        chk.add(self.t_ns, r, est.y[1], p.g)
        if chk.due(self.t_ns, est.y[1], p.g):
            self._rest_check = None
            swing = chk.decide(est.load_mass, p.g)
            if swing is not None:
                self.counts["rest_checks_failed"] += 1
                self._event("warn", f"the load swings (about {math.degrees(swing):.1f} deg, from the rope force) "
                                    "although it was taken to hang still (initial.at_rest): swing unknown")
                self._unknown_swing()

    def _publish(self, predicted: bool = False) -> Estimate:
        self._published_t = self.t_ns
        self.counts["published"] += 1
        return self.estimate(predicted)

    def _diverged(self, exc) -> None:
        self.ready = False
        self.diverged += 1
        self.counts["resets"] += 1
        self._event("error", f"estimator diverged, no estimate until re-initialised: {exc}")
        return None

    def _initialise(self, now_ns, t: int, pos, vel, publish: bool = True):
        first_at_rest = self.initialised == 0 and self.cfg.at_rest_first
        v0 = None if vel is None else (float(vel[0]), float(vel[1]), 0.0)
        # a re-initialisation keeps what the filter learnt of the load's mass (a gap does not change it)
        mass = None if self.initialised == 0 else self.ukf.mass_ratio
        measured = self._swing is not None   # a swing sensor: the swing is measured, its side known
        std = None if first_at_rest else self.cfg.unknown_std
        if measured:
            std = list(self.cfg.unknown_std)
            std[2] = self.ukf.measurement_std("swing")
        self.ukf.reset((float(pos[0]), float(pos[1]), float(self._swing) if measured else 0.0), v0, std, mass)
        self.ready, self.t_ns, self._fused = True, t, {"s", "l", "rope_force", "swing"}   # nothing left to fuse
        self._predicted_run = self._gated_run = 0
        self.initialised += 1
        self.ambiguous, self._mirror, self._llr = not (first_at_rest or measured), None, 0.0
        self._small_since, self._probed = None, False
        self._rest_check = RestCheck(t) if first_at_rest and not measured else None
        self._event("info", f"filter initialised at t = {t * 1e-9:.3f} s, s = {pos[0]:.4f} m, l = {pos[1]:.4f} m"
                    + (f", phi = {self._swing:.4f} rad (swing sensor)" if measured else
                       "" if first_at_rest else " (swing unknown)"))
        return self._publish() if publish else None

    def _unknown_swing(self) -> None:
        """The swing estimate lost its basis (foreign commands): uncertainty reset, sign to be resolved again."""
        self.ukf.forget_swing(self.cfg.unknown_std)
        self.ambiguous, self._mirror, self._llr = True, None, 0.0
        self._small_since, self._probed = None, False

    # ------------------------------------------------------------------------------------------ swing sign
    def _resolve_swing(self) -> None:
        """After each update while ambiguous (module docstring): keep the mirrored hypothesis beside the main
        filter, compare their evidence while the trolley accelerates, decide at decide_llr."""
        if not self.ambiguous:
            return
        est = self.ukf
        y, v, std = est.y, est.v, est.std
        omega2 = self.ukf.p.g / y[1]
        amplitude = math.sqrt(y[2] ** 2 + v[2] ** 2 / omega2)
        u = est._u if est._u is not None else (0.0, 0.0)
        if abs(u[0]) >= 1e-3 or abs(v[0]) >= 1e-3:
            self._probed = True   # the trolley moved: the swing's effect on the measurements is first order
        if amplitude < 2.0 * std[2] and std[2] < 0.5 * self.cfg.unknown_std[2]:
            # under a trolley that has stood since the swing became unknown, for a whole swing period: the
            # re-initialised filter's amplitude grows from zero (the rope force sees the swing only to second
            # order) and was below twice its uncertainty for a moment on the way - it then locked onto the mirror
            # image of a 5 deg swing with a confident 0.4 deg
            if self._small_since is None:
                self._small_since = self.t_ns
            if self._probed or (self.t_ns - self._small_since) * 1e-9 >= 2.0 * math.pi / math.sqrt(omega2):
                self._decided("the swing is below its uncertainty (no sign to resolve)")
                return
        else:
            self._small_since = None
        if self._mirror is None:
            self._mirror = _copy(est)
            self._mirror.assign(est, mirrored=True)
            self._llr = 0.0
            return
        l_main, l_mirror = est.log_likelihood(), self._mirror.log_likelihood()
        if l_main is not None and l_mirror is not None:
            self._llr += l_main - l_mirror
        still = abs(u[0]) < 1e-3 and abs(v[0]) < 1e-3   # symmetric phase: nothing tells the images apart
        if self._llr >= self.cfg.decide_llr:
            self._decided(f"swing side resolved (log-likelihood ratio {self._llr:.1f})")
        elif self._llr <= -self.cfg.decide_llr:
            est.assign(self._mirror)
            self._fused = set(self._fused)
            self.counts["swing_mirrored"] += 1
            self._decided(f"swing side resolved: the mirrored swing (log-likelihood ratio {-self._llr:.1f})")
        elif still:
            # keep the second hypothesis the exact mirror image: run separately it would drift to the same side
            self._mirror.assign(est, mirrored=True)

    def _decided(self, why: str) -> None:
        self.ambiguous, self._mirror, self._llr, self._small_since = False, None, 0.0, None
        self.counts["swing_decisions"] += 1
        self._event("info", why)

    def drain_events(self) -> list:
        out, self.events = self.events, []
        return out


def _copy(est: SwingEstimator) -> SwingEstimator:
    import copy
    return copy.deepcopy(est)
