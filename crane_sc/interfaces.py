"""The ROS 2 interface contract of crane_sc: every topic name, message type, QoS, joint name and unit in one place.

No rclpy import: this module is plain data, read by the nodes (crane_sc.nodes), the tests and the docs.
Topic names are defaults; each node exposes them as ``topics.<key>`` parameters.

Reference stream (/crane/reference, trajectory_msgs/JointTrajectory, trajectory_generator, ``rate_hz`` = 100 Hz)
    joint_names = ["load_x", "load_z"]: horizontal load position x2 and vertical position z2, z pointing down, m.
    header.stamp = t_k. points[j], j = 0, 1, 2, at time_from_start = j dt hold z_d(t_k + j dt): positions z in m,
    velocities z' in m/s, accelerations z'' in m/s^2. The solver steps to t_{k+1} with point 1, so its input
    u_{k+1} is held from t_k on (zero-order hold, Sect. 4 of the paper). Point 0 restarts the solver (jerk and
    snap from finite differences of the three accelerations) and bridges one lost message.

Feedforward stream (/crane/feedforward, trajectory_msgs/JointTrajectory, sc_feedforward)
    joint_names = ["trolley", "hoist", "swing"]; header.stamp = t_k, the time from which to apply it; one point at
    time_from_start = 0 with positions y_d(t_k) = (s, l, phi) in m, m, rad and velocities v_d(t_k) in m/s, m/s,
    rad/s (the desired state the measurement at t_k is compared with, Eq. 39); accelerations (v_d,k+1 - v_d,k)/dt
    (Eq. 49, the desired acceleration over [t_k, t_k+1), for the sliding-mode controller) in m/s^2, m/s^2,
    rad/s^2; effort = [u_s, u_l, F_S]: the feedforward inputs u_d = u_{k+1} in m/s of the two actuated joints
    (Eq. 3, 4) to hold over [t_k, t_k+1), and the desired rope force F_S(t_k+1) in N in the swing slot (the
    effort field is the only per-joint slot left; the names are in FEEDFORWARD_EFFORT).

Goals and requests (trajectory_generator)
    /crane/goal geometry_msgs/PointStamped: load goal x = x2, z = z2 (down) in m, y ignored. Planned from the
    current desired state: a straight line with the timing law (Eq. 51, 52) at rest, a C4 re-plan
    (ReplanTrajectory) while moving. /crane/trajectory_request std_msgs/String, grammar in REQUEST_GRAMMAR.
    The outcome of each goal or request is published on /crane/plan_status (std_msgs/String, STATUS_EVENTS).

QoS rules (see QOS_* below, each with its reason): publishers we own are reliable, because a reliable writer is
compatible with both reliable and best-effort readers, while a best-effort writer gets no connection at all to a
reliable reader (the requested-vs-offered rule). Subscriptions to measurement topics a foreign driver may
publish are best-effort (compatible with every writer); our own internal streams are reliable on both ends.
"""
from __future__ import annotations

from dataclasses import dataclass

from .core.params import JOINT_NAMES, SWING_JOINT
from .registry import NODE_NAMES as _REGISTERED, VIEWER_NAMES

__all__ = [
    "QosIntent", "TopicSpec", "TOPICS", "topic", "NODE_NAMES", "VIEW_FRAME",
    "REFERENCE_JOINTS", "REFERENCE_POINTS", "FEEDFORWARD_JOINTS", "FEEDFORWARD_EFFORT", "ESTIMATE_JOINTS",
    "COMMAND_JOINTS", "MEASURED_JOINTS", "STATUS_EVENTS", "CONTROLLER_STATES", "controller_state_text",
    "controller_state_of", "REQUEST_GRAMMAR",
    "DIAGNOSTIC_HARDWARE_ID",
    "QOS_STREAM", "QOS_SENSOR_PUB", "QOS_SENSOR_SUB", "QOS_COMMAND_PUB", "QOS_COMMAND_SUB", "QOS_REQUEST",
    "QOS_STATUS", "QOS_VIEW", "QOS_LIMITS", "QOS_LIMITS_SUB", "QOS_DIAGNOSTICS", "QOS_CLOCK", "Rejected",
    "rejection_kinds",
]

