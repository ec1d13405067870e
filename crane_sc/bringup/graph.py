"""``crane_bringup``: the whole crane_sc graph as five processes, one plan, recorded and evaluated.

Phases: start (the five nodes, crane_sc.bringup.processes; ``--one-process``: all of them in one crane_graph
process, crane_sc.nodes.one_process), readiness (discovery counts of every stream, then data
on the feedforward and estimate streams, then ``/feedback_controller/enable`` until it reports tracking - waits
on events, never fixed sleeps), plan (``--trajectory`` as /crane/trajectory_request or ``--goal`` as /crane/goal;
the generator's /crane/plan_status must say ``accepted``), record until the plan ``finished`` (or ``failed``, and
the controller's stop has ended) plus ``--settle``
(or ``--duration`` after acceptance; node clock, so sim time under ``--sim-time``), stop every process, evaluate
(crane_sc.bringup.recorder) and write CSV + JSON + PNG; ``--bag DIR`` also records every crane topic into a
rosbag2 bag (crane_sc.bringup.bag), with the markers of crane_markers (``--markers``: the viewers run as processes
of their own; one that dies fails the run like a node). A hard wall-clock ``--deadline`` bounds everything;
Ctrl-C / SIGTERM stop the run in order. Exit code 0: the plan ran and no node died; 1: a node died, the plan was
refused or did not finish, the controller stopped on a fault or the run could not be evaluated; 130: interrupted.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

from ..cli.common import point
from ..core.params import Limits
from ..core.trajectory import PAPER_TRAJECTORIES
from ..interfaces import DIAGNOSTIC_HARDWARE_ID, NODE_NAMES, controller_state_of, topic
from ..nodes.one_process import selected_nodes
from ..registry import GRAPH_ENTRY_POINT, GRAPH_EXECUTABLE, VIEWERS
from .processes import NODE_MODULES, GraphProcesses, cpu_seconds, limit_values, params_file, write_limit_values

__all__ = ["CONTROLLERS", "add_arguments", "build_parser", "run", "main", "node_arguments", "graph_arguments"]

#: the module of the one-process graph (``python -m``)
GRAPH_MODULE = GRAPH_ENTRY_POINT.split(":")[0]
#: --controller -> feedback_controller ``mode``
CONTROLLERS = {"sc": "sc", "sc+lqr": "lqr", "smc": "smc"}
EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130
#: nodes whose counters are reported for the run (node_counters)
_COUNTED = tuple(f"{DIAGNOSTIC_HARDWARE_ID}/{n}" for n in ("crane_sim", "feedback_controller", "swing_estimator"))


class RunFailed(Exception):
    """The run cannot go on; the message says why."""


class NodeDied(RunFailed):
    """A node process exited during the run."""

    @classmethod
    def of(cls, dead) -> "NodeDied":
        """The failure of the (name, exit code) pairs of GraphProcesses.dead()."""
        return cls("node died: " + ", ".join(f"{n} (exit code {c})" for n, c in dead))


def _rate(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a rate in Hz, got {text!r}") from None
    if not (math.isfinite(v) and 1.0 <= v <= 1000.0):
        raise argparse.ArgumentTypeError(f"the control rate must be in [1, 1000] Hz (the nodes' range), got {text!r}")
    return v


def _seconds(text: str, allow_zero: bool = False) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a time in s, got {text!r}") from None
    if not (math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)):
        raise argparse.ArgumentTypeError(f"expected a {'non-negative' if allow_zero else 'positive'} time in s, got "
                                         f"{text!r}")
    return v


def add_arguments(ap: argparse.ArgumentParser, out_dir: str = "results/bringup") -> None:
    """The bringup's options (also those of ``crane-sc demo``)."""
    what = ap.add_mutually_exclusive_group()
    what.add_argument("--trajectory", choices=sorted(PAPER_TRAJECTORIES), default="paper1",
                      help="the paper's trajectory, sent as /crane/trajectory_request")
    what.add_argument("--goal", type=point, metavar="X,Z", help="load goal in m (z down), sent as /crane/goal")
    ap.add_argument("--controller", choices=sorted(CONTROLLERS), default="sc+lqr")
    ap.add_argument("--sim-time", action="store_true", help="crane_sim publishes /clock in lockstep with the "
                    "commands, the other nodes use_sim_time:=true (default: real time)")
    ap.add_argument("--rate-hz", type=_rate, default=None, help="control rate of every node in Hz, 1-1000 "
                    "(default: the YAML's)")
    ap.add_argument("--duration", type=_seconds, default=None, help="s to record after the plan was accepted "
                    "(default: until it finished, plus --settle)")
    ap.add_argument("--settle", type=lambda t: _seconds(t, allow_zero=True), default=3.0,
                    help="s recorded after the plan finished")
    ap.add_argument("--max-error", type=_seconds, default=None, metavar="M",
                    help="fail the run (exit 1) when the largest load error along the path exceeds M metres "
                         "(crane-sc demo: 0.01)")
    ap.add_argument("--without", action="append", default=[], choices=NODE_NAMES, metavar="NODE",
                    help="do not start NODE (repeatable): e.g. --without crane_sim next to a real crane driver, "
                         "which then provides /joint_states, /rope_force and takes the commands")
    ap.add_argument("--one-process", action="store_true",
                    help="run the nodes in one process (crane_graph: one executor, the same node names, topics and "
                         "parameters) instead of one process per node")
    ap.add_argument("--out-dir", default=out_dir, help="CSV, JSON, PNG and the node logs go here")
    ap.add_argument("--params-file", default=None, help="node parameters (default: crane_sc.yaml of the code "
                    "that runs: source checkout, else the installed share/crane_sc/config)")
    ap.add_argument("--crane", default=None, metavar="lab|industrial", help="a shipped crane's parameters file "
                    "instead of --params-file (lab: crane_sc.yaml; industrial: industrial_crane.yaml, 5 t, 40 m rail; "
                    "send it a --goal within its rail and rope range)")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                    help="extra parameter override for one node (repeatable)")
    ap.add_argument("--startup-timeout", type=float, default=30.0, help="wall s for discovery and readiness")
    ap.add_argument("--deadline", type=float, default=300.0, help="hard wall-clock limit of the whole run in s")
    ap.add_argument("--no-plot", action="store_true", help="skip the PNG")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="1-99", choices=range(1, 100),
                    help="SCHED_FIFO at this priority for each node's executor thread (realtime.priority; not the "
                         "DDS threads; bounded, crane_sc.nodes.realtime; needs root or CAP_SYS_NICE); cuts the p99 "
                         "command jitter under CPU contention")
    ap.add_argument("--record", choices=("all", "timing"), default="all", help="timing: record only /joint_states, "
                    "the estimate and the commands (light, for benchmarks: no tracking metrics), from the moment "
                    "the plan is accepted")
    ap.add_argument("--bag", metavar="DIR", default=None, help="also record every crane topic of the run, from "
                    "the start of the nodes, into a new rosbag2 bag (MCAP) in DIR (crane_sc.bringup.bag); "
                    "ros2 bag play, Foxglove, PlotJuggler and `crane-sc plot DIR` read it; with the crane's "
                    "markers (--markers)")
    ap.add_argument("--markers", action="store_true", help="also run crane_markers (/crane/markers for RViz or "
                    "Foxglove, a viewer: its own process, never part of the control loop); on with --bag")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="crane_bringup", description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_arguments(ap)
    return ap


