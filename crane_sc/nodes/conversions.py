"""Message <-> record conversions of the crane_sc interface contract (crane_sc.interfaces), validated.

The records are crane_sc.core.records (ReferenceSample, FeedforwardSample, JointSample, ForceSample, Estimate):
what a node's runtime takes and returns, so a node adapter converts and hands on, nothing else.

Every ``*_from_msg`` function checks joint names, sizes and finiteness and raises MessageError (a ValueError)
whose ``kind`` names the counter to increment: 'names', 'size', 'nonfinite' or 'timing'. Times are integer
nanoseconds on the node clock (exact arithmetic for stamps and dt grids); physical values are SI.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped
from nav_msgs.msg import Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from ..core.records import Estimate, FeedforwardSample, ForceSample, JointSample, ReferenceSample
from .parameters import seconds_ns  # noqa: F401 - re-exported: the nodes convert durations here
from ..interfaces import Rejected
from ..interfaces import (COMMAND_JOINTS, ESTIMATE_JOINTS, FEEDFORWARD_JOINTS, REFERENCE_JOINTS, REFERENCE_POINTS,
                          VIEW_FRAME)

__all__ = [
    "MessageError", "seconds_ns", "publication_sequence", "stamp_ns", "time_msg", "duration_ns", "duration_msg",
    "reference_msg", "reference_from_msg", "feedforward_msg", "feedforward_from_msg",
    "joint_state_msg", "joint_state_from_msg", "joint_sample", "joint_position",
    "disturbance_msg", "disturbance_from_msg",
    "drive_msg", "drive_from_msg",
    "command_msg", "command_from_msg", "point_msg", "point_from_msg",
    "wrench_msg", "rope_force_from_msg", "estimate_msg", "estimate_from_msg", "clock_msg",
    "path_msg", "path_from_msg", "reference_position",
]


class MessageError(Rejected):
    """An invalid message (joint names, sizes, values that are not finite, timing fields)."""

    KINDS = ("names", "size", "nonfinite", "timing")


def _finite(values, what: str) -> tuple:
    """``values`` as a tuple of floats; MessageError 'nonfinite' if one is NaN or inf. (Value by value: a field
    holds two or three numbers, for which numpy's array and reduction cost about ten times more - profiled: 6 % of
    the one-process graph's CPU went to this check.)"""
    out = tuple(map(float, values))
    if not all(map(math.isfinite, out)):
        raise MessageError("nonfinite", f"{what} contains NaN or inf: {list(out)}")
    return out


def _sized(values, n: int, what: str):
    if len(values) != n:
        raise MessageError("size", f"{what} must have {n} values, got {len(values)}")
    return values


# ------------------------------------------------------------------------------------------------ time
def publication_sequence(info) -> int | None:
    """The DDS publication sequence number of a message's ``info`` (rclpy's message info dict), or None where the RMW
    has none (it reports rmw_message_info_t's "unsupported", UINT64_MAX)."""
    seq = info.get("publication_sequence_number")
    return None if seq is None or seq >= 2 ** 63 else int(seq)


def stamp_ns(t: Time) -> int:
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def time_msg(ns: int) -> Time:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nsec)


def duration_ns(d: Duration) -> int:
    return int(d.sec) * 1_000_000_000 + int(d.nanosec)


def duration_msg(ns: int) -> Duration:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return Duration(sec=sec, nanosec=nsec)


# ------------------------------------------------------------------------------------------- reference
def reference_msg(ref: ReferenceSample, dt_ns: int) -> JointTrajectory:
    """/crane/reference message of ``ref``: its points 0..2, rows z, z', z'' (m, m/s, m/s^2) at j dt."""
    msg = JointTrajectory()
    msg.header.stamp = time_msg(ref.t_ns)
    msg.joint_names = list(REFERENCE_JOINTS)
    pts = ref.points[:REFERENCE_POINTS, :3].tolist()
    for j, (z, dz, ddz) in enumerate(pts):
        msg.points.append(JointTrajectoryPoint(positions=z, velocities=dz, accelerations=ddz,
                                               time_from_start=duration_msg(j * dt_ns)))
    return msg