# ------------------------------------------------------------------------------------------------ joints
#: Joints of the reference stream: load position x2 (horizontal) and z2 (vertical, down), m.
REFERENCE_JOINTS = ("load_x", "load_z")
#: Samples per reference message: z_d(t_k), z_d(t_k + dt), z_d(t_k + 2 dt).
REFERENCE_POINTS = 3
#: Joints of the feedforward stream, desired state estimate and simulator truth, in y = (s, l, phi) order.
FEEDFORWARD_JOINTS = tuple(JOINT_NAMES) + (SWING_JOINT,)
#: Meaning of the feedforward ``effort`` slots, with units.
FEEDFORWARD_EFFORT = ("u_s [m/s]", "u_l [m/s]", "F_S [N]")
#: Joints of /crane/state_estimate and /crane_sim/true_state (s in m, l in m, phi in rad).
ESTIMATE_JOINTS = FEEDFORWARD_JOINTS
#: Joints a real driver measures on /joint_states (trolley s in m, hoist = rope length l in m).
MEASURED_JOINTS = tuple(JOINT_NAMES)
#: Velocity command order on /velocity_controller/commands: [u_s, u_l] in m/s (the controller's `joints`).
COMMAND_JOINTS = tuple(JOINT_NAMES)

#: Node names (the keys of their sections in config/crane_sc.yaml): crane_sc.registry.
NODE_NAMES = _REGISTERED
#: frame of the markers and the planned path (what RViz's fixed frame is set to): x along the rail (= the trolley
#: position s, m), y across it, z *up*, origin at the rail's zero on the rope's suspension height; the crane's own
#: load coordinates (x2, z2 down) are (x, 0, -z) in it
VIEW_FRAME = "crane"
#: hardware_id of every DiagnosticStatus crane_sc publishes.
DIAGNOSTIC_HARDWARE_ID = "crane_sc"

#: /crane/plan_status text is "<event> <plan id>: <details>" with one of these events.
STATUS_EVENTS = {
    "planning": "a goal or request was accepted for planning (min-time search runs off the control loop)",
    "accepted": "the plan is installed; it starts at the stated time",
    "refused": "malformed, out of range or infeasible; the reference keeps its previous plan (or rest)",
    "superseded": "a newer goal arrived before this plan was installed",
    "finished": "the reference reached the plan's goal and the estimated load is there (planning.goal_tolerance)",
    "failed": "the reference reached the plan's goal but the estimated load is not there (or unknown), or the "
              "controller stopped while the plan ran",
    "waiting": "held while the controller does not track (/crane/controller_state): planned once it tracks "
               "(~/enable), refused after planning.hold_time",
}

#: States of the feedback controller on /crane/controller_state ('<state>: <reason>').
CONTROLLER_STATES = {
    "tracking": "the controller follows the feedforward",
    "stopping": "a stop is in progress (swing-aware or the ramp)",
    "stopped": "the command is zero (or the damped hold); nothing moves the crane until ~/enable",
    "armed": "stopped, autostart: tracking starts with the first consistent inputs",
}


def controller_state_text(state: str, reason: str) -> str:
    """The /crane/controller_state text of ``state`` (CONTROLLER_STATES) and its reason."""
    return state if reason == state else f"{state}: {reason}"


def controller_state_of(text: str) -> str:
    """The state word of a /crane/controller_state text."""
    return text.partition(":")[0].strip()

#: Grammar of /crane/trajectory_request (whitespace separated, case-insensitive; the load must be at rest).
REQUEST_GRAMMAR = """\
request    := paper | semicircle
paper      := ("paper1" | "paper2" | "paper3") [TF]
semicircle := "semicircle" R TF [DIR]
  TF  transition time in s (> 0); paper trajectories default to the paper's tf (10, 15, 9 s)
  R   radius in m (> 0); the semicircle starts at the current load position and goes over the top (smaller z)
  DIR +1 (towards larger x, default) or -1
A paper trajectory that does not start at the current load position is preceded by a rest-to-rest line there.
"""


