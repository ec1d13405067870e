"""crane_sim.runtime.PlantRuntime without ROS: the driver's stamp grid, catch-up, watchdog and lockstep answers."""
from crane_sim.plant import CranePlant, PlantConfig
from crane_sim.runtime import FAULT, LOCKSTEP, RESYNC_QUIET_NS, RESYNC_STEPS, WAIT_GRAPH, PlantRuntime

DT = 10_000_000
MS = 1_000_000


def _runtime(**kw):
    plant = CranePlant(PlantConfig.for_crane(dt=DT * 1e-9))
    return PlantRuntime(plant, plant.reset((15.0, 4.0, 0.0)), DT, command_timeout_ns=100 * MS, max_catch_up=3,
                        **kw)


def test_real_time_grid_follows_the_timer_phase_and_catches_up_within_bounds():
    rt = _runtime()
    assert rt.on_tick(1_000 * MS + 4 * MS, late_ns=4 * MS) and rt.t_ns == 1_000 * MS   # the scheduled tick
    assert not rt.on_tick(1_000 * MS + 4 * MS) and rt.counts["duplicate_ticks"] == 1
    assert rt.on_tick(1_010 * MS + 1 * MS) and rt.t_ns == 1_010 * MS and rt.k == 1
    # 4 periods late: 3 steps (2 of them catching up), one period skipped (the grid stays, the plant time lags)
    assert rt.on_tick(1_050 * MS) and rt.t_ns == 1_050 * MS and rt.k == 4
    assert rt.counts["catch_up_steps"] == 2 and rt.counts["skipped_periods"] == 1
    assert rt.on_tick(1_150 * MS) and rt.t_ns == 1_150 * MS and rt.k == 7 and rt.counts["skipped_periods"] == 8
    assert not rt.on_tick(1_100 * MS) and rt.counts["clock_backwards"] == 1


def test_an_unknown_late_first_tick_is_learnt_from_the_next_on_time_one():
    rt = _runtime()
    rt.on_tick(1_003 * MS)             # 3 ms late, and the timer could not tell
    assert rt.on_tick(1_010 * MS)      # on time: only 7 ms after the first state
    assert rt.origin == 1_000 * MS and rt.t_ns == 1_010 * MS and rt.k == 1


def test_the_watchdog_zeroes_a_command_older_than_its_timeout_and_a_new_one_releases_it():
    rt = _runtime()   # (a driver without the re-arm rule, the default: the next test has it)
    rt.on_tick(0)
    rt.on_command(0, (0.5, 0.1))
    for k in range(1, 12):
        rt.on_tick(k * DT)
    assert rt.drive_command(11 * DT) == (0.0, 0.0) and rt.stopped and rt.counts["watchdog_stops"] == 1
    assert rt.drive_command(10 * DT) == (0.5, 0.1)   # exactly command_timeout old: still held
    assert [lvl for lvl, _ in rt.drain_events()] == ["warn"]
    rt.on_command(12 * DT, None)   # an invalid command does not feed the watchdog
    assert rt.drive_command(12 * DT) == (0.0, 0.0)
    rt.on_command(12 * DT, (0.2, 0.0))
    assert rt.drive_command(12 * DT) == (0.2, 0.0) and not rt.stopped


def test_after_a_watchdog_stop_only_a_zero_command_rearms_the_drives():
    """rearm_on_zero: a command sent before a lost link and delivered when it came back must not move the drives the
    watchdog stopped; the controller's exact zero re-arms them."""
    rt = _runtime(rearm_on_zero=True)
    rt.on_tick(0)
    rt.on_command(0, (0.5, 0.1))
    for k in range(1, 12):
        rt.on_tick(k * DT)
    assert rt.drive_command(11 * DT) == (0.0, 0.0) and rt.stopped
    rt.on_command(12 * DT, (0.5, 0.1))
    assert rt.drive_command(12 * DT) == (0.0, 0.0) and rt.counts["unarmed_commands"] == 1
    rt.on_command(13 * DT, (0.0, 0.0))
    assert not rt.stopped and rt.drive_command(13 * DT) == (0.0, 0.0)
    rt.on_command(14 * DT, (0.2, 0.0))
    assert rt.drive_command(14 * DT) == (0.2, 0.0)
    assert [lvl for lvl, _ in rt.drain_events()] == ["warn", "warn", "info"]