def reference_from_msg(msg: JointTrajectory, dt_ns: int, tol_ns: int = 0) -> ReferenceSample:
    """The ReferenceSample of a /crane/reference message: points (3, 3, 2) [point, z/z'/z'', x/z].

    time_from_start of point j must be j dt within ``tol_ns`` (else kind 'timing': the generator runs at another
    rate than this node's dt).
    """
    if list(msg.joint_names) != list(REFERENCE_JOINTS):
        raise MessageError("names", f"reference joint_names must be {list(REFERENCE_JOINTS)}, "
                                    f"got {list(msg.joint_names)}")
    _sized(msg.points, REFERENCE_POINTS, "reference points")
    rows = []
    for j, pt in enumerate(msg.points):
        rows.append([_finite(_sized(field, 2, f"reference point {j} field {row}"), f"reference point {j}")
                     for row, field in enumerate((pt.positions, pt.velocities, pt.accelerations))])
        off = duration_ns(pt.time_from_start) - j * dt_ns
        if abs(off) > tol_ns:
            raise MessageError("timing", f"reference point {j} at {duration_ns(pt.time_from_start) * 1e-9:.6f} s, "
                                         f"expected {j * dt_ns * 1e-9:.6f} s (dt mismatch)")
    return ReferenceSample(stamp_ns(msg.header.stamp), np.array(rows))


def reference_position(msg: JointTrajectory) -> tuple:
    """z_d(t_k) = (x2, z2 down) in m of a /crane/reference message (its first point), checked for size and NaN."""
    if not msg.points:
        raise MessageError("size", "reference without points")
    return _finite(_sized(msg.points[0].positions, 2, "reference point 0 positions"), "reference point 0")


# ------------------------------------------------------------------------------------------------ path
def path_msg(stamp_ns_: int, times_ns, loads) -> Path:
    """/crane/planned_path: the load positions ``loads`` (x2, z2 down) at the node times ``times_ns``, as poses
    (x, 0, -z2) in VIEW_FRAME (z up)."""
    msg = Path()
    msg.header.stamp, msg.header.frame_id = time_msg(stamp_ns_), VIEW_FRAME
    for t, (x, z) in zip(times_ns, loads):
        p = PoseStamped()
        p.header.stamp, p.header.frame_id = time_msg(int(t)), VIEW_FRAME
        p.pose.position.x, p.pose.position.z, p.pose.orientation.w = float(x), -float(z), 1.0
        msg.poses.append(p)
    return msg


def path_from_msg(msg: Path) -> tuple:
    """((x, z up), ...) of a /crane/planned_path message in VIEW_FRAME."""
    if msg.header.frame_id != VIEW_FRAME:
        raise MessageError("names", f"planned path in frame {msg.header.frame_id!r}, expected {VIEW_FRAME!r}")
    return tuple(_finite((p.pose.position.x, p.pose.position.z), "planned path pose") for p in msg.poses)


# ----------------------------------------------------------------------------------------- feedforward
def feedforward_msg(ff: FeedforwardSample) -> JointTrajectory:
    """/crane/feedforward message of sample ``ff`` (crane_sc.core.feedforward.FeedforwardSample): one point at
    time_from_start 0 (the state at the stamp t_k), accelerations (v_d,k+1 - v_d,k)/dt, effort = [u_s, u_l, F_S]
    (m/s, m/s, N) with u held over [t_k, t_k+1)."""
    msg = JointTrajectory()
    msg.header.stamp = time_msg(ff.t_ns)
    msg.joint_names = list(FEEDFORWARD_JOINTS)
    u = ff.u
    msg.points.append(JointTrajectoryPoint(
        positions=[float(c) for c in ff.y], velocities=[float(c) for c in ff.v],
        accelerations=[float(c) for c in ff.dv], effort=[float(u[0]), float(u[1]), float(ff.rope_force)],
        time_from_start=duration_msg(0)))
    return msg