# --------------------------------------------------------------------------------------------------- QoS
@dataclass(frozen=True)
class QosIntent:
    """QoS as plain data (translated to rclpy.qos.QoSProfile in crane_sc.nodes.qos), with the reason."""

    reliability: str   #: "reliable" or "best_effort"
    durability: str    #: "volatile" or "transient_local"
    depth: int         #: keep-last history depth
    why: str


QOS_STREAM = QosIntent("reliable", "volatile", 10, (
    "Both ends are ours and the feedforward integrates the stream, so every sample matters (one loss is bridged, "
    "more force a restart): reliable; depth 10 (100 ms) absorbs a scheduling hiccup of the reader without loss; "
    "volatile so that a late joiner never integrates old samples."))
QOS_SENSOR_PUB = QosIntent("reliable", "volatile", 10, (
    "The ros2_control broadcasters (joint_state_broadcaster, force_torque_sensor_broadcaster) publish with "
    "SystemDefaultsQoS = reliable, volatile, depth 10; the simulator does the same so it is a drop-in for the "
    "driver, and a reliable writer serves reliable and best-effort readers alike."))
QOS_SENSOR_SUB = QosIntent("best_effort", "volatile", 5, (
    "Sensor-data profile: a best-effort reader connects to reliable and best-effort writers (a reliable reader "
    "gets nothing from a best-effort driver); a lost sample is superseded 10 ms later and consumers use the "
    "header stamps, so retransmitting stale measurements would only add latency."))
QOS_COMMAND_PUB = QosIntent("reliable", "volatile", 1, (
    "JointGroupVelocityController subscribes reliable (SystemDefaultsQoS): a best-effort writer would not be "
    "matched at all. Depth 1: only the newest command matters, a retransmission never resends a stale one."))
QOS_COMMAND_SUB = QosIntent("reliable", "volatile", 10, (
    "What the ros2_control velocity controller uses (SystemDefaultsQoS), so the simulator behaves like it."))
QOS_REQUEST = QosIntent("reliable", "volatile", 10, (
    "An operator's goal must not be lost (reliable), and must not be replayed to a generator started later "
    "(volatile: transient_local would re-execute an old goal and move the crane unexpectedly)."))
QOS_STATUS = QosIntent("reliable", "transient_local", 1, (
    "Latched: a tool started later still sees the latest plan status; a volatile reader is compatible too."))
QOS_VIEW = QosIntent("reliable", "transient_local", 1, (
    "For viewers: latched, so RViz, Foxglove or a tool started later gets the latest scene or plan at once; RViz's "
    "and Foxglove's default readers (reliable or best-effort, volatile) are compatible."))
QOS_LIMITS = QosIntent("reliable", "transient_local", 1, (
    "Each node's operating limits, published at start and on a change: latched so that a node started later (or "
    "restarted) still compares with every other's; one sample per writer."))
QOS_LIMITS_SUB = QosIntent("reliable", "transient_local", 10, (
    "A reader gets the latched sample of every writer at once when it joins: room for all of them."))
QOS_DIAGNOSTICS = QosIntent("reliable", "volatile", 10, (
    "As diagnostic_updater / diagnostic_aggregator (reliable, volatile); 1 Hz, so depth is cheap."))
QOS_CLOCK = QosIntent("reliable", "volatile", 1, (
    "rclpy/rclcpp time sources subscribe best-effort depth 1; a reliable writer matches them, and only the "
    "newest time matters."))


