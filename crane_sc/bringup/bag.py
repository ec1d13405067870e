"""rosbag2 recordings of a crane_sc run with the ``rosbags`` library (pure Python; no rosbag2 install needed).

Recording (``BagRecorder``): one raw subscription per topic (``raw=True``: rclpy hands over the CDR bytes DDS
delivered) on the bringup's recorder node. Its callback queues ``(connection, time, bytes)`` and, for the topics
the recorder evaluates, deserialises the bytes for the recorder's callback: one reader per topic serves both (a
second subscription per topic cost the bringup 40 % instead of 32 % of a core at 100 Hz). A writer thread writes
the queue, so file I/O never runs in an executor callback and never in a node process. Storage is MCAP, rosbag2
metadata version 9 (Jazzy), message definitions and RIHS01 type hashes from rosbags' ROS 2 Jazzy typestore (the
same hashes the Jazzy nodes announce on the graph), so ``ros2 bag play``, ``ros2 bag info``, Foxglove and
PlotJuggler open the bag. Each topic's offered QoS is stored (crane_sc.interfaces), so a replay latches
/crane/plan_status like the generator does.

Bag time of a message = its DDS source timestamp (publish time on the system clock; the receive time if the RMW
gives none): the original timing for a replay, and the causal order across publishers that the evaluation needs
(a command belongs to the last estimate published before it). Header stamps keep the node clock (sim time).

Reading: ``read_bag`` (rclpy messages per topic, time-ordered), ``recording_from_bag`` (the recorder's rows, so
that crane_sc.bringup.recorder.evaluate turns a bag into the same run as a live recording), ``run_from_bag``
and ``step_from_bag`` (a drive step response for ``crane-sc identify``).
"""
from __future__ import annotations

import importlib
import inspect
import math
import queue
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..interfaces import COMMAND_JOINTS, TOPICS, QosIntent

__all__ = ["BagError", "BagRecorder", "bag_topics", "is_bag", "bag_info", "read_bag", "recording_from_bag",
           "run_from_bag", "bag_limits", "step_from_bag", "STORE", "STORAGE", "LIMITS_FILE"]

#: the run's limits.* values the bringup writes into a bag directory (a ROS params file; ros2 bag ignores it)
LIMITS_FILE = "crane_sc_limits.yaml"

#: rosbags typestore name and storage plugin name (the ``rosbags`` enums are imported lazily)
STORE, STORAGE = "ros2_jazzy", "mcap"
#: rosbag2 metadata version written (Jazzy's)
BAG_VERSION = 9
#: subscription depth of the bag's raw readers: 2 s at 100 Hz, so a busy writer thread loses nothing
_DEPTH = 200


