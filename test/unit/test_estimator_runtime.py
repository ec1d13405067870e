"""crane_estimator.runtime without ROS: the estimator's input policy (issue 10, cases 1, 2, 3, 9, 11 and the swing
side after a re-initialisation), on measurements of the simulated crane."""
import math

import numpy as np
import pytest

from crane_estimator.runtime import (UNKNOWN_SWING_STD, EstimatorRuntime, EstimatorSettings, MeasurementRejected,
                                     rope_force_range)
from crane_estimator.ukf import MeasurementNoise, SwingEstimator
from crane_estimator.weighing import WeighingSettings
from crane_sc.core.params import CraneParams, Limits, SensorNoise
from crane_sc.core.records import ForceSample, JointSample
from crane_sim.plant import CranePlant, PlantConfig

P, L = CraneParams(), Limits()
DT_NS = 10_000_000
T0 = 1_000_000_000
NOISE = MeasurementNoise.from_sensors(SensorNoise())


def runtime(**kw):
    cfg = EstimatorSettings(dt_ns=DT_NS, force_range=rope_force_range(P, L, NOISE.rope_force), **kw)
    return EstimatorRuntime(SwingEstimator(P, DT_NS * 1e-9, measurement_noise=NOISE), cfg)


class Run:
    """The plant and a runtime fed period by period (command, rope force, joint state), all on time."""

    def __init__(self, y0=(10.0, 5.0, 0.0), seed=0, true_mass=None, true=None, **kw):
        true = true or (P if true_mass is None else P.with_(load_mass=true_mass))
        self.plant = CranePlant(PlantConfig.for_crane(true, dt=DT_NS * 1e-9, seed=seed))
        self.m = self.plant.reset(y0)
        self.rt = runtime(**kw)
        self.t = T0
        self.rt.on_command(self.t, (0.0, 0.0))
        self.rt.on_rope_force(self.t, ForceSample(self.t, self.m.rope_force))
        self.last = self.rt.on_joint_states(self.t, self.sample())

    def sample(self) -> JointSample:
        """The joint state of the plant's last measurement, stamped now."""
        return JointSample(self.t, (self.m.s, self.m.l), (self.m.ds, self.m.dl))

    def step(self, u=(0.0, 0.0), force=True, joint=True, force_value=None, writers=1):
        self.rt.on_command(self.t, u, writers)
        self.m = self.plant.step(u)
        self.t += DT_NS
        if force:
            f = self.m.rope_force if force_value is None else force_value
            self.rt.on_rope_force(self.t, ForceSample(self.t, f))
        if joint:
            self.last = self.rt.on_joint_states(self.t, self.sample())
        return self.last

    @property
    def phi(self):
        return self.plant.true_state[1][2]

    @property
    def ukf_mass(self):
        return self.rt.ukf.p.load_mass


def test_rope_force_the_load_cannot_produce_is_rejected_and_a_persistent_fault_unverifies_the_swing():
    """Issue 10, case 2: -126.5 N and 0 N on /rope_force were fused and threw the swing estimate off by 35-50 deg,
    nothing stopped. A force outside what the load can produce (Eq. 7 within the limits) is rejected and counted;
    none plausible for rope_force_fault_time makes the swing unverified (the controller stops on it)."""
    lo, hi = rope_force_range(P, L, NOISE.rope_force)
    mg = P.load_mass * P.g
    assert 0.3 * mg < lo < 0.7 * mg and 1.3 * mg < hi < 1.8 * mg, (lo, hi)
    run = Run()
    for _ in range(100):
        run.step((0.3, 0.0))
    est = run.step((0.3, 0.0))
    assert est.std[2] < 0.01
    for bad in (-126.5, 0.0, 3 * mg):
        with pytest.raises(MeasurementRejected) as info:
            run.rt.on_rope_force(run.t + DT_NS, ForceSample(run.t + DT_NS, bad))
        assert info.value.kind == "implausible"
        run.rt._last_force_stamp = None   # (the next test sample may reuse the stamp)
    assert run.rt.counts["rope_force_implausible"] == 3
    # a forged stream of -126.5 N for 1 s replaces the load cell: the estimate keeps to the model, then faults
    phi_err, t_fault = [], None
    for k in range(100):
        try:
            est = run.step((0.3 if k < 50 else 0.0, 0.0), force_value=-126.5)
        except MeasurementRejected:
            est = run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s, run.m.l), None))
        phi_err.append(abs(est.y[2] - run.phi))
        if t_fault is None and run.rt.force_fault:
            t_fault = k
    assert max(phi_err) < math.radians(0.5), math.degrees(max(phi_err))   # (was 35-50 deg)
    assert t_fault is not None and 49 <= t_fault <= 52, t_fault            # rope_force_fault_time 0.5 s
    assert est.std[2] == UNKNOWN_SWING_STD and run.rt.counts["rope_force_faults"] == 1
    assert any(level == "error" and "load cell" in text for level, text in run.rt.drain_events())
    est = run.step()                         # plausible forces again: the fault clears
    assert run.rt.force_fault is None and est.std[2] < 0.01


