"""``LeanExecutor``: rclpy's SingleThreadedExecutor without rebuilding its wait set on every wake-up.

Profiled (py-spy, crane_graph at 100 Hz, issue 12): more than half of the graph's CPU went to the executor, 42 %
of all samples to ``Executor._wait_for_ready_callbacks`` alone. Each of its 5-6 wake-ups per period gathers every
subscription, timer, client and service of every node through generators and callback-group checks, enters each
handle's context (about 70 handles in one process: 40 of them the nodes' parameter and type-description
services) and scans them all again after the wait. The entities change only when one is created or destroyed
or a node is added or removed - rclpy then calls ``wake``, or ``add_node`` / ``remove_node`` - so this executor
gathers them once per such change (``_gather``: the handles, a WaitSet of the right size, a table from handle
pointer to entity in rclpy's order) and per wake-up only re-adds the handles and looks up what is ready.

What it keeps of rclpy: the order (per node: timers, subscriptions, guard conditions, clients, services), the
callback-group checks before a handler is made, the timer readiness check, tasks (coroutines) in progress, the
timeout, shutdown and the handler itself (``Executor._make_handler``). Entities whose handler is pending stay out
of the wait set, as in rclpy. Nodes with waitables (QoS event handlers, action servers) are waited on by rclpy's
own implementation (crane_sc's nodes have none: crane_sc.nodes.base).

Single-threaded use only: entities must be created and destroyed in the thread that spins (rclpy's executor
enters each handle's context during the wait so that another thread cannot destroy it then; this one does not).
"""
from __future__ import annotations

from rclpy.executors import (ConditionReachedException, ExternalShutdownException, ShutdownException,
                             SingleThreadedExecutor, TimeoutException)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.timer import Timer
from rclpy.utilities import timeout_sec_to_nsec

from rclpy.exceptions import InvalidHandle   # a destroyed entity's handle raises it

__all__ = ["LeanExecutor"]

_KINDS = ("timer", "subscription", "guard_condition", "client", "service")


class _Plan:
    """What one gathering found: per kind the (entity, handle) pairs, the WaitSet and (kind, pointer) -> (rank,
    entity, node, take, kind)."""

    def __init__(self, executor, nodes):
        self.entities = {k: [] for k in _KINDS}
        self.table = {}
        takes = {"timer": executor._take_timer, "subscription": executor._take_subscription,
                 "guard_condition": executor._take_guard_condition, "client": executor._take_client,
                 "service": executor._take_service}
        rank = 0
        for node in nodes:
            for kind, entities in (("timer", node.timers), ("subscription", node.subscriptions),
                                   ("guard_condition", node.guards), ("client", node.clients),
                                   ("service", node.services)):
                for e in entities:
                    try:
                        handle = e.handle
                        pointer = handle.pointer
                    except InvalidHandle:
                        continue
                    self.entities[kind].append((e, handle))
                    self.table[(kind, pointer)] = (rank, e, node, takes[kind], kind)
                    rank += 1
        self.wait_set = None
        self.size = None

    def wait_set_for(self, n_timers_extra: int, n_guards_extra: int, context_handle):
        size = (len(self.entities["subscription"]), len(self.entities["guard_condition"]) + n_guards_extra,
                len(self.entities["timer"]) + n_timers_extra, len(self.entities["client"]),
                len(self.entities["service"]))
        if self.wait_set is None or size != self.size:
            self.wait_set, self.size = _rclpy.WaitSet(*size, 0, context_handle), size
        return self.wait_set


class _Quiet:
    """A guard condition that is never waited on: triggering it wakes nobody."""

    @staticmethod
    def trigger() -> None:
        pass


_QUIET = _Quiet()


