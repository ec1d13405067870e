"""ROS infrastructure: parameter validation, conversions, diagnostics buffers, QoS compatibility, the runner."""
import math
import signal

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterType
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from crane_estimator.node import SwingEstimatorNode
from crane_sc.core.feedforward import FeedforwardSample
from crane_sc.core.records import ForceSample, ReferenceSample
from crane_sc.bringup.recorder import GraphRecorder
from crane_sc.interfaces import TOPICS
from crane_sc.nodes import conversions as cv
from crane_sc.nodes.diagnostics import RingStats
from crane_sc.nodes.feedback_controller import FeedbackController
from crane_sc.nodes.parameters import ConfigurationError
from crane_sc.nodes.qos import publisher_qos, qos_profile, subscription_qos
from crane_sc.nodes.runner import EXIT_CONFIG
from crane_sc.nodes.sc_feedforward import ScFeedforward
from crane_sc.nodes.trajectory_generator import TrajectoryGenerator
from crane_sim.node import CraneSimNode
from ros_harness import REPO


# ------------------------------------------------------------------------------------------ parameters
def test_run_time_parameter_changes_are_validated_with_reasons(ros):  # noqa: F811
    gen = ros.add(TrajectoryGenerator)
    cases = [
        (Parameter("planning.mean_speed", value=-1.0), "out of range"),        # descriptor range
        (Parameter("rate_hz", value=50.0), "read-only"),                             # read-only
        (Parameter("planning.mode", value="fast"), "must be one of"),                # choices
        (Parameter("planning.tf_min", value=200.0), "tf_min < planning.tf_max"),      # cross-field
        (Parameter("limits.s_max", value=-1.0), "min < max"),                        # Limits check
        (Parameter("limits.ds_max", value=5.0), "beyond the hardware limit"),        # wider than the drive
        (Parameter("limits.s_max", value=25.0), "beyond the hardware limit"),        # past the end stop
        (Parameter("hardware.ds_max", value=5.0), "read-only"),
        (Parameter("planning.tf_max", value=100), "Wrong parameter type"),           # int for a float
    ]
    for param, reason in cases:
        (res,) = gen.set_parameters([param])
        assert not res.successful and reason in res.reason, (param.name, res.reason)
    assert gen.options.mean_speed == 0.3 and gen.options.tf_min == 0.5   # unchanged
    (res,) = gen.set_parameters([Parameter("planning.mean_speed", value=0.5)])
    assert res.successful and gen.options.mean_speed == 0.5
    (res,) = gen.set_parameters([Parameter("limits.ds_max", value=1.5)])   # narrower than the drive: fine
    assert res.successful and gen.limits.ds == (-1.5, 1.5)


def test_remote_caller_receives_the_reason(ros):  # noqa: F811
    ff = ros.add(ScFeedforward)
    client = AsyncParameterClient(ros.helper, "sc_feedforward")
    assert ros.wait_for(lambda: client.services_are_ready(), 10.0)
    fut = client.set_parameters([Parameter("newton_max", value=0), Parameter("crane.tau_s", value=0.05)])
    assert ros.wait_for(fut.done, 10.0)
    r_newton, r_tau = fut.result().results
    assert not r_newton.successful and "out of range" in r_newton.reason
    assert not r_tau.successful and "read-only" in r_tau.reason
    fut = client.set_parameters([Parameter("newton_max", value=10)])
    assert ros.wait_for(fut.done, 10.0) and fut.result().results[0].successful
    assert ff.solver.newton_max == 10
    desc = client.describe_parameters(["crane.tau_s"])
    assert ros.wait_for(desc.done, 10.0)
    d = desc.result().descriptors[0]
    assert d.read_only and d.type == ParameterType.PARAMETER_DOUBLE and "in s" in d.description


def test_bad_configuration_refuses_to_construct(ros):  # noqa: F811
    with pytest.raises(InvalidParameterValueException):
        ros.add(TrajectoryGenerator, rate_hz=5000.0)
    with pytest.raises(InvalidParameterTypeException):
        ros.add(TrajectoryGenerator, rate_hz=100)
    with pytest.raises(ConfigurationError, match="rail range"):
        ros.add(TrajectoryGenerator, **{"initial_load.x": 30.0})
    with pytest.raises(ConfigurationError, match="stamp_tolerance"):
        ros.add(ScFeedforward, stamp_tolerance=0.009)