def feedforward_from_msg(msg: JointTrajectory) -> FeedforwardSample:
    """The FeedforwardSample of a /crane/feedforward message (its solver iterations and residual are not sent)."""
    if list(msg.joint_names) != list(FEEDFORWARD_JOINTS):
        raise MessageError("names", f"feedforward joint_names must be {list(FEEDFORWARD_JOINTS)}, "
                                    f"got {list(msg.joint_names)}")
    _sized(msg.points, 1, "feedforward points")
    pt = msg.points[0]
    arrs = [_finite(_sized(f, 3, "feedforward field"), "feedforward")
            for f in (pt.positions, pt.velocities, pt.accelerations, pt.effort)]
    if duration_ns(pt.time_from_start) != 0:
        raise MessageError("timing", "feedforward time_from_start must be 0 (the desired state at the stamp)")
    y, v, dv, eff = arrs
    return FeedforwardSample(stamp_ns(msg.header.stamp), eff[:2], y, v, dv, eff[2])


# ------------------------------------------------------------------------------------- driver topics
def joint_state_msg(t_ns: int, names, position, velocity=None, effort=None) -> JointState:
    msg = JointState()
    msg.header.stamp = time_msg(t_ns)
    msg.name = list(names)
    msg.position = [float(c) for c in position]
    msg.velocity = [] if velocity is None else [float(c) for c in velocity]
    msg.effort = [] if effort is None else [float(c) for c in effort]
    return msg


def joint_state_from_msg(msg: JointState, names, need_velocity: bool = True):
    """(t_ns, position, velocity or None) in the order ``names``; the message may list joints in any order and
    carry extra joints (as joint_state_broadcaster does)."""
    index = {n: i for i, n in enumerate(msg.name)}
    missing = [n for n in names if n not in index]
    if missing:
        raise MessageError("names", f"joint_states lacks joints {missing} (has {list(msg.name)})")
    _sized(msg.position, len(msg.name), "joint_states position")
    pos = _finite([msg.position[index[n]] for n in names], "joint_states position")
    vel = None
    if need_velocity or len(msg.velocity):
        _sized(msg.velocity, len(msg.name), "joint_states velocity")
        vel = _finite([msg.velocity[index[n]] for n in names], "joint_states velocity")
    return stamp_ns(msg.header.stamp), pos, vel


def joint_sample(msg: JointState, names, need_velocity: bool, read_swing=None) -> JointSample:
    """The JointSample of a /joint_states message: the joints ``names`` (s, l); its swing from
    ``read_swing(msg)``, called once the joints are valid (the caller's reading of the swing sensor, which counts
    what it finds), None: no swing sensor."""
    t_ns, pos, vel = joint_state_from_msg(msg, names, need_velocity)
    return JointSample(t_ns, pos, vel, None if read_swing is None else read_swing(msg))


def joint_position(msg: JointState, name: str) -> float | None:
    """The position of the optional joint ``name`` (e.g. the swing sensor's), None if the message has none; a
    non-finite or missing value raises MessageError (the caller drops that channel, not the sample)."""
    try:
        i = list(msg.name).index(name)
    except ValueError:
        return None
    if i >= len(msg.position) or not math.isfinite(msg.position[i]):
        raise MessageError("nonfinite", f"joint_states {name} position is missing or not finite")
    return float(msg.position[i])


def command_msg(u) -> Float64MultiArray:
    """/velocity_controller/commands: data = [u_s, u_l] in m/s (COMMAND_JOINTS order)."""
    return Float64MultiArray(data=[float(u[0]), float(u[1])])


def command_from_msg(msg: Float64MultiArray) -> tuple:
    return _finite(_sized(msg.data, len(COMMAND_JOINTS), "velocity command"), "velocity command")


def point_msg(t_ns: int, x: float, z: float, frame_id: str = "") -> PointStamped:
    msg = PointStamped()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = float(x), 0.0, float(z)
    return msg


def point_from_msg(msg: PointStamped):
    """(t_ns, (x, z)) in m; y is ignored (planar crane)."""
    x, z = float(msg.point.x), float(msg.point.z)
    if not (math.isfinite(x) and math.isfinite(z)):
        raise MessageError("nonfinite", f"point contains NaN or inf: x = {x}, z = {z}")
    return stamp_ns(msg.header.stamp), (x, z)


def wrench_msg(t_ns: int, rope_force: float, frame_id: str = "") -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = time_msg(t_ns)
    msg.header.frame_id = frame_id
    msg.wrench.force.z = float(rope_force)
    return msg


