"""``run_node``: the ``main()`` of every crane_sc node; ``run_nodes``: several nodes in one process (crane_graph).

Phases: init (rclpy.init without rclpy's signal handlers; our SIGINT/SIGTERM handlers only set an Event),
construction (a ConfigurationError / refused parameter ends the process with exit code 2 and one clear log line),
execution (one executor, crane_sc.nodes.executor.LeanExecutor, spun in the main thread with spin_once(timeout) so
the Event is seen within ``poll_s``; a callback that raises is logged with its node and traceback, the crane is
stopped safely by the feedback controller if it runs in this process, and the process ends with exit code 1),
teardown (executor.shutdown, node.destroy_node, rclpy.try_shutdown) under a hard deadline: if teardown hangs,
faulthandler dumps the stacks and ends the process (exit code 1). A second signal during execution or teardown
exits immediately (code 130). Exit code 0 on a clean stop.

``--ros-args`` (``-p``, ``--params-file``, remapping) is handled by rcl as usual, so ``ros2 run`` works.

Real time: a node whose ``realtime.priority`` parameter is set gets SCHED_FIFO for its executor thread only (in
one process: the highest priority and the largest ``realtime.cpu_budget`` of its nodes),
after construction (its DDS threads already exist at normal scheduling), bounded by RLIMIT_RTTIME and a CPU budget
checked in the spin loop (crane_sc.nodes.realtime).
"""
from __future__ import annotations

import faulthandler
import os
import signal
import sys
import threading
import time

import rclpy
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.signals import SignalHandlerOptions

from .executor import LeanExecutor
from .parameters import ConfigurationError
from .realtime import CpuBudget, enter_realtime

__all__ = ["run_node", "run_nodes", "EXIT_OK", "EXIT_ERROR", "EXIT_CONFIG", "EXIT_SIGNAL"]

EXIT_OK, EXIT_ERROR, EXIT_CONFIG, EXIT_SIGNAL = 0, 1, 2, 130


def _install_handlers(stop: threading.Event):
    previous = {}

    def handler(signum, _frame):
        if stop.is_set():
            os._exit(EXIT_SIGNAL)  # second signal: the operator insists
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    return previous


def _realtime(nodes):
    """Apply the nodes' ``realtime.*`` parameters to this (the executor's) thread: the highest priority any of them
    asks for, the largest budget (one thread runs them all); the CpuBudget, or None."""
    asked = [n for n in nodes if getattr(n, "params", None) is not None and "realtime.priority" in n.params.values
             and n.params["realtime.priority"]]
    if not asked:
        return None
    prio = max(n.params["realtime.priority"] for n in asked)
    budget = max(n.params["realtime.cpu_budget"] for n in asked)
    return CpuBudget(budget) if enter_realtime(prio, asked[0].get_logger().warn) else None


def _culprit(exc: BaseException, nodes):
    """The node whose callback raised ``exc`` (the outermost frame of the traceback that runs a method of one of
    ``nodes``), or None if no frame belongs to one (an error in rclpy's own machinery)."""
    tb = exc.__traceback__
    while tb is not None:
        owner = tb.tb_frame.f_locals.get("self")
        for n in nodes:
            if owner is n:
                return n
        tb = tb.tb_next
    return None