def test_a_rope_force_after_its_joint_state_is_fused_as_a_second_update_of_that_period():
    """Issue 10, case 11: with one relay hop on /rope_force the force always came after the joint state of its
    stamp and every update ran without it. Now it is fused when it comes (sequential update)."""
    joint, late = Run(seed=3), Run(seed=3)
    for k in range(300):
        u = (0.5 * math.sin(2 * math.pi * k / 200), 0.1)
        joint.step(u)
        late.step(u, force=False)
        late.rt.on_rope_force(late.t, ForceSample(late.t, late.m.rope_force))
    c = late.rt.counts
    assert c["late_force_updates"] == 300 and c["updates_without_force"] == 0
    err = abs(late.rt.ukf.y[2] - late.phi)
    diff = abs(late.rt.ukf.y[2] - joint.rt.ukf.y[2])
    print(f"\nlate rope forces: phi error {math.degrees(err):.4f} deg; sequential vs joint update "
          f"{math.degrees(diff):.2e} deg")
    assert err < math.radians(0.1) and diff < math.radians(0.02), (err, diff)


def test_outliers_on_s_and_l_are_gated_and_the_real_sample_of_the_stamp_is_fused():
    """Issue 10, case 9: s + 0.3 m forged at the stamp of the period was fused (estimate 58-72 mm off) and the
    real sample dropped as a duplicate. The forged one fails the innovation gate and publishes nothing; the real
    one is fused and published."""
    run = Run()
    for _ in range(50):
        run.step((0.2, 0.0))
    errs = []
    for k in range(100):
        run.rt.on_command(run.t, (0.2, 0.0))
        run.m = run.plant.step((0.2, 0.0))
        run.t += DT_NS
        run.rt.on_rope_force(run.t, ForceSample(run.t, run.m.rope_force))
        forged = run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s + 0.3, run.m.l), None))   # the forgery
        assert forged is None
        est = run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s, run.m.l), None))   # then the real sample
        assert est is not None and est.t_ns == run.t
        errs.append(abs(est.y[0] - run.plant.true_state[1][0]))
    c = run.rt.counts
    assert c["gated_s"] == 100 and c["withheld_estimates"] == 100 and c["outlier_reinits"] == 0
    assert c["late_measurements"] == 0
    assert max(errs) < 2e-3, max(errs)   # (was 58-72 mm)
    with pytest.raises(MeasurementRejected) as info:   # a third sample of the stamp is a duplicate
        run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s, run.m.l), None))
    assert info.value.kind == "stamp_duplicate"
    # a glitch without a real sample of its stamp: the estimate comes at the deadline, predicted for the next period
    run.rt.on_command(run.t, (0.0, 0.0))
    run.m = run.plant.step((0.0, 0.0))
    run.t += DT_NS
    assert run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s + 0.3, run.m.l), None)) is None
    est = run.rt.on_deadline(run.t + DT_NS + 5_000_000)
    assert est is not None and est.predicted and est.t_ns == run.t + DT_NS
    # only outliers for outlier_limit periods: the model lost the crane; re-initialise with the swing unknown
    for _ in range(10):
        run.rt.on_command(run.t, (0.0, 0.0))
        run.m = run.plant.step((0.0, 0.0))
        run.t += DT_NS
        est = run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s + 0.3, run.m.l), None))
    assert c["outlier_reinits"] == 1 and run.rt.initialised == 2 and run.rt.ambiguous
    assert abs(est.y[0] - (run.m.s + 0.3)) < 1e-9