def rope_force_from_msg(msg: WrenchStamped) -> ForceSample:
    """The ForceSample of a load-cell message: F_S in N from wrench.force.z."""
    f = float(msg.wrench.force.z)
    if not math.isfinite(f):
        raise MessageError("nonfinite", f"rope force is {f}")
    return ForceSample(stamp_ns(msg.header.stamp), f)


def disturbance_msg(t_ns: int, force: float, weight: float, std: float) -> WrenchStamped:
    """/crane/disturbance_estimate (crane_sc.interfaces): force.x = F_d, force.z = m g, torque.x = std of F_d (N)."""
    msg = WrenchStamped()
    msg.header.stamp = time_msg(t_ns)
    msg.wrench.force.x, msg.wrench.force.z, msg.wrench.torque.x = float(force), float(weight), float(std)
    return msg


def disturbance_from_msg(msg: WrenchStamped, g: float):
    """(t_ns, a_d = g F_d / (m g) in m/s^2) of a /crane/disturbance_estimate."""
    f, w = float(msg.wrench.force.x), float(msg.wrench.force.z)
    if not (math.isfinite(f) and math.isfinite(w)):
        raise MessageError("nonfinite", f"disturbance estimate force ({f}, {w}) N is not finite")
    if not w > 0.0:
        raise MessageError("size", f"disturbance estimate: the load's weight force.z = {w} N must be positive")
    return stamp_ns(msg.header.stamp), g * f / w


def drive_msg(t_ns: int, tau_s: float, tau_l: float) -> Vector3Stamped:
    """/crane/drive_estimate (crane_sc.interfaces): vector.x = tau_s, vector.y = tau_l in s."""
    msg = Vector3Stamped()
    msg.header.stamp = time_msg(t_ns)
    msg.vector.x, msg.vector.y = float(tau_s), float(tau_l)
    return msg


def drive_from_msg(msg: Vector3Stamped):
    """(t_ns, (tau_s, tau_l) in s) of a /crane/drive_estimate; MessageError unless both are positive and finite."""
    tau = (float(msg.vector.x), float(msg.vector.y))
    if not all(math.isfinite(t) and t > 0.0 for t in tau):
        raise MessageError("nonfinite", f"drive estimate time constants {tau} s must be positive and finite")
    return stamp_ns(msg.header.stamp), tau


# ------------------------------------------------------------------------------- estimate, truth, clock
def estimate_msg(t_ns: int, y, v, std=None) -> JointState:
    """/crane/state_estimate or /crane_sim/true_state: joints ESTIMATE_JOINTS (trolley, hoist, swing), position
    y = (s, l, phi) in m, m, rad, velocity v = y' in m/s, m/s, rad/s; effort = the estimate's standard deviations
    of y (m, m, rad) when ``std`` is given (the estimator), else empty (the simulator's truth)."""
    return joint_state_msg(t_ns, ESTIMATE_JOINTS, y, v, std)


def _estimate_std(msg: JointState):
    """The standard deviations (s, l, phi) in the effort field (ESTIMATE_JOINTS order), or None if the publisher
    gives none (the simulator's truth, an estimator that does not report its uncertainty)."""
    if not len(msg.effort):
        return None
    _sized(msg.effort, len(msg.name), "state estimate effort (standard deviations)")
    index = {n: i for i, n in enumerate(msg.name)}
    std = _finite([msg.effort[index[n]] for n in ESTIMATE_JOINTS], "state estimate standard deviations")
    if not min(std) >= 0.0:
        raise MessageError("nonfinite", f"standard deviations must be >= 0, got {list(std)}")
    return std


def estimate_from_msg(msg: JointState) -> Estimate:
    """The Estimate of a /crane/state_estimate or /crane_sim/true_state message (joints matched by name; std None
    where the message has none)."""
    t_ns, y, v = joint_state_from_msg(msg, ESTIMATE_JOINTS, need_velocity=True)
    return Estimate(t_ns, y, v, _estimate_std(msg))


def clock_msg(t_ns: int) -> Clock:
    """/clock message (rosgraph_msgs/Clock) holding the simulated time ``t_ns``."""
    return Clock(clock=time_msg(t_ns))