# ----------------------------------------------------------------------------------------- conversions
def test_reference_round_trip_and_validation():
    samples = np.arange(3 * 5 * 2, dtype=float).reshape(3, 5, 2)
    msg = cv.reference_msg(ReferenceSample(1_234_000_000_007, samples), 10_000_000)
    ref = cv.reference_from_msg(msg, 10_000_000)
    assert ref.t_ns == 1_234_000_000_007 and np.array_equal(ref.points, samples[:, :3, :])
    with pytest.raises(ValueError):   # the record is immutable, its array too
        ref.points[0, 0, 0] = 1.0
    msg.points[1].accelerations = [math.nan, 0.0]
    with pytest.raises(cv.MessageError) as e:
        cv.reference_from_msg(msg, 10_000_000)
    assert e.value.kind == "nonfinite"
    msg = cv.reference_msg(ReferenceSample(0, samples), 10_000_000)
    with pytest.raises(cv.MessageError) as e:
        cv.reference_from_msg(msg, 20_000_000)
    assert e.value.kind == "timing"
    msg.points.pop()
    with pytest.raises(cv.MessageError) as e:
        cv.reference_from_msg(msg, 10_000_000)
    assert e.value.kind == "size"


def test_joint_states_are_matched_by_name_and_other_messages_checked():
    msg = cv.joint_state_msg(5, ["hoist", "gripper", "trolley"], [4.0, 9.0, 15.0], [0.1, 0.0, -0.2])
    t, pos, vel = cv.joint_state_from_msg(msg, ("trolley", "hoist"))
    assert t == 5 and list(pos) == [15.0, 4.0] and list(vel) == [-0.2, 0.1]
    with pytest.raises(cv.MessageError) as e:
        cv.joint_state_from_msg(cv.joint_state_msg(0, ["trolley"], [1.0], [0.0]), ("trolley", "hoist"))
    assert e.value.kind == "names"
    with pytest.raises(cv.MessageError):
        cv.command_from_msg(Float64MultiArray(data=[0.1]))
    assert list(cv.command_from_msg(cv.command_msg((0.1, -0.2)))) == [0.1, -0.2]
    assert cv.rope_force_from_msg(cv.wrench_msg(3, 126.5)) == ForceSample(3, 126.5)
    with pytest.raises(cv.MessageError):
        cv.rope_force_from_msg(cv.wrench_msg(3, math.inf))
    sample = FeedforwardSample(7, (0.1, 0.2), (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0, 8.0, 9.0), 120.0)
    ff = cv.feedforward_from_msg(cv.feedforward_msg(sample))
    assert ff == sample   # the one record of the interface, through the message and back
    assert cv.time_msg(cv.stamp_ns(cv.time_msg(3_000_000_001))).nanosec == 1


# ----------------------------------------------------------------------------------------- diagnostics
def test_ring_stats_window_wraps_without_growing():
    r = RingStats(size=8)
    for x in range(20):
        r.add(float(x))
    assert list(r.window()) == [12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0, 19.0]
    s = r.summary()
    assert (s["n"], s["min"], s["max"], s["mean"]) == (8, 12.0, 19.0, 15.5)
    assert r.summary() is None and r.total == 20 and r.max_ever == 19.0   # new window after a report
    r.add(-1.0)
    assert r.summary()["n"] == 1


# ------------------------------------------------------------------------------------------------- QoS
def test_qos_choices_connect_as_documented(ros):  # noqa: F811
    # best-effort sensor subscription <- reliable driver publisher: matched (the documented compatibility rule)
    pub = ros.publisher(JointState, "/qos_test/joint_states", publisher_qos("joint_states"))
    rec = ros.recorder(JointState, "/qos_test/joint_states", subscription_qos("joint_states"))
    # reliable command publisher -> reliable depth-10 subscriber, as ros2_control's velocity controller
    cpub = ros.publisher(Float64MultiArray, "/qos_test/commands", publisher_qos("commands"))
    crec = ros.recorder(Float64MultiArray, "/qos_test/commands", subscription_qos("commands"))
    # a best-effort writer is NOT matched by a reliable reader: why every publisher here is reliable
    bpub = ros.publisher(WrenchStamped, "/qos_test/wrench", qos_profile(TOPICS["rope_force"].sub_qos))
    brec = ros.recorder(WrenchStamped, "/qos_test/wrench", publisher_qos("rope_force"))
    assert ros.wait_matched(pub) and ros.wait_matched(cpub) and ros.wait_matched(rec.subscription)
    pub.publish(cv.joint_state_msg(0, ["trolley", "hoist"], [1.0, 4.0], [0.0, 0.0]))
    cpub.publish(cv.command_msg((0.1, 0.0)))
    assert ros.wait_for(lambda: len(rec) == 1 and len(crec) == 1, 5.0)
    assert bpub.get_subscription_count() == 0 and brec.subscription.get_publisher_count() == 0
    for t in TOPICS.values():
        assert t.pub_qos.reliability == "reliable", t.key



