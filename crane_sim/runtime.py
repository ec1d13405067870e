"""The simulated driver's policy without ROS: what crane_sim does around the plant (crane_sim.plant.CranePlant).

- Zero-order hold of the latest valid command over each period dt; the driver's command watchdog: without a
  valid command for ``command_timeout`` (judged at the start of each step) the drives are commanded to zero and
  their acceleration limits bring them to rest.
- Real time (``on_tick``): a timer steps the plant over [t_k-1, t_k), t_k = origin + k dt. The first state is
  stamped on the timer's phase (the tick it was scheduled for, not the time a late first tick came), and an on-time
  tick less than dt after the last state teaches the phase (the first tick was late). A tick late by whole
  periods catches up, at most ``max_catch_up`` steps, the rest is skipped; one publication per tick.
- Sim time (lockstep, ``begin_lockstep`` / ``on_command`` / ``on_poll``): this driver is the clock source. After
  publishing the state at t_k it waits for the answer, the controller's next command: it must continue the DDS
  publication sequence of the previous answer (up to SEQ_WINDOW ahead: a keep-last writer may replace a sample it
  had not sent) and be published after the measurements (source timestamp), else it is a foreign, stale or extra
  command and ignored; an invalid answer answers too (the drives hold, as after a lost one). Without an answer
  for ``lockstep_timeout`` of wall time the plant steps with the held command (a missed step) and the sequence is
  learnt again from the next command (a restarted controller is a new writer).
- Resync after a missed step: the late answer to the state the plant stepped past still comes, and the first
  command after the new state would be taken for its answer - the loop then runs one period behind for the rest of
  the run (measured: the SMC, whose drive inverse assumes its command holds from the state it saw, ended 120-140
  mm off trajectory 1 instead of 3-5 mm; the LQR barely notices). A command carries no stamp, so the lockstep
  resyncs by draining: after a missed step (once answers came) an answer is held for ``RESYNC_QUIET_NS`` of wall
  time, a newer answer in that time replaces it (the answer to the newer state; counted ``replaced_answers``), and
  plain lockstep resumes after ``RESYNC_STEPS`` steps in a row without a replacement (``resync_steps`` counts the
  held steps). While it resyncs a command is counted on arrival and stepped on later, so the node's
  ``commands_received`` and ``steps`` may differ by one then.
- Re-arm (``rearm_on_zero``, off by default): once the watchdog stopped the drives, a command moves them again
  only after a zero command came (counted ``unarmed_commands`` until then). A link that comes back after a
  partition delivers what the controller sent without seeing the crane (an open-loop stop plan, a ramp from a speed
  the drives no longer have); obeyed, it moved the stopped crane again at 0.66 m/s (test_two_hosts). The controller
  ends every stop on an exact zero, which re-arms the driver for the next plan. Off by default because it also
  latches a hiccup: after a control PC missed command_timeout once mid-stop the rest of its swing-aware stop is
  ignored (most likely what ended one run of test_faults_processes on a loaded machine in a hard stop with 0.09
  rad of swing; crane_sim's log of it was not kept).
- A plant error (crane_sim.plant.PlantError) stops the simulation for good (``state`` fault).

Times are integer ns: ``now_ns`` on the node clock (sim time in lockstep), ``wall_ns`` steady, ``sys_ns`` the
system clock DDS stamps source timestamps with. crane_sim.node is the ROS surface of this class.
"""
from __future__ import annotations

from .plant import PlantError

__all__ = ["PlantRuntime", "COUNTERS", "WAIT_GRAPH", "LOCKSTEP", "FAULT", "SEQ_WINDOW", "RESYNC_STEPS",
           "RESYNC_QUIET_NS"]

WAIT_GRAPH, LOCKSTEP, FAULT = "waiting for graph", "lockstep", "fault"
#: how far the answering writer's sequence may jump in one step (samples replaced before they were sent)
SEQ_WINDOW = 16
#: after a missed step: steps in a row whose answer no newer one replaced before plain lockstep resumes
RESYNC_STEPS = 3
#: ... and how long (wall ns) an answer is held for a newer one: a few periods' work of a busy graph, at most
#: half the lockstep timeout
RESYNC_QUIET_NS = 20_000_000
COUNTERS = ("steps", "watchdog_stops", "missed_steps", "catch_up_steps", "skipped_periods", "duplicate_ticks",
            "clock_backwards", "foreign_commands", "stale_commands", "extra_commands", "resync_steps",
            "replaced_answers", "unarmed_commands")