# ------------------------------------------------------------------------------------------------ topics
@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract: parameter key, default name, type, QoS of each end, who talks, contents."""

    key: str            #: node parameter ``topics.<key>`` holds the actual name
    name: str           #: default topic name
    msg_type: str       #: ROS interface type, "pkg/msg/Type"
    pub_qos: QosIntent
    sub_qos: QosIntent
    publishers: tuple   #: node names (or "driver" / "operator" for things outside crane_sc)
    subscribers: tuple
    contents: str       #: fields, order and SI units


_TOPIC_LIST = (
    TopicSpec("reference", "/crane/reference", "trajectory_msgs/msg/JointTrajectory", QOS_STREAM, QOS_STREAM,
              ("trajectory_generator",), ("sc_feedforward", "crane_markers"),
              "load_x, load_z (m, z down); 3 points at 0, dt, 2 dt: z, z', z'' (m, m/s, m/s^2); stamp = t_k"),
    TopicSpec("feedforward", "/crane/feedforward", "trajectory_msgs/msg/JointTrajectory", QOS_STREAM, QOS_STREAM,
              ("sc_feedforward",), ("feedback_controller",),
              "trolley, hoist, swing; 1 point at 0: y_d(t_k), v_d(t_k), (v_d,k+1 - v_d,k)/dt (Eq. 49), "
              "effort = [u_s m/s, u_l m/s, F_S N] for [t_k, t_k+1); stamp = t_k"),
    TopicSpec("goal", "/crane/goal", "geometry_msgs/msg/PointStamped", QOS_REQUEST, QOS_REQUEST,
              ("operator",), ("trajectory_generator",), "load goal x = x2, z = z2 (down) in m; y ignored"),
    TopicSpec("trajectory_request", "/crane/trajectory_request", "std_msgs/msg/String", QOS_REQUEST, QOS_REQUEST,
              ("operator",), ("trajectory_generator",), "see REQUEST_GRAMMAR"),
    TopicSpec("plan_status", "/crane/plan_status", "std_msgs/msg/String", QOS_STATUS, QOS_STATUS,
              ("trajectory_generator",), ("operator",), "'<event> <plan id>: <details>', events STATUS_EVENTS"),
    TopicSpec("controller_state", "/crane/controller_state", "std_msgs/msg/String", QOS_STATUS, QOS_STATUS,
              ("feedback_controller",), ("trajectory_generator", "operator"),
              "'<state>: <reason>' (or '<state>' alone), states CONTROLLER_STATES; at start and on every change "
              "(latched)"),
    TopicSpec("joint_states", "/joint_states", "sensor_msgs/msg/JointState", QOS_SENSOR_PUB, QOS_SENSOR_SUB,
              ("driver", "crane_sim"), ("swing_estimator", "crane_markers"),
              "trolley s (m, m/s), hoist = rope length l (m, m/s), optionally swing = rope angle phi of a swing "
              "sensor (rad, rad/s); matched by name, any order"),
    TopicSpec("rope_force", "/rope_force", "geometry_msgs/msg/WrenchStamped", QOS_SENSOR_PUB, QOS_SENSOR_SUB,
              ("driver", "crane_sim"), ("swing_estimator",), "wrench.force.z = rope tension F_S in N (> 0)"),
    TopicSpec("commands", "/velocity_controller/commands", "std_msgs/msg/Float64MultiArray", QOS_COMMAND_PUB,
              QOS_COMMAND_SUB, ("feedback_controller",), ("driver", "crane_sim", "swing_estimator"),
              "data = [u_s, u_l] in m/s (JointGroupVelocityController, joints trolley, hoist)"),
    TopicSpec("true_state", "/crane_sim/true_state", "sensor_msgs/msg/JointState", QOS_SENSOR_PUB, QOS_SENSOR_SUB,
              ("crane_sim",), ("evaluation", "crane_markers"),
              "trolley, hoist, swing: y (m, m, rad), v (m/s, m/s, rad/s)"),
    TopicSpec("state_estimate", "/crane/state_estimate", "sensor_msgs/msg/JointState", QOS_SENSOR_PUB,
              QOS_SENSOR_SUB, ("swing_estimator",), ("feedback_controller", "trajectory_generator", "crane_markers"),
              "trolley, hoist, swing: estimated y (m, m, rad), v (m/s, m/s, rad/s); effort = their standard "
              "deviations (m, m, rad), the swing's including an unresolved side (crane_estimator.runtime)"),
    TopicSpec("disturbance_estimate", "/crane/disturbance_estimate", "geometry_msgs/msg/WrenchStamped",
              QOS_SENSOR_PUB, QOS_SENSOR_SUB, ("swing_estimator",), ("feedback_controller", "operator"),
              "the estimated external force on the load besides the rope, crane frame (x along the rail, z down), "
              "N: force.x = horizontal disturbance F_d (wind), force.z = the load's weight m g of the model in use "
              "(so atan2(x, z) is the lean); torque.x = the std of F_d; stamp = the estimate's (with "
              "swing_estimator disturbance.lean_std > 0 only)"),
    TopicSpec("drive_estimate", "/crane/drive_estimate", "geometry_msgs/msg/Vector3Stamped", QOS_SENSOR_PUB,
              QOS_SENSOR_SUB, ("swing_estimator",), ("feedback_controller", "operator"),
              "the drives' time constants in s for a controller's drive model: vector.x = tau_s (trolley), "
              "vector.y = tau_l (hoist), each the tracked one once identified (std below 10 %), else crane.tau_*; "
              "z = 0; stamp = the estimate's (with swing_estimator process_noise.tau_rate > 0 only)"),
    TopicSpec("load_estimate", "/crane/load_estimate", "geometry_msgs/msg/PointStamped", QOS_SENSOR_PUB,
              QOS_SENSOR_SUB, ("swing_estimator",), ("operator",),
              "estimated load position z_hat = (s + l sin phi, l cos phi) (Eq. 50) as x, z in m; y = 0"),
    TopicSpec("limits", "/crane/limits", "diagnostic_msgs/msg/DiagnosticArray", QOS_LIMITS, QOS_LIMITS_SUB,
              ("trajectory_generator", "feedback_controller", "swing_estimator", "crane_sim"),
              ("trajectory_generator", "feedback_controller"),
              "one DiagnosticStatus per node (crane_sc/<node>), key-values limits.<name> = value in SI units; "
              "plans and tracking are refused while they conflict (crane_sc.nodes.limits_sync)"),
    TopicSpec("planned_path", "/crane/planned_path", "nav_msgs/msg/Path", QOS_VIEW, QOS_VIEW,
              ("trajectory_generator",), ("crane_markers", "operator"),
              "the load path of the plan last accepted, frame VIEW_FRAME (x along the rail, z up = -z2, m), one pose "
              "per 0.1 s of the plan stamped with its planned time; empty poses when the generator resynced"),
    TopicSpec("markers", "/crane/markers", "visualization_msgs/msg/MarkerArray", QOS_VIEW, QOS_VIEW,
              ("crane_markers",), ("operator",),
              "rail with end stops, trolley, rope, estimated and true load, desired load, planned path, limit "
              "violations (red, with a text), frame VIEW_FRAME, m; a few Hz (crane_sc.nodes.crane_markers)"),
    TopicSpec("diagnostics", "/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", QOS_DIAGNOSTICS,
              QOS_DIAGNOSTICS, NODE_NAMES + VIEWER_NAMES, ("operator",), "one DiagnosticStatus per node, 1 Hz"),
    TopicSpec("clock", "/clock", "rosgraph_msgs/msg/Clock", QOS_CLOCK, QOS_CLOCK, ("crane_sim",), NODE_NAMES,
              "simulated time (nodes follow it when use_sim_time is true)"),
)

#: key -> TopicSpec
TOPICS = {t.key: t for t in _TOPIC_LIST}


def topic(key: str) -> TopicSpec:
    """The TopicSpec for ``key`` (KeyError names the known keys)."""
    try:
        return TOPICS[key]
    except KeyError:
        raise KeyError(f"unknown topic key {key!r}; known: {sorted(TOPICS)}") from None


class Rejected(ValueError):
    """An input a node drops, with the reason as the message. ``kind`` names its counter on /diagnostics
    (``<prefix>_<kind>``, crane_sc.nodes.diagnostics.rejection_counters). Each subclass lists every kind it is raised
    with in ``KINDS`` (test_rejections checks every raise in the code against it), so a node's counters are derived
    from the classes it handles (``rejection_kinds``) and cannot miss one; a kind nobody declared is still counted,
    as ``<prefix>_other``, never raised."""

    KINDS: tuple = ()

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def rejection_kinds(*classes) -> tuple:
    """The kinds of the Rejected subclasses ``classes`` (and plain kind strings), in order, each once."""
    out = []
    for c in classes:
        for k in ((c,) if isinstance(c, str) else c.KINDS):
            if k not in out:
                out.append(k)
    return tuple(out)