def check_arguments(ap: argparse.ArgumentParser, args) -> None:
    """What argparse cannot check alone: the parameters file, the -p overrides (argparse error: exit code 2)."""
    if args.crane is not None:
        from ..cranes import SHIPPED, crane_file
        if args.params_file is not None:
            ap.error("--crane and --params-file: give one of them")
        if args.crane not in SHIPPED:
            ap.error(f"--crane {args.crane!r}: choose from {', '.join(SHIPPED)} (or --params-file FILE)")
        args.params_file = str(crane_file(args.crane))
    if args.params_file is not None:
        path = Path(args.params_file)
        if not path.is_file():
            ap.error(f"--params-file {path}: no such file")
        try:
            limit_values(path, strict=True)
        except ValueError as exc:
            ap.error(f"--params-file: {exc}")
    for p in args.param:
        node, sep, rest = p.partition(":")
        name, sep2, value = rest.partition(":=")
        if not (sep and sep2 and name and value) or node not in NODE_NAMES:
            ap.error(f"-p {p!r}: expected NODE:NAME:=VALUE with NODE one of {', '.join(NODE_NAMES)}")
        if node in args.without:
            ap.error(f"-p {p!r}: {node} is not started (--without {node})")
    problem = _unwritable_dir(Path(args.out_dir))
    if problem:
        ap.error(f"--out-dir {args.out_dir}: {problem}")
    if "feedback_controller" in args.without:
        ap.error("--without feedback_controller: the bringup enables the controller and records its commands")