def test_a_late_or_lost_measurement_is_bridged_by_predicted_estimates_up_to_the_limit():
    """Issue 10, case 1: one late or lost sample must not leave the controller without an estimate."""
    run = Run()
    for _ in range(20):
        run.step((0.5, 0.0))
    t_last = run.t
    # the next measurement is late: the deadline publishes the prediction of its period
    run.rt.on_command(run.t, (0.5, 0.0))
    run.m = run.plant.step((0.5, 0.0))
    run.t += DT_NS
    est = run.rt.on_deadline(run.t + DT_NS // 2)
    assert est.predicted and est.t_ns == t_last + DT_NS
    assert abs(est.y[0] - run.plant.true_state[1][0]) < 1e-3
    # then it arrives: fused, not published twice
    run.rt.on_rope_force(run.t, ForceSample(run.t, run.m.rope_force))
    assert run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s, run.m.l), None)) is None
    assert run.rt.counts["late_measurements"] == 1
    # lost for good: at most max_predictions (5) predicted estimates, then none
    out = [run.rt.on_deadline(run.t + k * DT_NS) for k in range(1, 9)]
    assert [e is not None for e in out] == [True] * 5 + [False] * 3
    assert [e.t_ns for e in out[:5]] == [run.t + k * DT_NS for k in range(1, 6)]
    # a measurement again: back on the grid (the periods predicted are not predicted again)
    for _ in range(7):
        run.rt.on_command(run.t, (0.5, 0.0))
        run.m = run.plant.step((0.5, 0.0))
        run.t += DT_NS
    est = run.rt.on_joint_states(run.t, JointSample(run.t, (run.m.s, run.m.l), None))
    assert est is not None and not est.predicted and est.t_ns == run.t
    assert run.rt.counts["predicts"] == 20 + 1 + 5 + 2 and run.rt.counts["predicted_estimates"] == 6


def test_a_second_command_publisher_unverifies_the_swing_until_it_is_resolved_again():
    """Issue 10, case 3: the estimator predicted with a foreign publisher's commands without noticing."""
    run = Run()
    for _ in range(50):
        run.step((0.3, 0.0))
    run.rt.on_command(run.t, (5.0, 3.0), writers=2)
    assert run.rt.foreign and run.rt.counts["foreign_command_events"] == 1
    est = run.step((0.3, 0.0), writers=2)
    assert est.std[2] == UNKNOWN_SWING_STD
    assert any(level == "error" and "2 publishers" in text for level, text in run.rt.drain_events())
    est = run.step((0.3, 0.0), writers=1)
    assert not run.rt.foreign and run.rt.ambiguous and est.std[2] >= 0.01   # unknown until resolved


@pytest.mark.parametrize("phi0", [0.1, -0.1])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_after_a_reinitialisation_the_swing_side_stays_unknown_until_a_trolley_motion_resolves_it(phi0, seed):
    """With the trolley standing, a swing and its mirror image give the same measurements: the filter locks onto
    one at random (measured: the wrong one for half of the seeds) with a small, false uncertainty. The runtime
    publishes the spread of both images until a trolley motion tells them apart."""
    run = Run((10.0, 5.0, phi0), seed=seed, at_rest_first=False)   # like a restarted estimator
    for _ in range(200):
        est = run.step()
    # the published uncertainty covers both images: consumers see an unknown swing
    assert run.rt.ambiguous and est.std[2] > 0.05 and abs(abs(est.y[2]) - abs(run.phi)) < est.std[2], \
        (est.y, est.std, run.phi)
    for k in range(100):   # a probe: u_s = 0.1 sin(2 pi t / 1 s), 3 cm of trolley travel
        est = run.step((0.1 * math.sin(2 * math.pi * k / 100), 0.0))
    for _ in range(100):
        est = run.step()
    assert not run.rt.ambiguous, run.rt._llr
    assert np.sign(est.y[2]) == np.sign(run.phi) and est.std[2] < 0.01, (est.y[2], run.phi, est.std)
    assert abs(est.y[2] - run.phi) < 3 * est.std[2], (est.y[2], run.phi, est.std)