class PlantRuntime:
    """See the module docstring. ``t0_ns`` given: sim time (lockstep from t0, rounded up to the dt grid of the
    others), else real time on the node clock."""

    def __init__(self, plant, measurement, dt_ns: int, command_timeout_ns: int, max_catch_up: int,
                 lockstep_timeout_ns: int = 0, t0_ns: int | None = None, rearm_on_zero: bool = False):
        self.plant, self.measurement = plant, measurement   # the plant and its current measurement
        self.dt_ns, self.max_catch_up = int(dt_ns), int(max_catch_up)
        self.configure(command_timeout_ns, lockstep_timeout_ns, rearm_on_zero)
        self.sim_mode = t0_ns is not None
        self.counts = dict.fromkeys(COUNTERS, 0)
        self.events = []                # (level, text) for the node to log once
        self.k = 0                      # steps taken
        self.cmd, self.cmd_ns = None, None   # the latest valid command and when it came (node clock)
        self.stopped = False            # the watchdog commands zero (until re-armed, with rearm_on_zero)
        self._unarmed_warned = False    # the commands ignored since this stop were reported
        self.fault = ""
        self.missed_window = 0          # lockstep timeouts since the diagnostics last looked
        self._answered, self._publish_wall, self._publish_sys = False, 0, 0
        self._expect_seq = None         # publication sequence number of the next answer
        self.resync_left = 0            # steps in a row without a replaced answer still to go (module docstring)
        self._replaced, self._answer_wall, self._had_answer = False, 0, False
        if self.sim_mode:
            self.state, self.origin = WAIT_GRAPH, None
            self.t_ns = -(-int(t0_ns) // self.dt_ns) * self.dt_ns
        else:
            self.state, self.origin, self.t_ns = LOCKSTEP, None, None   # (real time: steps on every tick)

    def configure(self, command_timeout_ns: int, lockstep_timeout_ns: int, rearm_on_zero: bool = False) -> None:
        """The settings that may change at run time."""
        self.cmd_timeout_ns, self.lockstep_timeout_ns = int(command_timeout_ns), int(lockstep_timeout_ns)
        self.rearm_on_zero = bool(rearm_on_zero)

    def now_ns(self, clock_ns: int) -> int:
        """The node time of a command's arrival: the simulated time in lockstep, else the node clock."""
        return self.t_ns if self.sim_mode else clock_ns

    # ------------------------------------------------------------------------------------ commands
    def answers(self, seq: int | None, src_ns: int | None) -> bool:
        """Sim time: does a command with DDS publication sequence ``seq`` and source timestamp ``src_ns`` (None:
        unknown) answer the measurements published last? (module docstring)"""
        expect = self._expect_seq
        if not (expect is None or seq is None or expect <= seq < expect + SEQ_WINDOW):
            self.counts["foreign_commands"] += 1
            return False
        if seq is not None:
            self._expect_seq = seq + 1
        if self.state != LOCKSTEP:
            return False
        stale = src_ns is not None and src_ns < self._publish_sys
        if self._answered:
            if self.resync_left and not stale:   # resyncing: the newer answer (to the newer state) replaces it
                self._replaced = True
                self.counts["replaced_answers"] += 1
                return True
            self.counts["extra_commands"] += 1   # a second command of the controller for one step
            return False
        if stale:
            self.counts["stale_commands"] += 1
            return False
        return True

    @property
    def resyncing(self) -> bool:
        """After a missed step: an answer waits for a newer one (``on_poll`` steps), else it steps at once."""
        return self.resync_left > 0

    def on_command(self, clock_ns: int, u, answers: bool = False, wall_ns: int = 0) -> None:
        """A command arrived (at steady ``wall_ns``): ``u`` the valid (u_s, u_l) in m/s or None for an invalid one;
        ``answers`` the lockstep's verdict (``answers``). In lockstep the plant holds the answer only, in real time
        every valid command (a ros2_control velocity controller obeys every writer)."""
        if answers:
            self._answered, self._answer_wall = True, int(wall_ns)   # an invalid answer answers too
            self._had_answer = True
        if u is not None and (answers or not self.sim_mode):
            u = (float(u[0]), float(u[1]))
            if self.stopped and self.rearm_on_zero:
                if u != (0.0, 0.0):
                    if not self._unarmed_warned:
                        self._unarmed_warned = True
                        self.events.append(("warn", "commands after a watchdog stop are ignored until a zero "
                                                    "command re-arms the drives"))
                    self.counts["unarmed_commands"] += 1
                    return
                self.stopped, self._unarmed_warned = False, False
                self.events.append(("info", "re-armed by a zero command"))
            self.cmd, self.cmd_ns = u, self.now_ns(clock_ns)

    @property
    def answered(self) -> bool:
        return self._answered

    def drive_command(self, now_ns: int) -> tuple:
        """The latest valid command, or zero once it is older than command_timeout (watchdog)."""
        if self.cmd is None:
            return (0.0, 0.0)
        if self.stopped and self.rearm_on_zero:
            return (0.0, 0.0)
        if now_ns - self.cmd_ns > self.cmd_timeout_ns:
            if not self.stopped:
                self.stopped = True
                self.counts["watchdog_stops"] += 1
                self.events.append(("warn", f"no valid command for {(now_ns - self.cmd_ns) * 1e-9:.3f} s: drives "
                                            "commanded to zero"))
            return (0.0, 0.0)
        self.stopped = False
        return self.cmd

    def _step(self, t_start_ns: int) -> bool:
        """Hold the command over [t_start, t_start + dt): the answer to the measurement at t_start; the watchdog
        judges its age at t_start in both time bases. False after a plant fault."""
        try:
            self.measurement = self.plant.step(self.drive_command(t_start_ns))
        except PlantError as exc:
            self.state, self.fault = FAULT, str(exc)
            self.events.append(("error", f"plant fault, simulation stopped: {exc}"))
            return False
        self.k += 1
        self.counts["steps"] += 1
        return True

    # ------------------------------------------------------------------------------------ sim time
    def published(self, wall_ns: int, sys_ns: int) -> None:
        """The state at t_ns was published at these times: wait for its answer."""
        self._answered, self._publish_wall, self._publish_sys = False, int(wall_ns), int(sys_ns)

    def begin_lockstep(self) -> None:
        self.state = LOCKSTEP

    def answer_wait_ns(self, wall_ns: int) -> int:
        return wall_ns - self._publish_wall

    def on_poll(self, wall_ns: int) -> bool:
        """Steady timer in lockstep: step if answered, or after lockstep_timeout without an answer (a missed
        step). True if the plant stepped (publish the new state)."""
        if self.state != LOCKSTEP:
            return False
        if not self._answered:
            if wall_ns - self._publish_wall <= self.lockstep_timeout_ns:
                return False
            self.counts["missed_steps"] += 1
            self.missed_window += 1
            self._expect_seq = None   # whoever answers next (a restarted controller: a new writer)
            if self._had_answer:   # (before any answer nothing late can come: no resync at start-up)
                self.resync_left, self._replaced = RESYNC_STEPS, False
            self.events.append(("warn_throttled", "no command within sim_time.command_timeout: stepping with the "
                                                  "held command"))
        elif self.resync_left:
            if wall_ns - self._answer_wall < min(RESYNC_QUIET_NS, self.lockstep_timeout_ns // 2):
                return False
            self.counts["resync_steps"] += 1
            self.resync_left = RESYNC_STEPS if self._replaced else self.resync_left - 1
            self._replaced = False
        return self.lockstep_step()

    def lockstep_step(self) -> bool:
        """One step of the simulated time; True if the plant stepped."""
        if self._step(self.t_ns):
            self.t_ns += self.dt_ns
            return True
        return False

    # ----------------------------------------------------------------------------------- real time
    def on_tick(self, now_ns: int, late_ns: int = 0) -> bool:
        """Real-time timer at now_ns, ``late_ns`` after the tick it was scheduled for (first tick only matters);
        True if there is a new state to publish (at ``t_ns``)."""
        if self.state == FAULT:
            return False
        if self.origin is None:
            # the state of the first tick is stamped on the timer's phase, not with the time it came: a first tick
            # that came late would otherwise move the grid at the second and every consumer's stamp grid with it
            self.origin = self.t_ns = now_ns - late_ns
            return True
        since = now_ns - (self.origin + self.k * self.dt_ns)
        if since < self.dt_ns // 2:
            self.counts["clock_backwards" if since < 0 else "duplicate_ticks"] += 1
            return False
        n = since // self.dt_ns
        if n == 0:
            # timers fire late, never early: an on-time tick less than dt after the last state means the first
            # tick (the origin) was late; learn the timer's phase
            self.origin -= self.dt_ns - since
            n = 1
        if n > self.max_catch_up:
            skip = n - self.max_catch_up
            self.counts["skipped_periods"] += skip
            self.origin += skip * self.dt_ns
            n -= skip
        self.counts["catch_up_steps"] += n - 1
        for _ in range(n):
            if not self._step(self.origin + self.k * self.dt_ns):
                return False
        self.t_ns = self.origin + self.k * self.dt_ns
        return True

    def drain_events(self):
        """The events since the last call (asked every step: nothing allocated when there are none)."""
        if not self.events:
            return ()
        out, self.events = self.events, []
        return out

    def answer(self, u) -> bool:
        """Offline lockstep (crane_sc.analysis.graph_loop, the tests): ``u`` is the controller's answer to the state
        published last; hold it over the next step and wait for the next answer. True if the plant stepped."""
        self.on_command(0, u, self.answers(None, None))
        stepped = self.lockstep_step()
        self.published(0, 0)
        return stepped