def test_lockstep_steps_on_the_answer_or_after_the_timeout_with_the_held_command():
    rt = _runtime(lockstep_timeout_ns=50 * MS, t0_ns=5 * MS)
    assert rt.state == WAIT_GRAPH and rt.t_ns == DT     # on the dt grid of the others
    assert not rt.answers(0, 0)                          # not in lockstep yet: learns the sequence only
    rt.begin_lockstep()
    rt.published(wall_ns=0, sys_ns=1_000)
    assert not rt.on_poll(10 * MS)                       # waiting for the answer
    assert rt.answers(1, 1_001)
    rt.on_command(0, (0.3, 0.0), True)
    assert not rt.answers(9, 1_002) and rt.counts["extra_commands"] == 1   # a second command for one step
    assert rt.on_poll(11 * MS) and rt.t_ns == 2 * DT and rt.cmd == (0.3, 0.0)
    rt.published(wall_ns=20 * MS, sys_ns=2_000)
    assert not rt.answers(40, 2_001) and rt.counts["foreign_commands"] == 1   # another writer's sequence
    assert not rt.answers(10, 1_999) and rt.counts["stale_commands"] == 1    # published before the state
    assert not rt.on_poll(70 * MS) and rt.on_poll(71 * MS)                   # timed out: a missed step
    assert rt.counts["missed_steps"] == 1 and rt.t_ns == 3 * DT and rt.answers(77, 3_000)   # re-learnt


def test_after_a_missed_step_the_answer_to_the_newer_state_replaces_the_late_one():
    """The late answer to the state the plant stepped past must not be taken for the next state's answer (the loop
    would run a period behind for good): after a missed step an answer waits RESYNC_QUIET_NS for a newer one."""
    rt = _runtime(lockstep_timeout_ns=50 * MS, t0_ns=0)
    rt.begin_lockstep()
    rt.published(wall_ns=0, sys_ns=500)
    assert rt.on_poll(51 * MS) and not rt.resyncing   # no answer yet: nothing late can come (start-up)
    rt.published(wall_ns=0, sys_ns=600)
    assert rt.answers(4, 700)
    rt.on_command(0, (0.0, 0.0), True)
    assert not rt.resyncing and rt.lockstep_step()   # (the node steps on the answer)
    rt.published(wall_ns=0, sys_ns=1_000)
    assert rt.on_poll(51 * MS) and rt.counts["missed_steps"] == 2 and rt.resyncing   # stepped past state 2
    rt.published(wall_ns=51 * MS, sys_ns=2_000)
    assert rt.answers(5, 2_001)              # the late answer to state 0 (published after state 1) ...
    rt.on_command(0, (0.1, 0.0), True, wall_ns=52 * MS)
    assert not rt.on_poll(60 * MS)           # ... is held, not stepped on
    assert rt.answers(6, 2_002)              # the answer to state 1 replaces it
    rt.on_command(0, (0.2, 0.0), True, wall_ns=61 * MS)
    assert rt.counts["replaced_answers"] == 1 and rt.counts["extra_commands"] == 0
    assert not rt.on_poll(61 * MS + RESYNC_QUIET_NS - 1)
    assert rt.on_poll(61 * MS + RESYNC_QUIET_NS) and rt.cmd == (0.2, 0.0) and rt.t_ns == 4 * DT
    wall, seq = 100 * MS, 7
    for k in range(RESYNC_STEPS):            # steps with one answer each: plain lockstep again
        assert rt.resyncing
        rt.published(wall_ns=wall, sys_ns=3_000 + k)
        assert rt.answers(seq, 3_000 + k)
        rt.on_command(0, (0.3, 0.0), True, wall_ns=wall)
        assert rt.on_poll(wall + RESYNC_QUIET_NS)
        wall, seq = wall + 2 * RESYNC_QUIET_NS, seq + 1
    assert not rt.resyncing and rt.counts["resync_steps"] == 1 + RESYNC_STEPS
    rt.published(wall_ns=wall, sys_ns=9_000)
    assert rt.answers(seq, 9_001)
    rt.on_command(0, (0.4, 0.0), True, wall_ns=wall)
    assert not rt.answers(seq + 1, 9_002) and rt.counts["extra_commands"] == 1   # a second answer: ignored


def test_a_plant_fault_stops_the_simulation():
    rt = _runtime()
    rt.on_tick(0)
    rt.plant.step = lambda u: (_ for _ in ()).throw(__import__("crane_sim.plant").plant.PlantError("diverged"))
    assert not rt.on_tick(DT) and rt.state == FAULT and "diverged" in rt.fault
    assert not rt.on_tick(2 * DT)
    assert rt.drain_events()[-1][0] == "error" and rt.state != LOCKSTEP
