"""The node graph and its objects offline give the same commands (issue 12): trajectory 1, SC+LQR, the UKF, seeded
sensor noise, once through the five nodes in sim time (crane_sim the clock source, lockstep) and once offline through
crane_sc.embedded.EmbeddedController on crane_sim.runtime.PlantRuntime with the same parameters - the command
sequences agree to round-off.

One start-up race is the graph's own: its first state estimate can reach the controller before the first
feedforward (the generator's first tick races the lockstep's first state), and then the controller answers it with a
zero command and starts tracking (autostart) one period later. The offline run starts tracking at the period the
graph did (its first command that is not an exact zero), with ``enable()`` just before it, which runs the same
start as autostart."""
import numpy as np
from std_msgs.msg import Float64MultiArray, String
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from crane_estimator.node import SwingEstimatorNode
from crane_sc.embedded import EmbeddedController
from crane_sc.nodes.conversions import stamp_ns
from crane_sc.nodes.feedback_controller import FeedbackController
from crane_sc.nodes.parameters import seconds_ns, spec_values
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.sc_feedforward import ScFeedforward
from crane_sc.nodes.trajectory_generator import TrajectoryGenerator
from crane_sim.node import CraneSimNode
from crane_sim.params import SPECS as SIM_SPECS
from crane_sim.params import offline_driver

DT_NS = 10_000_000
#: the controller as crane_bringup runs it in sim time: starts by itself, no coasting (the lockstep waits)
CONTROLLER = {"mode": "lqr", "autostart": True, "supervision.coast": False}
SIM = {"sim_time.publish_clock": True, "noise_seed": 3}
PERIODS = 1100   # 11 s: the plan (10 s) starts a few tenths of a second in


def _moving(msg) -> bool:
    return any(abs(x) > 0.0 for p in msg.points for x in (*p.velocities, *p.accelerations))


def _graph(ros):  # noqa: F811
    """Commands (in order), joint-state stamps and the plan's start (ns) of the five nodes in sim time."""
    cmds = ros.recorder(Float64MultiArray, "/velocity_controller/commands", subscription_qos("commands"))
    js = ros.recorder(JointState, "/joint_states", subscription_qos("joint_states"))
    refs = ros.recorder(JointTrajectory, "/crane/reference", subscription_qos("reference"))
    request = ros.publisher(String, "/crane/trajectory_request", publisher_qos("trajectory_request"))
    sim_time = {"use_sim_time": True}
    ros.add(TrajectoryGenerator, **sim_time)
    ros.add(ScFeedforward, **sim_time)
    ros.add(FeedbackController, **sim_time, **CONTROLLER)
    ros.add(SwingEstimatorNode, **sim_time)
    assert ros.wait_matched(request) and ros.wait_matched(cmds.subscription)
    # crane_sim last: its lockstep starts once it sees a /joint_states subscriber and a command publisher; ours
    # must be among the subscribers from its first period on (checked below: the first stamp is sim_time.start)
    sim = ros.add(CraneSimNode, **SIM)
    assert ros.wait_for(lambda: len(js) >= 30, 30.0), "the lockstep did not start"
    request.publish(String(data="paper1"))
    assert ros.wait_for(lambda: len(cmds) >= PERIODS, 120.0), (len(cmds), len(js))
    ros.remove(sim)   # the lockstep stops: nothing more is commanded
    t_js = [stamp_ns(m.header.stamp) for m in js.msgs]
    start = next(stamp_ns(m.header.stamp) for m in refs.msgs if _moving(m)) + DT_NS
    return np.array([m.data for m in cmds.msgs[:PERIODS]]), t_js, start


def _offline(t0_ns: int, plan_start_ns: int, track_from: int) -> np.ndarray:
    ctrl = EmbeddedController({**CONTROLLER, "autostart": False})
    v = spec_values(SIM_SPECS, SIM, "crane_sim")
    driver = offline_driver(v, 10**9, t0_ns=seconds_ns(v["sim_time.start"]))
    assert driver.t_ns == t0_ns
    out = []
    for k in range(PERIODS):
        if k == track_from:
            assert ctrl.enable() == (True, "tracking")
        cmd = ctrl.step(driver.t_ns * 1e-9, driver.measurement)
        out.append(cmd.u)
        if driver.t_ns == plan_start_ns - 2 * DT_NS:   # at rest a plan starts the period after the next
            ctrl.request("paper1")
            assert round(ctrl.plan_start * 1e9) == plan_start_ns
        driver.answer(cmd.u)
    return np.array(out)


def test_the_graph_in_sim_time_commands_what_its_objects_command_offline(ros):  # noqa: F811
    graph, t_js, plan_start = _graph(ros)
    assert t_js[:3] == [t_js[0], t_js[0] + DT_NS, t_js[0] + 2 * DT_NS]
    track_from = int(np.argmax(np.any(graph != 0.0, axis=1)))
    assert track_from <= 2, graph[:5]
    assert plan_start + 10 * 10**9 <= t_js[0] + PERIODS * DT_NS, "the plan must end within the compared periods"
    offline = _offline(t_js[0], plan_start, track_from)
    diff = np.abs(graph - offline).max(axis=1)
    first = int(np.argmax(diff > 1e-12)) if (diff > 1e-12).any() else None
    print(f"\nplan start {plan_start * 1e-9:.2f} s; largest command difference {diff.max():.3g} m/s; first > 1e-12 at "
          f"period {first}; peak command {np.abs(graph).max():.3f} m/s")
    assert diff.max() <= 1e-12, (first, graph[first - 1:first + 2], offline[first - 1:first + 2])