def _unwritable_dir(path: Path) -> str | None:
    """Why ``path`` cannot be (created as) a writable directory, or None; leaves nothing behind (the run creates it)."""
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            return "no existing parent directory"
        probe = probe.parent
    if not probe.is_dir():
        return f"{probe} is not a directory"
    try:   # os.access says yes to root even on /proc: try it (an empty probe directory, removed at once)
        os.rmdir(tempfile.mkdtemp(prefix=".crane_sc_probe_", dir=probe))
    except OSError as exc:
        return f"{probe} is not writable ({exc.strerror})"
    return None


def node_arguments(name: str, args, params: Path) -> list:
    """--ros-args of node ``name`` (after the params file, so that these overrides win)."""
    # diagnostics at 4 Hz: the run's counters are taken from the statuses around the plan (node_counters)
    out = ["--params-file", str(params), "-p", "diagnostics.period:=0.25"]
    if args.rate_hz is not None:
        out += ["-p", f"rate_hz:={float(args.rate_hz)!r}"]
        if name == "swing_estimator":   # stamp tolerances must stay below dt/2
            tol = min(1e-3, 0.4 / args.rate_hz)
            out += ["-p", f"swing_estimator:stamp_tolerance:={tol!r}",
                    "-p", f"swing_estimator:rope_force_tolerance:={min(2e-3, tol)!r}"]
    if name == "crane_sim":
        out += ["-p", f"crane_sim:sim_time.publish_clock:={'true' if args.sim_time else 'false'}"]
    else:
        out += ["-p", f"use_sim_time:={'true' if args.sim_time else 'false'}"]
    if name == "feedback_controller":
        out += ["-p", f"feedback_controller:mode:={CONTROLLERS[args.controller]}",
                "-p", "feedback_controller:autostart:=true"]
        if args.sim_time:   # crane_sim's lockstep waits for every answer: no coasting (supervision.coast)
            out += ["-p", "feedback_controller:supervision.coast:=false"]
    for p in args.param:
        if p.split(":", 1)[0] == name:
            out += ["-p", p]
    return out


def graph_arguments(names, args, params: Path) -> list:
    """--ros-args of the one-process graph running ``names``: node_arguments of each node, every override made
    node-specific (``-p name:value`` -> ``-p node:name:=value``), since every argument reaches every node."""
    out = ["--params-file", str(params)]
    for name in names:
        rest = node_arguments(name, args, params)[2:]   # after its --params-file: -p pairs only
        for flag, item in zip(rest[::2], rest[1::2]):
            if flag != "-p":
                raise ValueError(f"unexpected node argument {flag!r}")
            out += ["-p", item if ":" in item.split(":=", 1)[0] else f"{name}:{item}"]
    return out