@pytest.mark.parametrize("phi0", [0.0, 0.08])
def test_an_initialisation_at_rest_is_checked_against_the_rope_force(phi0):
    """initial.at_rest is the operator's word, and a restarted estimator repeats it whatever the load does: a swing
    that shows in the rope force (twice the pendulum frequency) makes the swing unknown; a load at rest stays
    known."""
    run = Run((10.0, 4.0, phi0), seed=3)
    assert not run.rt.ambiguous
    for _ in range(1100):            # 11 s: 2.5 swing periods at 4 m
        est = run.step()
    if phi0:
        assert run.rt.ambiguous and est.std[2] > 0.02 and run.rt.counts["rest_checks_failed"] == 1
        assert any("the load swings" in text for _, text in run.rt.drain_events())
    else:
        assert not run.rt.ambiguous and est.std[2] < 0.01 and run.rt.counts["rest_checks_failed"] == 0


def _transfer_with_a_load_of(true_mass, weighing):
    """3 s at rest, 0.5 m/s for 2 s, stop, 5 s: the largest swing-estimate error (deg) during and after the
    motion and the run."""
    run = Run((10.0, 5.0, 0.0), seed=2, true_mass=true_mass, weighing=weighing)
    err = 0.0
    for k in range(1000):
        est = run.step((0.5, 0.0) if 300 <= k < 500 else (0.0, 0.0))
        if k >= 300 and est is not None:
            err = max(err, abs(math.degrees(est.y[2] - run.phi)))
    return err, run


def test_the_load_is_weighed_at_rest_and_the_swing_model_uses_its_mass():
    """Issue 11: the crane must not need the exact mass in its YAML. A 20 kg load under a model of 12.9 kg (a load
    picked up): with the filter of before (no mass state, no weighing) the force model was 69 N (69 load-cell
    sigma) off and the swing estimate ran away in the next motion (measured 33 deg). Now the filter's mass ratio
    follows it (swing error 0.12 deg; 0.11 deg with the right mass in the model), and weighing at rest sets the
    mass before the motion and reports it (0.11 deg; the last window, after the motion, swings: within 1 %)."""
    exact, _ = _transfer_with_a_load_of(P.load_mass, None)
    unweighed, run0 = _transfer_with_a_load_of(20.0, None)
    err, run = _transfer_with_a_load_of(20.0, WeighingSettings(rated_mass=25.0))
    bound = max(0.15, 2.0 * exact)
    assert unweighed < bound and run0.rt.ukf.load_mass == pytest.approx(20.0, rel=0.01), (unweighed, exact)
    assert run.rt.counts["weighings"] == 1 and run.rt.weigher.weighed == pytest.approx(20.0, rel=1e-2)
    assert any("load weighed at rest:" in text for _, text in run.rt.drain_events())
    assert err < bound and run.rt.swing_verified and not run.rt.overload, (err, exact)
    # the model's mass right already: nothing to change
    _, same = _transfer_with_a_load_of(P.load_mass, WeighingSettings(rated_mass=25.0))
    assert same.rt.counts["weighings"] == 0 and same.rt.weigher.weighed == pytest.approx(P.load_mass, rel=1e-2)


def test_an_overload_is_found_at_rest_and_unverifies_the_swing():
    """A load above 1.1 x the rated mass: an overload event, the swing unverified (the controller then refuses to
    track or stops), and it clears when the load is right again."""
    run = Run((10.0, 5.0, 0.0), seed=2, true_mass=20.0, weighing=WeighingSettings(rated_mass=15.0))
    for _ in range(300):
        est = run.step()
    assert run.rt.overload and not run.rt.swing_verified and est.std[2] >= UNKNOWN_SWING_STD
    assert run.rt.counts["overloads"] == 1
    assert any("overload: the load weighs" in text for level, text in run.rt.drain_events() if level == "error")
    assert run.rt.weigher.weighed == pytest.approx(20.0, rel=2e-3)


def test_a_swinging_load_is_not_weighed():
    """A load at rest under the trolley but swinging 15 deg (a ramp stop at speed): its mean rope force is 1.3 %
    below m g and oscillates by 4 %; the weigher takes no mass from it (a restart at rest would lose the swing)."""
    run = Run((10.0, 5.0, math.radians(15.0)), seed=2, weighing=WeighingSettings(rated_mass=25.0, tolerance=0.005))
    for _ in range(300):
        run.step()
    assert run.rt.weigher.weighed is None and run.rt.counts["weighings"] == 0


