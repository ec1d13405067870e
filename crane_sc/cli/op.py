"""``crane-sc op``: operate a running crane_sc graph from a shell, without the ros2 CLI.

    crane-sc op status                 one line per node (level, state, faults) and the load, swing, plan
    crane-sc op watch [--count N]      the same, refreshed every --period s (Ctrl-C ends it)
    crane-sc op goal X Z [--wait]      a load goal (m, z down) on /crane/goal; prints its plan statuses
    crane-sc op run REQUEST [--wait]   a trajectory request ("paper1", "semicircle ...") on /crane/trajectory_request
    crane-sc op enable | stop | damp   feedback_controller's ~/enable (true), ~/stop, ~/damp
    crane-sc op resync                 trajectory_generator's ~/resync
    crane-sc op lifecycle [TRANSITION] feedback_controller's lifecycle state, or a transition (activate, ...)
    crane-sc op set NODE PARAM VALUE   a run-time parameter, checked against the node's table first

It talks to the graph over its topics and services (names from crane_sc.interfaces), in the environment it is
started in (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE as for the nodes). Every step has ``--timeout``; no graph
within it is an error naming what was not found. Exit code 0: done (accepted, finished, succeeded, every node
seen without an error); 1: refused, failed or a node missing or in error; 2: usage, or no graph found; 130:
Ctrl-C.
"""
from __future__ import annotations

import math
import os
import sys
import time

import yaml

from ..interfaces import topic
from ..registry import NODE_NAMES, entry
from .common import CLIError

_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
_SERVICES = {"enable": ("feedback_controller", "enable"), "stop": ("feedback_controller", "stop"),
             "damp": ("feedback_controller", "damp"), "resync": ("trajectory_generator", "resync")}


#: the lifecycle transitions an operator asks for by name (lifecycle_msgs/msg/Transition ids)
_TRANSITIONS = {"configure": 1, "cleanup": 2, "activate": 3, "deactivate": 4, "shutdown": 6}
#: the primary state each of them reaches
_REACHES = {"configure": "inactive", "cleanup": "unconfigured", "activate": "active", "deactivate": "inactive",
            "shutdown": "finalized"}
_MANAGED = "feedback_controller"