def test_nodes_put_no_qos_event_waitables_into_the_wait_set(ros):  # noqa: F811
    """Every crane_sc node derives from CraneNode: none of its publishers or subscriptions (with
    /parameter_events, /clock) adds rclpy's default QoS event handlers to the executor's wait set (about 2.5 %
    of a core for the estimator at 100 Hz); a caller's own event_callbacks still get their handler."""
    for cls in (TrajectoryGenerator, ScFeedforward, FeedbackController, SwingEstimatorNode, CraneSimNode,
                GraphRecorder):
        node = ros.add(cls, **({} if cls is CraneSimNode else {"use_sim_time": True}))
        assert len(list(node.publishers)) >= 1 and len(list(node.subscriptions)) >= 1, cls
        assert list(node.waitables) == [], (cls, node.waitables)
    node = ros.add(ScFeedforward)
    seen = []
    pub = node.create_publisher(JointState, "/qos_test/own_events", publisher_qos("joint_states"),
                                event_callbacks=PublisherEventCallbacks(matched=seen.append))
    assert pub.event_handlers and len(list(node.waitables)) == len(pub.event_handlers)
    rec = ros.recorder(JointState, "/qos_test/own_events", subscription_qos("joint_states"))
    assert ros.wait_matched(rec.subscription) and ros.wait_for(lambda: len(seen) >= 1, 5.0)

# --------------------------------------------------------------------------------------------- runner
def _wait_running(ros, proc, topic_name="/crane/reference"):  # noqa: F811
    rec = ros.recorder(JointTrajectory, topic_name, subscription_qos("reference"))
    assert ros.wait_matched(rec.subscription, 20.0), proc.output
    assert ros.wait_for(lambda: len(rec) > 0, 10.0), proc.output
    return rec


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_runner_loads_params_file_and_stops_cleanly_on_signal(ros, launcher, sig, tmp_path):  # noqa: F811
    # the shipped config with one value changed in the /** section and one in the node's own section
    text = (REPO / "config" / "crane_sc.yaml").read_text()
    assert text.count("rate_hz: 100.0") == 1 and text.count("x: 15.0") == 1
    cfg = tmp_path / "crane_sc.yaml"
    cfg.write_text(text.replace("rate_hz: 100.0", "rate_hz: 50.0").replace("x: 15.0", "x: 12.5"))
    proc = launcher.start("crane_sc.nodes.trajectory_generator", ["--params-file", str(cfg)], deadline_s=60.0)
    rec = _wait_running(ros, proc)
    pts = cv.reference_from_msg(rec.msgs[0], 20_000_000).points   # raises unless dt = 20 ms (/** rate_hz applied)
    assert pts[0, 0, 0] == 12.5 and pts[0, 0, 1] == 4.0       # node section applied, rest of it from the file
    proc.send(sig)
    code = proc.wait(5.0)   # orderly teardown takes < 1 s; the runner's own hard deadline is 5 s
    assert code == 0, (code, proc.output)
    assert "stopping" in proc.output


def test_runner_exits_with_config_error(launcher):  # noqa: F811
    proc = launcher.start("crane_sc.nodes.sc_feedforward", ["-p", "formulation:=gc9"], deadline_s=60.0)
    assert proc.wait(30.0) == EXIT_CONFIG, proc.output
    assert "invalid configuration" in proc.output and "must be one of" in proc.output


