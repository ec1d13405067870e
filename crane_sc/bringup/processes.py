"""The five crane_sc nodes as separate processes: command lines, environment, process groups, hard deadline.

Each node runs as ``python -m <module> --ros-args --params-file <crane_sc.yaml> -p use_sim_time:=...`` in its own
process group (``start_new_session``) with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless the caller chose a
range, and with PR_SET_PDEATHSIG = SIGTERM so that a child never outlives a bringup that was killed. ``stop_all``
sends SIGTERM to every group, waits up to ``grace_s`` and SIGKILLs what is left; it runs on a normal end, on
Ctrl-C, on an exception and when the hard deadline expires, so nothing is left behind.
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import crane_sc

from ..registry import NODES

__all__ = ["NODE_MODULES", "NodeProcess", "GraphProcesses", "params_file", "source_root", "node_env",
           "cpu_seconds", "limit_values", "write_limit_values", "log_tail"]

#: node name -> module run with ``python -m`` (crane_sc.registry; the console scripts call the same ``main``)
NODE_MODULES = {n.name: n.module for n in NODES}

_PR_SET_PDEATHSIG = 1


def source_root() -> Path | None:
    """The repository root if crane_sc is imported from a source checkout (config/ and package.xml beside it)."""
    root = Path(crane_sc.__file__).resolve().parents[1]
    return root if (root / "package.xml").is_file() and (root / "config" / "crane_sc.yaml").is_file() else None


def params_file() -> Path:
    """config/crane_sc.yaml matching the code that runs: the source tree's when crane_sc is imported from a
    checkout, else the installed share/crane_sc/config (ament index, then sys.prefix)."""
    root = source_root()
    if root is not None:
        return root / "config" / "crane_sc.yaml"
    candidates = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            candidates.append(Path(get_package_share_directory("crane_sc")) / "config" / "crane_sc.yaml")
        except (PackageNotFoundError, KeyError, ValueError, OSError):  # OSError: AMENT_PREFIX_PATH unset
            pass
    except ImportError:
        pass
    candidates.append(Path(sys.prefix) / "share" / "crane_sc" / "config" / "crane_sc.yaml")
    for c in candidates:
        if c.is_file():
            return c
    raise FileNotFoundError("crane_sc.yaml not found in the installed share/crane_sc/config nor in a source "
                            f"checkout (looked at {[str(c) for c in candidates]}); pass --params-file")


def node_env(base=None) -> dict:
    """Environment of a node process: loopback discovery unless set, unbuffered output, the source tree on
    PYTHONPATH when running from a checkout."""
    env = dict(os.environ if base is None else base)
    if not env.get("ROS_AUTOMATIC_DISCOVERY_RANGE"):
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env.pop("ROS_LOCALHOST_ONLY", None)   # deprecated; would print warnings next to the new variable
    env["PYTHONUNBUFFERED"] = "1"
    root = source_root()
    if root is not None:
        parts = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p and Path(p).resolve() != root]
        env["PYTHONPATH"] = os.pathsep.join([str(root)] + parts)
    return env


def _child_setup() -> None:
    # runs in the child between fork and exec: die with the parent (Linux; silently skipped elsewhere)
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def limit_values(path, param_overrides=(), strict: bool = False) -> dict:
    """``limits.*`` values the nodes run with for params file ``path``: its ``/**`` and feedback_controller
    sections (the controller enforces the limits), then the bringup's ``feedback_controller:name:=value``
    overrides (it passes ``node:...`` overrides to that node only); the defaults of LIMIT_SPECS for what neither
    sets. An unreadable or malformed file gives the defaults, or raises ValueError if ``strict``."""
    import yaml

    from ..nodes.parameters import LIMIT_SPECS, file_values

    values = {s.name: s.default for s in LIMIT_SPECS}
    try:
        doc = yaml.safe_load(Path(path).read_text()) or {}
        if not isinstance(doc, dict):
            raise ValueError("not a mapping of node sections")
    except (OSError, yaml.YAMLError, ValueError) as exc:
        if strict:
            raise ValueError(f"cannot read the params file {path}: {exc}") from None
        doc = {}

    for k, v in file_values(doc, "feedback_controller").items():
        if k in values:
            values[k] = v
    for item in param_overrides:
        node, _, rest = item.partition(":")
        name, _, value = rest.partition(":=")
        if node == "feedback_controller" and name in values:
            try:
                values[name] = float(value)
            except ValueError:
                pass
    return values


def write_limit_values(path, values: dict) -> None:
    """Write ``limits.*`` values as a params file (``/**`` section) that limit_values reads back."""
    import yaml

    nested: dict = {}
    for name, v in values.items():
        group, _, key = name.partition(".")
        nested.setdefault(group, {})[key] = float(v)
    Path(path).write_text("# limits.* of the crane_sc run recorded here (crane_bringup --bag)\n"
                          + yaml.safe_dump({"/**": {"ros__parameters": nested}}, sort_keys=True))


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of ``pid`` in s from /proc/<pid>/stat (None if it is gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@dataclass
class NodeProcess:
    name: str
    cmd: list
    log_path: Path
    proc: subprocess.Popen | None = None
    exit_code: int | None = None
    _log: object = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def poll(self):
        if self.proc is not None and self.exit_code is None:
            self.exit_code = self.proc.poll()
        return self.exit_code

    def tail(self, n: int = 15) -> str:
        return log_tail(self.log_path, n)


def log_tail(path, n: int = 15) -> str:
    """The last ``n`` lines of the log file ``path`` ("" if it cannot be read or ``path`` is None)."""
    try:
        return "\n".join(Path(path).read_text(errors="replace").splitlines()[-n:])
    except (OSError, TypeError):
        return ""


class GraphProcesses:
    """Start node processes, watch them, stop them all (SIGTERM, then SIGKILL after ``grace_s``)."""

    def __init__(self, log_dir: Path, env: dict | None = None, grace_s: float = 5.0,
                 rt_priority: int | None = None):
        self.rt_priority = rt_priority  #: SCHED_FIFO priority of the nodes' executor threads (None: normal)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = node_env(env)
        self.grace_s = float(grace_s)
        self.nodes: dict = {}

    def start(self, name: str, module: str, ros_args, pre_args=()) -> NodeProcess:
        """Start ``python -m module *pre_args --ros-args *ros_args`` as process ``name``."""
        # real time: the node raises only its executor thread, after its DDS threads exist (crane_sc.nodes.realtime)
        rt = [] if self.rt_priority is None else ["-p", f"realtime.priority:={int(self.rt_priority)}"]
        cmd = [sys.executable, "-m", module, *pre_args, "--ros-args", *ros_args, *rt]
        node = NodeProcess(name, cmd, self.log_dir / f"{name}.log")
        node._log = open(node.log_path, "w")
        node._log.write("$ " + " ".join(cmd) + "\n")
        node._log.flush()
        node.proc = subprocess.Popen(cmd, env=self.env, stdout=node._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True, preexec_fn=_child_setup)
        self.nodes[name] = node
        return node

    def dead(self) -> list:
        """Nodes that have exited (name, exit code)."""
        return [(n.name, n.exit_code) for n in self.nodes.values() if n.poll() is not None]

    def pids(self) -> dict:
        return {n.name: n.pid for n in self.nodes.values()}

    def _signal(self, node: NodeProcess, sig) -> None:
        if node.poll() is None:
            try:
                os.killpg(node.pid, sig)
            except ProcessLookupError:
                pass

    def stop_all(self) -> dict:
        """SIGTERM every group, wait up to grace_s, SIGKILL the rest; returns name -> exit code."""
        for node in self.nodes.values():
            self._signal(node, signal.SIGTERM)
        deadline = time.monotonic() + self.grace_s
        for node in self.nodes.values():
            try:
                node.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for node in self.nodes.values():
            if node.poll() is None:
                self._signal(node, signal.SIGKILL)
                try:
                    node.proc.wait(5.0)
                except subprocess.TimeoutExpired:
                    pass
            node.poll()
            if node._log is not None:
                node._log.close()
                node._log = None
        return {n.name: n.exit_code for n in self.nodes.values()}