class _Run:
    """One bringup run: processes, the recorder and the readiness / plan / record phases."""

    def __init__(self, args):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter
        from rclpy.signals import SignalHandlerOptions

        from .recorder import TIMING_TOPICS, GraphRecorder

        self.args, self.rclpy = args, rclpy
        # the params file the nodes get and the limits.* they run with: read once, for the bag and the evaluation
        self.params = Path(args.params_file) if args.params_file else params_file()
        self.limit_values = limit_values(self.params, args.param)
        self.stop = threading.Event()
        self.wall_deadline = time.monotonic() + args.deadline
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.bag = None
        if getattr(args, "bag", None):
            from .bag import BagRecorder, bag_topics
            self.bag = BagRecorder(args.bag, bag_topics(bool(args.sim_time)))
        self.rec = GraphRecorder(topics=TIMING_TOPICS if args.record == "timing" else None, bag=self.bag,
                                 parameter_overrides=[Parameter("use_sim_time", value=bool(args.sim_time))])
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.rec)
        self.procs = None
        self.cpu0 = {}
        self.plan_failed = None

    def spin_until(self, predicate, timeout_s: float, what: str, clock: str = "wall") -> None:
        """Spin until ``predicate()``; RunFailed on timeout (wall or node clock), a dead node or the deadline."""
        rec = self.rec
        t_end = time.monotonic() + timeout_s if clock == "wall" else None
        n_end = None
        while not predicate():
            if self.stop.is_set():
                raise KeyboardInterrupt
            dead = self.procs.dead()
            if dead:
                raise NodeDied.of(dead)
            if time.monotonic() > self.wall_deadline:
                raise RunFailed(f"hard deadline of {self.args.deadline:g} s reached while waiting for {what}")
            if clock == "wall" and time.monotonic() > t_end:
                raise RunFailed(f"timed out after {timeout_s:g} s waiting for {what}")
            if clock == "node":
                now = rec.get_clock().now().nanoseconds
                if now and n_end is None:
                    n_end = now + int(timeout_s * 1e9)
                if n_end is not None and now > n_end:
                    raise RunFailed(f"timed out after {timeout_s:g} s (node clock) waiting for {what}")
            self.executor.spin_once(timeout_sec=0.02)

    def spin_for(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end and not self.stop.is_set():
            self.executor.spin_once(timeout_sec=0.02)

    def status_since(self, index: int, events=("accepted", "refused")):
        for _, text in self.rec.plan_status[index:]:
            if text.split(" ", 1)[0] in events:
                return text
        return None

    def execute(self) -> dict:
        from geometry_msgs.msg import PointStamped
        from std_msgs.msg import String
        from std_srvs.srv import SetBool

        from ..nodes.qos import publisher_qos

        args, rec = self.args, self.rec
        params, out = self.params, Path(args.out_dir)
        self.procs = GraphProcesses(out / "logs", rt_priority=args.rt_priority)
        names = selected_nodes(args.without)
        if getattr(args, "one_process", False):
            self.procs.start(GRAPH_EXECUTABLE, GRAPH_MODULE, graph_arguments(names, args, params),
                             pre_args=[a for n in args.without for a in ("--without", n)])
        else:
            for name in names:
                self.procs.start(name, NODE_MODULES[name], node_arguments(name, args, params))
        viewers = bool(getattr(args, "markers", False) or getattr(args, "bag", None))
        if viewers:
            for viewer in VIEWERS:   # a process of their own in both modes: a viewer never shares the loop's executor
                sim = "true" if args.sim_time else "false"
                self.procs.start(viewer.name, viewer.module,
                                 ["--params-file", str(params), "-p", f"use_sim_time:={sim}"])
        print(f"crane_bringup: started {', '.join(f'{n} ({p})' for n, p in self.procs.pids().items())}; "
              f"params {params}; logs in {out / 'logs'}", flush=True)
        if args.goal is None:
            pub = rec.create_publisher(String, "/crane/trajectory_request", publisher_qos("trajectory_request"))
            msg = String(data=args.trajectory)
        else:
            pub = rec.create_publisher(PointStamped, "/crane/goal", publisher_qos("goal"))
            msg = PointStamped()
            msg.point.x, msg.point.z = args.goal
        full = args.record == "all"
        rec.recording = True
        t_up = time.monotonic()
        self.spin_until(lambda: all(c > 0 for c in rec.counts().values()) and pub.get_subscription_count() > 0,
                        args.startup_timeout, "discovery of every stream")
        self.spin_until(lambda: rec.estimate and rec.commands and (rec.feedforward and rec.truth or not full),
                        args.startup_timeout, "feedforward, state estimate and command data")
        if viewers and self.bag is not None:   # the bag holds the markers of the whole plan, not from when they came
            markers = topic("markers").name
            self.spin_until(lambda: self.bag.counts.get(markers, 0) > 0, args.startup_timeout,
                            f"the first {markers} of crane_markers")
        enable = rec.create_client(SetBool, "/feedback_controller/enable")
        reply = None
        while reply is None or not reply.success:
            self.spin_until(enable.service_is_ready, args.startup_timeout, "the controller's ~/enable service")
            fut = enable.call_async(SetBool.Request(data=True))
            self.spin_until(fut.done, args.startup_timeout, "the ~/enable reply")
            reply = fut.result()
            if not reply.success:
                if time.monotonic() - t_up > args.startup_timeout:
                    raise RunFailed(f"feedback_controller refuses to track: {reply.message}")
                self.spin_for(0.2)   # retry interval: the desired and estimated states converge meanwhile
        print(f"crane_bringup: graph ready in {time.monotonic() - t_up:.1f} s (controller: {reply.message}); "
              f"sending {args.goal if args.goal is not None else repr(args.trajectory)}", flush=True)
        self._fresh_diagnostics()
        rec.diag_base = {k: dict(v) for k, v in rec.diagnostics.items()}   # the counters as the plan is sent
        self.cpu0 = {n: (cpu_seconds(p), time.monotonic()) for n, p in self._cpu_pids().items()}
        i0 = len(rec.plan_status)
        pub.publish(msg)
        self.spin_until(lambda: self.status_since(i0) is not None, args.startup_timeout, "the plan status")
        text = self.status_since(i0)
        print(f"crane_bringup: {text}", flush=True)
        if text.startswith("refused"):
            raise RunFailed(f"plan refused: {text}")
        if not full:   # timing only: from the accepted plan on
            for rows in (rec.estimate, rec.commands, rec.joint_states):
                rows.clear()
        if args.duration is not None:
            t_stop = rec.get_clock().now().nanoseconds + int(args.duration * 1e9)
            self.spin_until(lambda: rec.get_clock().now().nanoseconds >= t_stop, args.duration * 10 + 60,
                            "the end of --duration", clock="node")
        else:
            self.spin_until(lambda: self.status_since(i0, ("finished", "failed")) is not None, 600.0,
                            "the plan to finish", clock="node")
            end = self.status_since(i0, ("finished", "failed"))
            print(f"crane_bringup: {end}", flush=True)
            if end.startswith("failed"):
                self.plan_failed = end
                # failed at once when the controller stopped: record the stop to its end
                self.spin_until(lambda: controller_state_of(str(rec.controller_state)) != "stopping", 60.0,
                                "the controller's stop to end", clock="node")
            t_stop = rec.get_clock().now().nanoseconds + int(args.settle * 1e9)
            self.spin_until(lambda: rec.get_clock().now().nanoseconds >= t_stop, args.settle * 10 + 60,
                            "the settle time", clock="node")
        cpu = {n: self._cpu_percent(n, cpu_seconds(p)) for n, p in self._cpu_pids().items()}
        self._fresh_diagnostics()
        return cpu

    def _fresh_diagnostics(self) -> None:
        """Wait for one more status from every counted node (4 Hz), so that counters refer to now."""
        rec = self.rec
        seq = dict(rec.diag_seq)
        try:
            self.spin_until(lambda: all(rec.diag_seq.get(k, 0) > seq.get(k, 0) for k in _COUNTED), 3.0,
                            "fresh diagnostics")
        except NodeDied:
            raise
        except RunFailed:
            pass   # counters of the last status received

    def _cpu_percent(self, name: str, cpu_s) -> float:
        """CPU use of ``name`` in % of a core since the plan was sent (NaN if its process is gone)."""
        cpu0, t0 = self.cpu0[name]
        if cpu_s is None or cpu0 is None:
            return math.nan
        return 100.0 * (cpu_s - cpu0) / (time.monotonic() - t0)

    def _cpu_pids(self) -> dict:
        return {**self.procs.pids(), "crane_bringup (recorder)": os.getpid()}

    def close(self) -> dict:
        codes = self.procs.stop_all() if self.procs is not None else {}
        self.executor.shutdown(timeout_sec=2.0)
        if self.bag is not None:   # no callbacks after the executor stopped: the queue is complete
            counts = self.bag.close()
            from .bag import LIMITS_FILE
            try:   # what `crane-sc plot DIR` judges limit violations against
                write_limit_values(Path(self.bag.path) / LIMITS_FILE, self.limit_values)
            except (OSError, ValueError, TypeError) as exc:
                print(f"crane_bringup: could not write {LIMITS_FILE} into the bag: {exc}", flush=True)
            err = f"; WRITE ERROR: {self.bag.error}" if self.bag.error is not None else ""
            print(f"crane_bringup: wrote bag {self.bag.path} ({sum(counts.values())} messages on "
                  f"{sum(1 for n in counts.values() if n)} of {len(counts)} topics){err}", flush=True)
        self.rec.destroy_node()
        self.rclpy.try_shutdown()
        return codes


def _hard_exit(r) -> None:
    print(f"crane_bringup: hard deadline of {r.args.deadline:g} s + 15 s passed; killing everything", flush=True)
    if r.procs is not None:
        for node in r.procs.nodes.values():
            try:
                os.killpg(node.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    os._exit(EXIT_FAILED)


def run(args) -> int:
    """Run the graph as ``args`` (build_parser) say; returns the exit code."""
    from .report import finish

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST":
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
    if getattr(args, "bag", None) and os.path.exists(args.bag):
        print(f"crane_bringup: --bag {args.bag} exists; a bag is a new directory (choose another name)", flush=True)
        return EXIT_FAILED
    r = _Run(args)
    previous = {s: signal.signal(s, lambda *_: r.stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    # backstop if the orderly path hangs: kill every node group, then this process
    backstop = threading.Timer(args.deadline + 15.0, _hard_exit, args=(r,))
    backstop.daemon = True
    backstop.start()
    failure, cpu, code = None, {}, EXIT_OK
    try:
        cpu = r.execute()
        dead = r.procs.dead()
        if dead:
            failure = str(NodeDied.of(dead))
        elif r.plan_failed:
            failure = f"plan status: {r.plan_failed}"
    except RunFailed as exc:
        failure = str(exc)
    except KeyboardInterrupt:
        failure, code = "interrupted", EXIT_INTERRUPTED
    finally:
        pids = r.procs.pids() if r.procs is not None else {}
        logs = {n: p.log_path for n, p in r.procs.nodes.items()} if r.procs is not None else {}
        exit_codes = r.close()
        backstop.cancel()
        for s, h in previous.items():
            signal.signal(s, h)
    ok = finish(r.rec, args, run_limits(r.limit_values), failure, cpu, pids, exit_codes, logs)
    return code if code else (EXIT_OK if ok else EXIT_FAILED)


def run_limits(values: dict) -> Limits:
    """The limits the nodes ran with from their ``limits.*`` ``values`` (crane_sc.bringup.processes.limit_values
    of the params file and ``-p``); the defaults if they are invalid."""
    from ..nodes.parameters import limits

    try:
        return limits(values)
    except ValueError:
        return Limits()


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    check_arguments(ap, args)
    return run(args)