def test_the_topic_table_says_who_publishes_and_subscribes_what(ros):  # noqa: F811
    """crane_sc.interfaces.TOPICS (and so the README's topic table) against the nodes themselves: every node
    publishes and subscribes exactly the topics the table lists for it (issue 10, case 15: the table listed
    feedback_controller as a /joint_states subscriber)."""
    from ros_harness import node_classes

    nodes = {name: ros.add(cls) for name, cls in node_classes().items()}
    assert {name: node.get_name() for name, node in nodes.items()} == {n: n for n in nodes}   # registry name = node
    for key, spec in TOPICS.items():
        if key == "clock":   # only in sim time (crane_sim publishes it, the others follow it: the table's note)
            continue
        for name, node in nodes.items():
            pubs = {p.topic_name for p in node.publishers}
            subs = {s.topic_name for s in node.subscriptions}
            assert (spec.name in pubs) == (name in spec.publishers), (key, name, "publishes")
            assert (spec.name in subs) == (name in spec.subscribers), (key, name, "subscribes")


def test_an_lqr_gain_grid_too_fine_to_build_quickly_is_refused(ros):  # noqa: F811
    """Issue 10, case 16: lqr.grid_step = 0.001 was accepted and took 52 s to build (the controller blocked)."""
    import time

    ctl = ros.add(FeedbackController)
    t0 = time.perf_counter()
    (res,) = ctl.set_parameters([Parameter("lqr.grid_step", value=0.001)])
    assert not res.successful and "9002 LQR gains" in res.reason and time.perf_counter() - t0 < 1.0, res.reason
    (res,) = ctl.set_parameters([Parameter("lqr.grid_step", value=0.05)])
    assert res.successful, res.reason


def test_swing_sensor_and_disturbance_messages_convert_and_refuse_garbage():
    """The optional swing joint of /joint_states and /crane/disturbance_estimate (crane_sc.interfaces): read
    when there, None when absent, a clear MessageError for NaN or a non-positive weight."""
    js = cv.joint_state_msg(5, ("trolley", "hoist", "swing"), (1.0, 4.0, 0.02), (0.0, 0.0, 0.1))
    assert cv.joint_position(js, "swing") == 0.02
    assert cv.joint_position(cv.joint_state_msg(5, ("trolley", "hoist"), (1.0, 4.0)), "swing") is None
    with pytest.raises(cv.MessageError, match="not finite"):
        cv.joint_position(cv.joint_state_msg(5, ("trolley", "hoist", "swing"), (1.0, 4.0, math.nan)), "swing")
    t, a_d = cv.disturbance_from_msg(cv.disturbance_msg(7, 3.0, 126.5, 0.4), 9.81)
    assert t == 7 and math.isclose(a_d, 9.81 * 3.0 / 126.5)
    for force, weight in ((math.nan, 126.5), (3.0, 0.0), (3.0, -1.0)):
        with pytest.raises(cv.MessageError):
            cv.disturbance_from_msg(cv.disturbance_msg(7, force, weight, 0.4), 9.81)


def test_drive_estimate_messages_convert_and_refuse_garbage():
    t, tau = cv.drive_from_msg(cv.drive_msg(9, 0.045, 0.03))
    assert t == 9 and tau == (0.045, 0.03)
    for bad in ((math.nan, 0.03), (0.045, 0.0), (-1.0, 0.03)):
        with pytest.raises(cv.MessageError):
            cv.drive_from_msg(cv.drive_msg(9, *bad))


def test_a_rejection_of_an_undeclared_kind_is_counted_and_never_raises(ros):  # noqa: F811
    """Issue 12: a callback that raises stops the crane (crane_sc.nodes.runner), so counting a dropped input must
    not raise: ``reject`` with a kind the node did not declare counts it as ``<prefix>_other``."""
    from crane_sc.nodes.diagnostics import NodeDiagnostics, rejection_counters

    diag = NodeDiagnostics(ros.helper, "/diagnostics_reject_test", rejection_counters("dropped", ("size",)), 10.0)
    diag.reject("dropped", "size", "size")
    diag.reject("dropped", "brand_new_kind", "a kind nobody declared")
    assert diag.counters["dropped"] == 2 and diag.counters["dropped_size"] == 1
    assert diag.counters["dropped_other"] == 1 and "dropped_brand_new_kind" not in diag.counters