def test_a_load_is_weighed_while_the_controller_holds_it_with_small_corrections():
    """Found in review: weighing waited for an exact zero command, which a controller tracking a load at rest
    never sends (its feedback corrects by millimetres per second). Commands below the rest speed count as rest."""
    from crane_estimator.weighing import LoadWeigher

    w = LoadWeigher(WeighingSettings(rated_mass=25.0), 9.81, 12.9, 1.0)
    rng = np.random.default_rng(0)
    new = None
    for k in range(400):
        u = (0.002 * math.sin(0.3 * k), -0.001)          # feedback at rest: a few mm/s
        new = w.add(T0 + k * DT_NS, 20.0 * 9.81 + rng.normal(0.0, 1.0), u, (10.0, 5.0)) or new
    assert new == pytest.approx(20.0, rel=2e-3)
    w2 = LoadWeigher(WeighingSettings(rated_mass=25.0), 9.81, 12.9, 1.0)
    assert all(w2.add(T0 + k * DT_NS, 196.2, (0.05, 0.0), (10.0, 5.0)) is None for k in range(400))   # moving


def test_estimates_carry_the_stamps_of_a_driver_whose_timer_phase_moves():
    """A real-time driver learns its timer's phase (crane_sim: the first tick is late, the grid moves to the
    earliest tick) and a real one may drift: its stamps move by a fraction of the stamp tolerance now and then.
    Seen in one process (issue 12): the estimator kept the ideal grid of its first sample, so every estimate was
    stamped 15 us off the measurement it fused (the bringup could not match them), and drift beyond the tolerance
    would have dropped every sample as off the grid. The grid follows the driver: each estimate carries the stamp
    of its measurement, none is dropped."""
    run = Run()
    rt = run.rt
    t = run.t
    shift = 300_000   # 0.3 ms earlier every 10 periods: 1.5 ms after 50, beyond the 1 ms tolerance
    for k in range(1, 60):
        run.rt.on_command(t, (0.0, 0.0))
        run.m = run.plant.step((0.0, 0.0))
        t += DT_NS - (shift if k % 10 == 0 else 0)
        rt.on_rope_force(t, ForceSample(t, run.m.rope_force))
        est = rt.on_joint_states(t, JointSample(t, (run.m.s, run.m.l), (run.m.ds, run.m.dl)))
        assert est is not None and est.t_ns == t, (k, None if est is None else est.t_ns - t)
    assert rt.counts.get("dropped_stamp_off_grid", 0) == 0


def test_after_the_driver_watchdog_the_filter_predicts_a_command_only_once_a_zero_one_rearmed_the_drives():
    """Issue 13 (driver.rearm_on_zero): once the driver's watchdog stopped the drives they hold zero until a zero
    command comes, whatever arrives before it (a link that comes back delivers what was sent blind); the filter's
    model of the held command (the input of its predictions) is the driver's."""
    run = Run(rearm_on_zero=True)
    rt = run.rt
    for _ in range(10):
        run.step((0.5, 0.0))
    for _ in range(20):   # silence: more than command_timeout (100 ms)
        run.m = run.plant.step(rt._held_command(run.t + DT_NS, run.t, False))
        run.t += DT_NS
        rt.on_rope_force(run.t, ForceSample(run.t, run.m.rope_force))
        rt.on_joint_states(run.t, run.sample())
    assert rt.counts["command_timeouts"] == 1
    rt.on_command(run.t, (0.5, 0.0))            # sent before the link broke, delivered now
    assert rt._held_command(run.t + DT_NS, run.t, False) == (0.0, 0.0)
    rt.on_command(run.t, (0.0, 0.0))            # the controller's exact zero re-arms the drives
    rt.on_command(run.t, (0.2, 0.0))
    assert rt._held_command(run.t + DT_NS, run.t, False) == (0.2, 0.0)
    off = runtime(rearm_on_zero=False)          # a driver without the rule obeys the first command
    off.on_command(T0, (0.5, 0.0))
    assert off._held_command(T0 + 30 * DT_NS, T0 + 30 * DT_NS, False) == (0.0, 0.0)   # stale
    off.on_command(T0 + 30 * DT_NS, (0.5, 0.0))
    assert off._held_command(T0 + 31 * DT_NS, T0 + 30 * DT_NS, False) == (0.5, 0.0)