def add_parser(sub) -> None:
    p = sub.add_parser("op", help="operate a running graph: status, goals, enable/stop, parameters",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--timeout", type=float, default=5.0, help="s to find the graph and to get each answer")
    ops = p.add_subparsers(dest="op", required=True)
    ops.add_parser("status", help="one line per node, the load and the plan")
    w = ops.add_parser("watch", help="status, refreshed")
    w.add_argument("--period", type=float, default=1.0)
    w.add_argument("--count", type=int, default=0, help="refreshes, 0: until Ctrl-C")
    g = ops.add_parser("goal", help="a load goal X Z in m (z down)")
    g.add_argument("x", type=float)
    g.add_argument("z", type=float)
    r = ops.add_parser("run", help="a trajectory request, e.g. paper1")
    r.add_argument("request", nargs="+")
    for q in (g, r):
        q.add_argument("--wait", action="store_true", help="until the plan finished or failed")
    for name, (node, srv) in _SERVICES.items():
        ops.add_parser(name, help=f"{node} ~/{srv}")
    lc = ops.add_parser("lifecycle", help="feedback_controller's lifecycle state, or a transition of it")
    lc.add_argument("transition", nargs="?", choices=tuple(_TRANSITIONS))
    s = ops.add_parser("set", help="a run-time parameter of a node")
    s.add_argument("node", choices=NODE_NAMES)
    s.add_argument("param")
    s.add_argument("value")
    p.set_defaults(run=run)


def run(args) -> int:
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CLIError(f"--timeout must be positive, got {args.timeout!r}")
    if args.op == "set":
        value = _checked_value(args.node, args.param, args.value)   # before any ROS start-up
    try:
        with _Session(args.timeout) as s:
            if args.op in ("status", "watch"):
                return _status(s, args)
            if args.op in _SERVICES:
                return _service(s, args.op)
            if args.op == "set":
                return _set(s, args.node, args.param, value)
            if args.op == "lifecycle":
                return _lifecycle(s, args.transition)
            return _plan(s, args)
    except KeyboardInterrupt:   # Ctrl-C ends a watch or a wait (the graph is not touched)
        return 130


class _Session:
    """One rclpy node with its executor; ``spin_until`` runs callbacks until a predicate holds or time is up."""

    def __init__(self, timeout: float):
        self.timeout = timeout
        self.clients: dict = {}   # service name -> its client, made once (a new one would race discovery again)

    def __enter__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        rclpy.init()
        self.node = rclpy.create_node(f"crane_sc_op_{os.getpid()}")
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        return self

    def __exit__(self, *exc):
        import rclpy
        self.ex.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown()

    def spin_until(self, pred, timeout: float | None = None) -> bool:
        end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not pred():
            if time.monotonic() > end:
                return False
            self.ex.spin_once(timeout_sec=0.02)
        return True

    def client(self, typ, name: str):
        if name not in self.clients:
            self.clients[name] = self.node.create_client(typ, name)
        return self.clients[name]

    def subscribe(self, key: str, msg_type, store: list):
        from ..nodes.qos import subscription_qos
        return self.node.create_subscription(msg_type, topic(key).name, store.append, subscription_qos(key))


def _no_graph(what: str, timeout: float) -> CLIError:
    env = ", ".join(f"{k}={os.environ.get(k, '(unset)')}" for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"))
    return CLIError(f"no crane_sc graph found: {what} within {timeout:g} s ({env})")


# ------------------------------------------------------------------------------------------ status
def _status(s: _Session, args) -> int:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    diag, state, plan, est = [], [], [], []
    s.subscribe("diagnostics", DiagnosticArray, diag)
    s.subscribe("controller_state", String, state)
    s.subscribe("plan_status", String, plan)
    s.subscribe("state_estimate", JointState, est)
    latest: dict = {}

    def seen() -> bool:
        for arr in diag:
            for st in arr.status:
                latest[st.name.rpartition("/")[2]] = st
        diag.clear()
        return all(n in latest for n in NODE_NAMES)

    frames, code = 0, 1
    while True:
        s.spin_until(seen, args.timeout if frames == 0 else args.period)
        if not latest:
            raise _no_graph("nothing on /diagnostics", args.timeout)
        if args.op == "watch" and sys.stdout.isatty():
            print("\x1b[H\x1b[2J", end="")
        code = _print_status(latest, state, plan, est)
        frames += 1
        if args.op == "status" or (args.count and frames >= args.count):
            return code
        s.spin_until(lambda: False, args.period)


def _print_status(latest: dict, state: list, plan: list, est: list) -> int:
    code = 0
    for name in NODE_NAMES:
        st = latest.get(name)
        if st is None:
            print(f"{name:21s} -      not seen on /diagnostics")
            code = 1
            continue
        level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, "little")
        code = code or int(level >= 2)
        print(f"{name:21s} {_LEVELS.get(level, level):6s} {st.message or '-'}")
    if est:
        from ..core.model import output
        from ..nodes.conversions import estimate_from_msg
        e = estimate_from_msg(est[-1])
        x, z = output(e.y)
        swing = f"{math.degrees(e.y[2]):.2f} deg" + (f" (std {math.degrees(e.std[2]):.2f})" if e.std else "")
        print(f"load (estimate): x {x:.3f} m, z {z:.3f} m, swing {swing}")
    else:
        print(f"load (estimate): nothing on {topic('state_estimate').name} yet")
    ctrl = latest.get(_MANAGED)
    lifecycle = next((kv.value for kv in ctrl.values if kv.key == "lifecycle"), None) if ctrl else None
    print(f"controller: {state[-1].data if state else 'no /crane/controller_state'}"
          + (f" (lifecycle {lifecycle})" if lifecycle else ""))
    print(f"last plan status: {plan[-1].data if plan else '-'}")
    return code


# ------------------------------------------------------------------------------------------ plans
def _plan(s: _Session, args) -> int:
    from geometry_msgs.msg import PointStamped
    from std_msgs.msg import String

    from ..nodes.qos import publisher_qos
    statuses: list = []
    s.subscribe("plan_status", String, statuses)
    key, msg = ("trajectory_request", String(data=" ".join(args.request))) if args.op == "run" else ("goal", None)
    if msg is None:
        msg = PointStamped()
        msg.point.x, msg.point.z = float(args.x), float(args.z)
    pub = s.node.create_publisher(type(msg), topic(key).name, publisher_qos(key))
    if not s.spin_until(lambda: pub.get_subscription_count() > 0):
        raise _no_graph(f"no subscriber of {topic(key).name} (trajectory_generator)", s.timeout)
    # the latched last status comes first, on the match: it is not this plan's (plan ids only grow)
    s.spin_until(lambda: False, 0.3)
    seen = len(statuses)
    before = max((_pid(m.data) for m in statuses), default=-1)
    pub.publish(msg)
    pid, ends = None, ("finished", "failed", "refused", "superseded") if args.wait else \
        ("accepted", "refused", "superseded")
    limit = s.timeout
    while True:
        if not s.spin_until(lambda: len(statuses) > seen, limit):
            print(f"no answer on {topic('plan_status').name} within {limit:g} s", file=sys.stderr)
            return 1
        text = statuses[seen].data
        seen += 1
        event, this = text.partition(" ")[0], _pid(text)
        if pid is None and this > before:
            pid = this
        if this != pid:
            continue
        print(text)
        if event in ends:
            return 0 if event in ("accepted", "finished") else 1
        if event == "accepted":   # --wait: as long as the plan runs, plus the timeout
            limit = 3600.0


def _pid(text: str) -> int:
    """The plan id of a plan status '<event> <id>: <details>' (-1 if there is none)."""
    word = text.partition(" ")[2].partition(":")[0]
    return int(word) if word.isdigit() else -1


# ------------------------------------------------------------------------------------------ services
def _service(s: _Session, name: str) -> int:
    from std_srvs.srv import SetBool, Trigger
    node, srv = _SERVICES[name]
    typ, req = (SetBool, SetBool.Request(data=True)) if name == "enable" else (Trigger, Trigger.Request())
    res = _call(s, typ, f"/{node}/{srv}", req)
    if res is None:
        return 1
    print(f"{name}: {'ok' if res.success else 'refused'}: {res.message}")
    return 0 if res.success else 1


def _call(s: _Session, typ, name: str, request, quiet: bool = False, attempts: int = 1):
    """The answer of service ``name`` (None: no answer in time, said on stderr unless ``quiet``); no such service:
    no graph. ``attempts`` > 1 only for a question (asking twice changes nothing): a new client's first request or
    its answer can be lost while DDS still matches the two sides (seen on a busy machine), the next one gets through."""
    client = s.client(typ, name)
    if not client.wait_for_service(timeout_sec=s.timeout):
        raise _no_graph(f"no service {name}", s.timeout)
    for _ in range(attempts):
        fut = client.call_async(request)
        if s.spin_until(fut.done, s.timeout / attempts):
            return fut.result()
        client.remove_pending_request(fut)
    if not quiet:
        print(f"no answer from {name} within {s.timeout:g} s", file=sys.stderr)
    return None


def _state(s: _Session) -> str | None:
    from lifecycle_msgs.srv import GetState
    res = _call(s, GetState, f"/{_MANAGED}/get_state", GetState.Request(), attempts=3)
    return None if res is None else res.current_state.label


def _transition(s: _Session, transition: str) -> bool:
    """Ask the managed node for ``transition``; True if it took place (said on stdout either way)."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    before = _state(s)
    if before is None:
        return False
    if before == _REACHES[transition]:
        print(f"{transition}: refused (the node is {before} already)")
        return False
    request = ChangeState.Request(transition=Transition(id=_TRANSITIONS[transition]))
    for attempt in (1, 2):
        res = _call(s, ChangeState, f"/{_MANAGED}/change_state", request, quiet=True)
        if res is not None:
            print(f"{transition}: " + ("ok" if res.success else
                                       "refused (the reason is in the node's log and on /crane/controller_state)"))
            return res.success
        # DDS may drop a new client's request or its answer while it still matches the two sides (each call is a
        # new process): the node's state tells which - the transition took place, or nothing happened (ask again)
        after = _state(s)
        if after == _REACHES[transition]:
            print(f"{transition}: ok (its answer was lost; the node's state shows it)")
            return True
        if after != before:
            break
    print(f"{transition}: no answer within {s.timeout:g} s (the node is {after})")
    return False


def _lifecycle(s: _Session, transition: str | None) -> int:
    """Print the managed node's lifecycle state, after ``transition`` if one is given (exit 1: refused)."""
    ok = True if transition is None else _transition(s, transition)
    state = _state(s)
    if state is None:
        return 1
    print(f"{_MANAGED}: {state}")
    return 0 if ok else 1


# ------------------------------------------------------------------------------------------ parameters
def _checked_value(node: str, name: str, text: str):
    """VALUE parsed (YAML, as in a parameters file) and checked as the node checks it (its table:
    crane_sc.registry; crane_sc.nodes.parameters.spec_values), or CLIError."""
    from ..nodes.parameters import ConfigurationError, spec_values
    specs = entry(node).specs()
    spec = next((sp for sp in specs if sp.name == name), None)
    if spec is None:
        raise CLIError(f"{node} has no parameter {name!r} (its parameters: the README's table of {node})")
    if spec.read_only:
        raise CLIError(f"{node} {name} is read-only (set it in the parameters file and restart the node)")
    try:
        value = text if isinstance(spec.default, str) else yaml.safe_load(text)
        return spec_values(specs, {name: value}, node)[name]
    except yaml.YAMLError as exc:
        raise CLIError(f"{name}: cannot read {text!r}: {exc}") from None
    except ConfigurationError as exc:
        raise CLIError(str(exc)) from None


def _set(s: _Session, node: str, name: str, value) -> int:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = s.node.create_client(SetParameters, f"/{node}/set_parameters")
    if not client.wait_for_service(timeout_sec=s.timeout):
        raise _no_graph(f"no node {node} (service /{node}/set_parameters)", s.timeout)
    fut = client.call_async(SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()]))
    if not s.spin_until(fut.done):
        print(f"set: no answer from {node} within {s.timeout:g} s", file=sys.stderr)
        return 1
    result = fut.result().results[0]
    print(f"set {node} {name} = {value!r}: " + ("ok" if result.successful else f"refused: {result.reason}"))
    return 0 if result.successful else 1