def _safe_stop(executor, nodes, exc, stop: threading.Event, poll_s: float, deadline_s: float) -> None:
    """A callback raised: report it, take the failed node out of the executor (nothing acts on its outputs any
    more) and bring the crane to a safe stop before the process ends. Nodes with ``halt`` (the feedback
    controller) stop the crane (swing-aware when the inputs allow, no damped hold after it) and report when their
    last command was an exact zero (``halted``); the executor spins the remaining nodes until then, at most
    ``deadline_s`` s, and a controller that cannot get there (it raised itself, again, or time ran out) publishes
    one exact zero (``command_zero``), which the drives hold."""
    import traceback
    log = rclpy.logging.get_logger("crane_sc")
    culprit = _culprit(exc, nodes)
    who = culprit.get_name() if culprit is not None else "a callback"
    reason = f"{who} raised {type(exc).__name__}: {exc}"
    log.error(f"{reason}; stopping the crane and ending the process\n" +
              "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip())
    stoppers = [n for n in nodes if hasattr(n, "halt")]
    alive = list(nodes)

    def retire(node) -> None:
        alive.remove(node)
        try:
            executor.remove_node(node)
        except Exception:  # noqa: BLE001 - teardown of a failed node must not stop the stop
            pass

    if culprit is not None and culprit not in stoppers:
        retire(culprit)
    for n in list(stoppers):
        try:
            n.halt(f"{reason} (the process ends after this stop)")
        except Exception:  # noqa: BLE001
            log.error(f"{n.get_name()} could not stop in order: {traceback.format_exc().rstrip()}")
            stoppers.remove(n)
            n.command_zero()
    end = time.monotonic() + deadline_s
    while stoppers and not all(n.halted() for n in stoppers) and time.monotonic() < end and not stop.is_set():
        try:
            executor.spin_once(timeout_sec=poll_s)
        except Exception as again:  # noqa: BLE001
            c = _culprit(again, alive)
            log.error(f"{c.get_name() if c is not None else 'a callback'} raised again during the stop: "
                      f"{type(again).__name__}: {again}")
            if c in stoppers:
                stoppers.remove(c)
                c.command_zero()
            if c is not None and c in alive:
                retire(c)
    for n in stoppers:
        if not n.halted():
            log.error(f"{n.get_name()}: the stop did not end on zero within {deadline_s:g} s: commanding zero")
            n.command_zero()


def make_executor(context=None):
    """The executor of a node process: LeanExecutor (crane_sc.nodes.executor), or rclpy's SingleThreadedExecutor
    when the environment sets CRANE_SC_EXECUTOR=rclpy (the fallback, and the benchmark's comparison)."""
    if os.environ.get("CRANE_SC_EXECUTOR", "lean") == "rclpy":
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor(context=context)
    return LeanExecutor(context=context)


def run_node(node_factory, args=None, **kwargs) -> int:
    """Create ``node_factory()`` (a Node subclass or any callable returning a Node), spin it until SIGINT /
    SIGTERM, shut down in order; returns the process exit code (run_nodes)."""
    return run_nodes([node_factory], args, **kwargs)


def run_nodes(node_factories, args=None, *, poll_s: float = 0.1, shutdown_deadline_s: float = 5.0,
              stop_deadline_s: float = 30.0, pace_s: float = 0.0, burst: int = 32) -> int:
    """Create every node of ``node_factories`` in order, spin them on one executor (make_executor) until SIGINT /
    SIGTERM, shut down in order; returns the process exit code. A callback that raises ends the process with
    EXIT_ERROR after a safe stop of the crane (``_safe_stop``, within ``stop_deadline_s``).

    ``pace_s`` > 0 (a viewer, never a controller): instead of waking for every message, wake every ``pace_s``, run
    up to ``burst`` ready callbacks and sleep again - with depth-1 subscriptions a 100 Hz stream then costs a few
    callbacks a second instead of a hundred wake-ups."""
    stop = threading.Event()
    rclpy.init(args=sys.argv if args is None else args, signal_handler_options=SignalHandlerOptions.NO)
    previous = _install_handlers(stop)
    nodes, executor, code = [], None, EXIT_OK
    try:
        for factory in node_factories:
            try:
                nodes.append(factory())
            except (ConfigurationError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
                name = getattr(factory, "__name__", "node")
                rclpy.logging.get_logger("crane_sc").fatal(f"invalid configuration, not starting ({name}): {exc}")
                return EXIT_CONFIG
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        budget = _realtime(nodes)
        for node in nodes:
            node.get_logger().info("running")
        while not stop.is_set() and rclpy.ok():
            try:
                if pace_s > 0.0:
                    for _ in range(burst):
                        executor.spin_once(timeout_sec=0.0)
                    stop.wait(pace_s)
                else:
                    executor.spin_once(timeout_sec=poll_s)
            except Exception as exc:  # noqa: BLE001 - a failed callback: safe stop, then end the process
                code = EXIT_ERROR
                _safe_stop(executor, nodes, exc, stop, poll_s, stop_deadline_s)
                break
            if budget is not None:
                budget.check()
        for node in nodes:
            node.get_logger().info("stopping")
    except Exception:  # noqa: BLE001 - a crash must still tear down DDS in order
        import traceback
        traceback.print_exc()
        code = EXIT_ERROR
    finally:
        faulthandler.dump_traceback_later(shutdown_deadline_s, exit=True)
        try:
            if executor is not None:
                executor.shutdown(timeout_sec=shutdown_deadline_s / 2)
            for node in reversed(nodes):
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            faulthandler.cancel_dump_traceback_later()
            for sig, h in previous.items():
                signal.signal(sig, h)
    return code