def test_before_the_first_command_the_driver_needs_no_rearm():
    """The driver's watchdog stops only drives that had a command; the first command moves them whatever it is (a
    tracking controller's first one is rarely an exact zero). The filter had taken 'no command yet' for a
    watchdog stop and predicted zero while the drives moved: 10 outliers, a re-initialisation, a stop (seen across
    two hosts)."""
    rt = runtime(rearm_on_zero=True)
    assert rt._held_command(T0 + DT_NS, T0, False) == (0.0, 0.0)    # nothing commanded yet
    rt.on_command(T0, (1e-4, 0.0))
    assert rt._held_command(T0 + DT_NS, T0, False) == (1e-4, 0.0)


def _gap(run, commanded, applied, periods):
    """``periods`` without measurements (a lost link): the filter sees ``commanded`` arrive, the plant gets
    ``applied(k)`` (k: periods since the last measurement)."""
    for k in range(periods):
        run.rt.on_command(run.t, commanded)
        run.m = run.plant.step(applied(k))
        run.t += DT_NS
    run.rt.on_rope_force(run.t, ForceSample(run.t, run.m.rope_force))
    return run.rt.on_joint_states(run.t, run.sample())


@pytest.mark.parametrize("periods", [16, 25, 45])
def test_a_silence_beyond_the_driver_watchdog_is_predicted_as_that_watchdog_braked_the_drives(periods):
    """Issue 13 (seen across two hosts: a 250 ms burst of loss): the filter bridged the silence with the commands
    it saw, which the drives never got (the driver's watchdog braked them after command_timeout), gated 10 samples
    in a row and published nothing for 100 ms, while the controller's blind stop plan reached the driver again and
    sped the drives up. The first sample after a silence beyond command_timeout that contradicts the prediction but
    agrees with the drives braked by the driver's watchdog takes that prediction: published at once, with the
    drives' real speed and the swing kept."""
    run = Run()
    for _ in range(40):
        run.step((0.5, 0.0))
    n = run.rt.initialised
    # 160, 250 or 450 ms of loss both ways: the controller keeps commanding 0.5 m/s, the driver holds it 100 ms,
    # then zero
    est = _gap(run, (0.5, 0.0), lambda k: (0.5, 0.0) if k <= 10 else (0.0, 0.0), periods)
    assert est is not None and not est.predicted and est.t_ns == run.t
    assert abs(est.v[0] - run.m.ds) < 0.01, (est.v[0], run.m.ds)
    assert run.rt.counts["watchdog_gap_bridged"] == 1 and run.rt.initialised == n
    assert abs(est.y[2] - run.phi) < 2e-3 and est.std[2] < 0.01, (est.y[2], run.phi, est.std)


def test_after_a_silence_beyond_the_driver_watchdog_drives_that_did_neither_reinitialise_the_filter_at_once():
    """Neither the commands seen nor the driver's watchdog explain the drives after the silence (another source
    commanded them): the filter re-initialises from the sample at once, with the swing unknown, instead of
    gating samples without an estimate."""
    run = Run()
    for _ in range(40):
        run.step((0.5, 0.0))
    est = _gap(run, (0.5, 0.0), lambda k: (0.5, 0.0) if k <= 10 else (-0.3, 0.0), 45)
    assert est is not None and not est.predicted and est.t_ns == run.t
    assert abs(est.v[0] - run.m.ds) < 0.01, (est.v[0], run.m.ds)
    assert run.rt.counts["reinit_watchdog_gap"] == 1 and run.rt.counts["watchdog_gap_bridged"] == 0
    assert est.std[2] > 0.01   # the swing unknown