class BagError(ValueError):
    """A bag that cannot be written or read as asked; the message says why."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores(STORE))


def bag_topics(sim_time: bool) -> tuple:
    """TopicSpecs a bringup run records: every topic of crane_sc.interfaces (/clock only in sim time)."""
    return tuple(t for t in TOPICS.values() if sim_time or t.key != "clock")


def _message_class(msg_type: str):
    pkg, _, name = msg_type.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _rosbags_qos(intent: QosIntent):
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    zero = QosTime(0, 0)   # RMW_DURATION_UNSPECIFIED: the RMW default (no deadline, lifespan, lease)
    return Qos(QosHistory.KEEP_LAST, intent.depth, QosReliability[intent.reliability.upper()],
               QosDurability[intent.durability.upper()], zero, zero, QosLiveliness.AUTOMATIC, zero, False)


class BagRecorder:
    """Record ``topics`` (TopicSpecs) into a new rosbag2 directory ``path``.

    ``subscribe(node, spec, callback, qos)`` makes the one raw reader of a topic: each message is queued for the
    bag, then deserialised and handed to ``callback`` (``(msg)`` or ``(msg, info)``), so a node that needs the
    messages itself (the bringup's recorder) does not subscribe twice. ``attach(node)`` subscribes the topics nobody
    subscribed yet, for the bag only. ``close()`` (after the executor stopped) drains the queue, writes
    metadata.yaml and returns the message count per topic; ``error`` holds the first write error (later messages
    are then dropped).
    """

    def __init__(self, path, topics, node=None):
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists: a bag is a new directory (choose another name)")
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin[STORAGE.upper()])
        self._writer.open()
        store = _typestore()
        self.specs = {t.name: t for t in topics}
        self._conns = {t.name: self._writer.add_connection(t.name, t.msg_type, typestore=store,
                                                           offered_qos_profiles=[_rosbags_qos(t.pub_qos)])
                       for t in topics}
        self.counts, self.error = dict.fromkeys(self.specs, 0), None
        self._queue, self._subs = queue.SimpleQueue(), {}
        self._thread = threading.Thread(target=self._write_loop, name="bag-writer", daemon=True)
        self._thread.start()
        self._closed = False
        if node is not None:
            self.attach(node)

    def subscribe(self, node, spec, callback=None, qos=None):
        """The raw subscription of topic ``spec`` on ``node``: to the bag, then to ``callback``."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.serialization import deserialize_message

        from .recorder import source_ns

        if spec.name not in self._conns or spec.name in self._subs:
            raise BagError(f"{spec.name}: not a topic of this bag, or subscribed already")
        if qos is None:   # reliable like every crane_sc publisher; transient_local only where the writer is
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if spec.pub_qos.durability ==
                             "transient_local" else DurabilityPolicy.VOLATILE)
        conn, cls, put = self._conns[spec.name], _message_class(spec.msg_type), self._queue.put
        with_info = callback is not None and _takes_info(callback)

        def on_raw(data: bytes, info) -> None:
            put((conn, source_ns(info), data))
            if callback is not None:
                msg = deserialize_message(data, cls)
                callback(msg, info) if with_info else callback(msg)
        self._subs[spec.name] = node.create_subscription(cls, spec.name, on_raw, qos, raw=True)
        return self._subs[spec.name]

    def attach(self, node) -> None:
        """Bag-only raw subscriptions on ``node`` for every topic not subscribed yet."""
        for name, spec in self.specs.items():
            if name not in self._subs:
                self.subscribe(node, spec)

    def _write_loop(self) -> None:
        while (item := self._queue.get()) is not None:
            if self.error is not None:
                continue
            try:
                self._writer.write(*item)
                self.counts[item[0].topic] += 1
            except Exception as exc:  # noqa: BLE001 - a full disk must not kill the run; close() reports it
                self.error = exc

    def close(self) -> dict:
        """Finish the bag; topic name -> messages written."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)
            self._thread.join()
            self._writer.close()
        return dict(self.counts)


def _takes_info(callback) -> bool:
    """True if ``callback`` takes (msg, info), as rclpy decides for a subscription callback."""
    try:
        inspect.signature(callback).bind(object())
        return False
    except TypeError:
        return True


# ------------------------------------------------------------------------------------------- reading
def is_bag(path) -> bool:
    """True if ``path`` is a rosbag2 directory (it holds metadata.yaml)."""
    return Path(path).is_dir() and (Path(path) / "metadata.yaml").is_file()


def _reader(path):
    from rosbags.rosbag2 import Reader
    if not is_bag(path):
        raise BagError(f"{path} is not a rosbag2 directory (no metadata.yaml)")
    try:
        return Reader(Path(path))
    except Exception as exc:  # noqa: BLE001 - rosbags raises its own error types for broken bags
        raise BagError(f"cannot read the bag {path}: {exc}") from exc


def bag_info(path) -> dict:
    """topic name -> (message type, message count) of a bag."""
    with _reader(path) as r:
        return {name: (t.msgtype, t.msgcount) for name, t in r.topics.items()}


def read_bag(path, topics) -> dict:
    """topic name -> [(bag time ns, rclpy message), ...] in time order, for the ``topics`` names the bag holds."""
    from rclpy.serialization import deserialize_message

    out: dict = {}
    with _reader(path) as r:
        conns = [c for c in r.connections if c.topic in topics]
        classes = {c.msgtype: _message_class(c.msgtype) for c in conns}
        for c, t, data in r.messages(connections=conns):
            out.setdefault(c.topic, []).append((t, deserialize_message(bytes(data), classes[c.msgtype])))
    for rows in out.values():
        rows.sort(key=lambda r: r[0])
    return out


def recording_from_bag(path) -> SimpleNamespace:
    """The rows crane_sc.bringup.recorder.GraphRecorder keeps, rebuilt from a bag by the recorder's own row builders
    (reference_row, state_row, ...; a bag's time is the recorder's source_ns of the message); the node clock at
    a message is the latest /clock before it in sim time, else its bag time (real time: system clock)."""
    from ..nodes.conversions import stamp_ns
    from .recorder import command_row, feedforward_row, joint_states_row, reference_row, state_row

    name = {k: t.name for k, t in TOPICS.items()}
    msgs = read_bag(path, set(name.values()))
    get = lambda key: msgs.get(name[key], [])  # noqa: E731
    clock_t = np.array([t for t, _ in get("clock")], dtype=np.int64)
    clock_v = [stamp_ns(m.clock) for _, m in get("clock")]
    sys0 = min((rows[0][0] for rows in msgs.values() if rows), default=0)
    stamps = [stamp_ns(m.header.stamp) for key in ("reference", "true_state", "state_estimate")
              for _, m in get(key)[:1]]
    stamp0 = min(stamps, default=0)

    def stamp(t_ns: int) -> int:
        return t_ns - stamp0

    def times(t: int) -> tuple:   # (node clock, source, received) as the recorder's rows; bag time = source_ns
        if len(clock_t):
            i = int(np.searchsorted(clock_t, t, side="right")) - 1
            clock = clock_v[i] if i >= 0 else 0
        else:
            clock = t
        return clock, t - sys0, t - sys0

    def kept(key, build) -> list:   # build(msg, bag time) -> row or None
        return [row for t, m in get(key) if (row := build(m, t)) is not None]

    rec = SimpleNamespace(
        reference=kept("reference", lambda m, t: reference_row(m, stamp)),
        feedforward=kept("feedforward", lambda m, t: feedforward_row(m, stamp)),
        truth=kept("true_state", lambda m, t: state_row(m, stamp, times(t))),
        estimate=kept("state_estimate", lambda m, t: state_row(m, stamp, times(t))),
        joint_states=kept("joint_states", lambda m, t: joint_states_row(m, stamp, times(t))),
        commands=kept("commands", lambda m, t: command_row(m, times(t))),
        plan_status=[(times(t)[0], m.data) for t, m in get("plan_status")],
        diagnostics={}, diag_base={}, truth_is_estimate=False)
    if not rec.truth and rec.estimate:   # a real crane: the estimate is the best account of the load
        rec.truth, rec.truth_is_estimate = list(rec.estimate), True
    return rec


def bag_limits(path, params_file=None):
    """(Limits, source) a bag's run is judged against: ``params_file`` if given, else the LIMITS_FILE the bringup
    wrote into the bag, else the shipped config (a bag of ``ros2 bag record`` on another crane: pass its file)."""
    from ..nodes.parameters import limits
    from .processes import limit_values
    from .processes import params_file as shipped

    src = Path(params_file) if params_file else Path(path) / LIMITS_FILE
    if not src.is_file():
        if params_file:
            raise BagError(f"params file {params_file} not found")
        src = shipped()
    try:
        return limits(limit_values(src, strict=True)), str(src)
    except ValueError as exc:
        raise BagError(f"limits of {src}: {exc}") from None


def run_from_bag(path, params_file=None):
    """(run, metrics, rec) of a recorded run: the bringup's evaluation (crane_sc.bringup.recorder.evaluate) of the
    bag's rows against ``bag_limits``; ``run`` has t, z_d, z, y, v, y_hat, u, u_d like the bringup's CSV;
    ``rec.limits_source`` says where the limits came from. BagError if it cannot."""
    from .recorder import control_period, evaluate

    lim, source = bag_limits(path, params_file)
    rec = recording_from_bag(path)
    rec.limits_source = source
    try:
        run, metrics = evaluate(rec, control_period(rec), lim, math.inf)
    except ValueError as exc:
        raise BagError(f"{path}: {exc} (needs {TOPICS['reference'].name}, {TOPICS['true_state'].name} or "
                       f"{TOPICS['state_estimate'].name}, and {TOPICS['commands'].name})") from None
    return run, metrics, rec


def step_from_bag(path, joint: str = "trolley"):
    """(t, u, v) of one drive from a bag: velocity of ``joint`` from /joint_states, command from
    /velocity_controller/commands, on a uniform grid for crane_sc.analysis.identify.

    Row k (identify's convention): t_k = joint-state stamp in s, v_k = measured velocity, u_k = the command held
    over [t_k, t_k+1) = the latest command published before the joint state of t_k+1 (bag times; 0 before the
    first). Lost or jittered samples are bridged by resampling onto the median period (v linear, u held)."""
    if joint not in COMMAND_JOINTS:
        raise BagError(f"joint must be one of {list(COMMAND_JOINTS)}, got {joint!r}")
    from ..nodes.conversions import MessageError, joint_state_from_msg

    js_name, cmd_name = TOPICS["joint_states"].name, TOPICS["commands"].name
    msgs = read_bag(path, {js_name, cmd_name})
    js = []
    for t, m in msgs.get(js_name, []):
        try:
            stamp, _, vel = joint_state_from_msg(m, (joint,), need_velocity=True)
        except MessageError:
            continue
        js.append((t, stamp, float(vel[0])))
    col = COMMAND_JOINTS.index(joint)
    cmd = [(t, float(m.data[col])) for t, m in msgs.get(cmd_name, []) if len(m.data) == len(COMMAND_JOINTS)]
    if len(js) < 10 or not cmd:
        raise BagError(f"{path}: need /joint_states with {joint} velocities and commands on {cmd_name}; found "
                       f"{len(js)} joint states, {len(cmd)} commands")
    js.sort(key=lambda r: r[1])
    t_pub = np.array([r[0] for r in js], dtype=np.int64)
    stamps = np.array([r[1] - js[0][1] for r in js], dtype=float) * 1e-9
    v = np.array([r[2] for r in js])
    c_t, c_u = np.array([c[0] for c in cmd], dtype=np.int64), np.array([c[1] for c in cmd])
    nxt = np.append(t_pub[1:], np.iinfo(np.int64).max)
    i = np.searchsorted(c_t, nxt, side="left") - 1
    u = np.where(i >= 0, c_u[np.clip(i, 0, None)], 0.0)
    h = float(np.median(np.diff(stamps)))
    if not h > 0.0:
        raise BagError(f"{path}: /joint_states stamps do not advance")
    grid = h * np.arange(int(math.floor(stamps[-1] / h + 1e-6)) + 1)
    held = u[np.clip(np.searchsorted(stamps, grid + 1e-6 * h, side="right") - 1, 0, len(u) - 1)]
    return grid, held, np.interp(grid, stamps, v)