class LeanExecutor(SingleThreadedExecutor):
    """See the module docstring; a drop-in SingleThreadedExecutor for the thread that owns its nodes."""

    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._plan = None
        self._timeout = None   # (period ns, Timer): the wait's timeout timer, kept while the timeout is the same

    def _timeout_timer(self, nsec: int) -> Timer:
        """The timer that ends a wait after ``nsec``: made once per timeout value and reset for each wait (rclpy
        creates and destroys one per spin_once - 2 % of the one-process graph's CPU, profiled)."""
        if self._timeout is None or self._timeout[0] != nsec:
            if self._timeout is not None:
                self._timeout[1].destroy()
            self._timeout = (nsec, Timer(None, None, nsec, self._clock, context=self._context))
        timer = self._timeout[1]
        timer.reset()
        return timer

    def shutdown(self, timeout_sec=None) -> bool:
        done = super().shutdown(timeout_sec)
        if self._timeout is not None:
            try:
                self._timeout[1].destroy()
            except Exception:  # noqa: BLE001 - the context may have shut down first
                pass
            self._timeout = None
        return done

    def _make_handler(self, entity, node, take):
        """rclpy's handler, but without its wake-ups: it triggers the executor's guard condition after the take
        and after the callback so that another thread's wait re-adds the entity; here the next wait is in this
        thread and re-adds every entity without a pending handler anyway, and the trigger only cost an empty
        extra wake-up per callback."""
        guard, self._guard = self._guard, _QUIET
        try:
            return super()._make_handler(entity, node, take)
        finally:
            self._guard = guard

    # every change of the entities passes here (Node._wake_executor calls wake)
    def wake(self) -> None:
        self._plan = None
        super().wake()

    def add_node(self, node) -> bool:
        self._plan = None
        return super().add_node(node)

    def remove_node(self, node) -> None:
        self._plan = None
        super().remove_node(node)

    def _wait_for_ready_callbacks(self, timeout_sec=None, nodes=None, condition=lambda: False):
        nodes_now = self.get_nodes() if nodes is None else nodes
        if nodes is not None or any(True for n in nodes_now for _ in n.waitables):
            yield from super()._wait_for_ready_callbacks(timeout_sec, nodes, condition)
            return
        timeout_timer = None
        timeout_nsec = timeout_sec_to_nsec(getattr(timeout_sec, "timeout", timeout_sec))
        if timeout_nsec > 0:
            timeout_timer = self._timeout_timer(timeout_nsec)
        yielded_work = False
        while not yielded_work and not self._is_shutdown and not condition():
            with self._tasks_lock:
                tasks = list(self._tasks)
            if tasks:
                nodes_now = self.get_nodes()
                for task, entity, node in reversed(tasks):
                    if not task.executing() and not task.done() and (node is None or node in nodes_now):
                        yielded_work = True
                        yield task, entity, node
                with self._tasks_lock:
                    self._tasks = [t for t in self._tasks if not t[0].done() and not t[0].cancelled()]
            plan = self._plan
            if plan is None:
                plan = self._plan = _Plan(self, self.get_nodes())
            guards = [self._guard, self._sigint_gc]
            ws = plan.wait_set_for(1 if timeout_timer is not None else 0, len(guards), self._context.handle)
            ws.clear_entities()
            for kind, add in (("subscription", ws.add_subscription), ("client", ws.add_client),
                              ("service", ws.add_service), ("timer", ws.add_timer)):
                for e, h in plan.entities[kind]:
                    if not e._executor_event:   # its handler is pending: out of the wait set, as in rclpy
                        add(h)
            if timeout_timer is not None:
                ws.add_timer(timeout_timer.handle)
            node_guards = [(g, h) for g, h in plan.entities["guard_condition"] if not g._executor_event]
            for g, h in node_guards:
                if g._executor_triggered:   # retrigger a guard condition that was triggered but not handled
                    g.trigger()
                ws.add_guard_condition(h)
            for g in guards:
                ws.add_guard_condition(g.handle)
            ws.wait(timeout_nsec)
            if self._is_shutdown:
                raise ShutdownException()
            if not self._context.ok():
                raise ExternalShutdownException()
            pointers = {k: ws.get_ready_entities(k) for k in ("timer", "subscription", "client", "service")}
            ready = [plan.table[(k, p)] for k, ps in pointers.items() for p in ps if (k, p) in plan.table]
            timers_ready = pointers["timer"]
            guards_ready = set(ws.get_ready_entities("guard_condition"))
            for g, h in node_guards:
                if h.pointer in guards_ready:
                    g._executor_triggered = True
            for g, _ in plan.entities["guard_condition"]:
                if g._executor_triggered:
                    hit = plan.table.get(("guard_condition", g.handle.pointer))
                    if hit is not None:
                        ready.append(hit)
            timed_out = timeout_nsec == 0 or (timeout_timer is not None and
                                              timeout_timer.handle.pointer in timers_ready)
            ready.sort(key=lambda hit: hit[0])
            for _, entity, node, take, kind in ready:
                if kind == "timer" and not entity.handle.is_timer_ready():
                    continue   # rcl reports a cancelled timer as ready
                if entity.callback_group.can_execute(entity):
                    yielded_work = True
                    yield self._make_handler(entity, node, take), entity, node
            if timed_out:
                raise TimeoutException()
        if self._is_shutdown:
            raise ShutdownException()
        if condition():
            raise ConditionReachedException()
