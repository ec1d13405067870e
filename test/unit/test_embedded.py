"""crane_sc.embedded: the controller nodes' period as one ROS-free object, closed around the simulated plant here.

The plant is crane_sim's (CranePlant, configured from crane_sim's own parameter table with its sensor noise), the
controller the embedding object with the node defaults; every run is seeded and takes 1-2 s."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from crane_sc.core.model import output
from crane_sc.embedded import ConfigurationError, EmbeddedController, Measurement, PlanRefused
from crane_sc.nodes.parameters import spec_values
from crane_sim.params import SPECS as SIM_SPECS
from crane_sim.params import initial_state, plant_config_from_params
from crane_sim.plant import CranePlant

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))   # (test/unit/ -> the checkout)
DT = 0.01


def _meas(m, **change):
    d = dict(s=m.s, l=m.l, ds=m.ds, dl=m.dl, rope_force=m.rope_force)
    d.update(change)
    return Measurement(**d)


class Loop:
    """The embedding object closed around a CranePlant: one step() per period, the command held over it."""

    def __init__(self, ctrl=None, sim=None, **params):
        self.ctrl = ctrl or EmbeddedController(params)
        v = spec_values(SIM_SPECS, {"sensor_noise": True, **(sim or {})}, "crane_sim")
        self.plant = CranePlant(plant_config_from_params(v))
        self.m = self.plant.reset(*initial_state(v))
        self.k, self.u = 0, None
        self.log = []   # (t, true load (x, z), true phi, command, reference load (x, z))

    def run(self, seconds: float, corrupt=None, skip=()):
        for _ in range(int(round(seconds / DT))):
            t = self.k * DT
            meas = _meas(self.m) if corrupt is None or not corrupt(t) else corrupt(t)
            if self.k not in skip:
                self.u = self.ctrl.step(t, meas)
            _, y, _ = self.plant.true_state
            ref = self.ctrl.planner.sample(int(round(t * 1e9)))[0] if self.ctrl.planner is not None else (0, 0)
            self.log.append((t, *output(y), y[2], *self.u.u, *ref))
            self.m = self.plant.step(self.u.u)
            self.k += 1
        return np.array(self.log)

    def start(self):
        self.run(0.02)
        ok, why = self.ctrl.enable()
        assert ok, why


def test_tracks_paper1_like_the_graph_and_reports_where_the_load_is():
    loop = Loop()
    loop.start()
    assert loop.ctrl.request("paper1").startswith("paper1")
    log = loop.run(13.5)
    err = np.hypot(log[:, 1] - log[:, 6], log[:, 2] - log[:, 7])
    print(f"\nembedded paper1: max {1e3 * err.max():.2f} mm, RMS {1e3 * np.sqrt(np.mean(err ** 2)):.2f} mm, "
          f"residual swing {math.degrees(np.abs(log[-300:, 3]).max()):.4f} deg")
    # Measured 1.51 mm max, 0.91 mm RMS, 0.008 deg (seed 0): the graph's bound (test_graph: 5 mm / 2.5 mm) holds,
    # as it must for the same objects with the same parameters.
    assert err.max() < 5e-3 and np.sqrt(np.mean(err ** 2)) < 2.5e-3
    assert np.abs(log[-300:, 3]).max() < math.radians(0.05)
    (pid, verdict, text), = loop.ctrl.outcomes
    assert verdict == "finished" and "(11.000, 7.000)" in text, text
    assert loop.ctrl.state == "tracking" and not loop.ctrl.rejections
    d = loop.ctrl.diagnostics()
    assert d["controller.tracking_commands"] >= 1340 and d["controller.watchdog_trips"] == 0, d


def test_a_measurement_that_turns_to_garbage_stops_the_crane_swing_aware_on_an_exact_zero():
    loop = Loop()
    loop.start()
    loop.ctrl.request("paper1")
    loop.run(4.0)   # at speed
    log = loop.run(6.0, corrupt=lambda t: _meas(loop.m, s=math.nan))
    kinds = {k for _, what, k, _ in loop.ctrl.rejections}
    assert kinds == {"nonfinite"}, loop.ctrl.rejections
    assert loop.ctrl.state == "stopped" and "watchdog: state estimate older than 0.1 s" in loop.ctrl.reason
    assert "swing-aware stop" in loop.ctrl.reason, loop.ctrl.reason
    assert log[-1, 4:6].tolist() == [0.0, 0.0]   # exact zero: a velocity controller holds its last command
    # the stop plan ran open loop (no estimate): the load ends nearly at rest (measured 0.03 deg; a plain ramp from
    # this speed leaves degrees)
    print(f"\nafter the stop: swing {math.degrees(np.abs(log[-200:, 3]).max()):.3f} deg")
    assert np.abs(log[-200:, 3]).max() < math.radians(0.5), math.degrees(np.abs(log[-200:, 3]).max())
    assert not loop.ctrl.enable()[0]   # no estimate: tracking cannot start again


def test_one_bad_sample_and_missed_periods_do_not_stop_a_moving_crane():
    loop = Loop()
    loop.start()
    loop.ctrl.request("paper1")
    loop.run(3.0)
    log = loop.run(8.0, corrupt=lambda t: _meas(loop.m, dl=math.inf) if abs(t - 4.0) < 1e-6 else None,
                   skip={600, 601, 602})   # three periods the caller did not run: the drives held the command
    assert loop.ctrl.state == "tracking", loop.ctrl.reason
    d = loop.ctrl.diagnostics()
    assert d["rejected_measurement_nonfinite"] == 1 and d["generator.caught_up_ticks"] == 3, d
    # the filter predicted through the rejected period and the three skipped ones (one and three bridged)
    assert d["estimator.bridged_predicts"] == 4 and d["controller.watchdog_trips"] == 0, d
    err = np.hypot(log[:, 1] - log[:, 6], log[:, 2] - log[:, 7])
    assert err.max() < 10e-3, err.max()
    assert loop.ctrl.outcomes[-1][1] == "finished"


def test_stop_resync_and_go_again():
    loop = Loop()
    loop.start()
    loop.ctrl.goal(12.0, 5.0)   # 5.1 s
    loop.run(1.0)
    loop.ctrl.stop()
    assert loop.ctrl.state == "stopping"
    log = loop.run(4.0)
    assert loop.ctrl.state == "stopped" and log[-1, 4:6].tolist() == [0.0, 0.0]
    ok, why = loop.ctrl.enable()
    # the reference went on to the goal, the load stopped 2.1 m before it
    assert not ok and "trolley position is +2.1" in why, why
    ok, why = loop.ctrl.resync()
    assert ok, why
    loop.run(0.05)
    assert loop.ctrl.enable() == (True, "tracking")
    x, z = loop.ctrl.planner.sample(loop.ctrl.t_ns)[0]           # where the reference holds the load
    assert loop.ctrl.goal(x, z).startswith("already at rest")   # a zero-length move is no error
    loop.ctrl.goal(x, z + 1.0)                                    # a pure hoist
    loop.run(5.0)
    assert loop.ctrl.outcomes[-1][1] == "finished", loop.ctrl.outcomes


def test_plans_are_refused_with_the_reason():
    ctrl = EmbeddedController()
    with pytest.raises(PlanRefused, match="no step yet"):
        ctrl.goal(11.0, 7.0)
    loop = Loop(ctrl)
    loop.run(0.02)
    with pytest.raises(PlanRefused, match="not tracking"):
        ctrl.goal(11.0, 7.0)
    loop.start()
    with pytest.raises(PlanRefused, match="outside"):
        ctrl.goal(11.0, 70.0)
    with pytest.raises(PlanRefused, match="unknown request"):
        ctrl.request("paper9")
    with pytest.raises(TypeError, match="Measurement"):
        ctrl.step(0.05, (15.0, 4.0, 0.0, 0.0, 126.0))


def test_parameters_are_the_nodes_own(tmp_path):
    # the industrial crane's params file configures it unchanged: the model mass, the limits, the LQR intent
    ctrl = EmbeddedController(params_file=os.path.join(ROOT, "config", "industrial_crane.yaml"),
                              params={"mode": "smc"})
    assert ctrl.crane.load_mass == 5000.0 and ctrl.supervisor.law.mode == "smc"
    assert ctrl.values["swing_estimator"]["crane.load_mass"] == 5000.0 and ctrl.limits.l[1] == 20.0
    ctrl = EmbeddedController({"crane.load_mass": 20, "feedback_controller": {"input_timeout": 0.2}})
    assert ctrl.estimator.ukf.p.load_mass == 20.0 and ctrl.supervisor.timeout_ns == 200_000_000
    for name in ("crane_sc.yaml", "real_crane.yaml"):   # every shipped params file is accepted as it is
        EmbeddedController(params_file=os.path.join(ROOT, "config", name))
    bad = tmp_path / "typo.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    crane:\n      load_mas: 20.0\n"
                   "feedback_controller:\n  ros__parameters:\n    input_timout: 0.2\n")
    with pytest.raises(ConfigurationError, match="crane.load_mas, feedback_controller.input_timout"):
        EmbeddedController(params_file=str(bad))
    for params, match in (({"crane.load_mas": 20.0}, "no node declares"),
                          ({"mode": "pid"}, "must be one of"),
                          ({"limits.l_max": 500.0}, "outside"),
                          ({"feedback_controller": {"crane.load_mass": 30.0}}, "differs between"),
                          ({"limits.l_min": 13.0}, "min < max")):
        with pytest.raises(ConfigurationError, match=match):
            EmbeddedController(params)


def test_params_modules_and_the_embedding_need_no_ros():
    code = ("import sys\n"
            "from crane_sc.registry import NODES\n"
            "for n in NODES: n.specs()\n"
            "from crane_sc.embedded import EmbeddedController, Measurement\n"
            "c = EmbeddedController()\n"
            "c.step(0.0, Measurement(15.0, 4.0, 0.0, 0.0, 126.5))\n"
            "ros = sorted(m for m in sys.modules if m.split('.')[0].startswith(('rclpy', 'rcl_', 'rosidl', 'rmw',"
            " 'builtin_interfaces', 'std_msgs', 'sensor_msgs', 'geometry_msgs')))\n"
            "print(ros)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