def test_a_gap_whose_commands_reached_the_drives_is_bridged_without_losing_the_swing():
    """The same gap while the drives got the commands (a stalled estimator): the prediction holds, the sample
    agrees and the filter keeps its swing (no re-initialisation)."""
    run = Run()
    for _ in range(40):
        run.step((0.5, 0.0))
    n = run.rt.initialised
    est = _gap(run, (0.5, 0.0), lambda k: (0.5, 0.0), 25)
    assert est is not None and run.rt.initialised == n
    assert run.rt.counts["reinit_watchdog_gap"] == run.rt.counts["watchdog_gap_bridged"] == 0
    assert abs(est.y[2] - run.phi) < 2e-3, (est.y[2], run.phi)


def _ramp(run, u_of_k, periods, applied=None):
    """``periods`` of commands ``u_of_k(k)`` seen by the filter; the plant gets ``applied(k)`` (default: the same)."""
    est = None
    for k in range(periods):
        u = u_of_k(k)
        run.rt.on_command(run.t, u)
        run.m = run.plant.step(u if applied is None else applied(k))
        run.t += DT_NS
        run.rt.on_rope_force(run.t, ForceSample(run.t, run.m.rope_force))
        est = run.rt.on_joint_states(run.t, run.sample()) or est
    return est


def test_drives_that_do_not_follow_the_commands_unverify_the_swing_and_say_so():
    """Found across two hosts (DDS discovery under loss): the driver took the controller's commands only 1.1 s
    into the motion; the filter predicted with the commands it saw, the load fell 25 mm behind and nothing said
    why. Measured drive speeds that stay away from the predicted ones (beyond a drive's lag and a quarter of the
    speed) for 0.15 s: the drives do not follow the commands - reported, and the swing (predicted with them) is
    unverified until they follow again, then unknown until resolved."""
    run = Run()
    _ramp(run, lambda k: (min(0.01 * k, 0.5), 0.0), 60, applied=lambda k: (0.0, 0.0))
    rt = run.rt
    assert rt.drives_not_following and "do not follow" in rt.drives_not_following, rt.drives_not_following
    assert rt.counts["drives_not_following"] == 1 and not rt.swing_verified
    assert any("do not follow the commands" in text for _, text in rt.drain_events())
    est = _ramp(run, lambda k: (0.5, 0.0), 40)   # the driver gets them now
    assert rt.drives_not_following is None and rt.swing_verified and rt.ambiguous
    assert est is not None and rt.counts["drives_not_following"] == 1


@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_drives_faster_or_slower_than_the_model_are_not_taken_for_drives_that_do_not_follow(factor):
    """Drives whose time constants are half or twice the model's, at full acceleration and back: they follow."""
    run = Run(true=P.with_(tau_s=factor * P.tau_s, tau_l=factor * P.tau_l))
    _ramp(run, lambda k: (0.8, -0.6) if k < 60 else (-0.8, 0.6), 120)
    assert run.rt.counts["drives_not_following"] == 0 and run.rt.swing_verified


@pytest.mark.parametrize("seed, phi0", [(1, 0.093), (0, -0.093), (4, 0.093)])
def test_a_converging_swing_estimate_is_not_taken_for_a_swing_too_small_to_have_a_side(seed, phi0):
    """Found after a 1 s cut across two hosts (the load swinging 5.3 deg on 4.34 m under a standing trolley, the
    filter re-initialised with the swing unknown): while the filter's amplitude still grew from zero it was below
    twice its uncertainty for a moment, the runtime decided 'no sign to resolve', and the filter locked onto the
    mirror image with a confident 0.4 deg; the damped hold then fed the true swing to 8.5 deg while the estimate
    showed -2 deg, and resync and a new goal ran on it. A swing too small to have a side must stay so for a swing
    period; after a probe the estimate is the true swing."""
    run = Run((14.36, 4.34, phi0), seed=seed, at_rest_first=False)
    for _ in range(600):
        est = run.step()
    assert run.rt.ambiguous and est.std[2] > 0.05, (est.y[2], run.phi, est.std)   # both images still possible
    for k in range(80):   # a probe: out 10 cm and back
        est = run.step((0.3 * math.sin(2 * math.pi * k / 80), 0.0)) or est
    err = 0.0
    for _ in range(300):
        est = run.step() or est
        err = max(err, abs(est.y[2] - run.phi))
    assert not run.rt.ambiguous and math.degrees(err) < 1.0, (math.degrees(err), est.std)
