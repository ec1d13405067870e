"""sc_feedforward node: /crane/reference -> servo-constraint feedforward (Sect. 3-4) -> /crane/feedforward.

Per reference message t_k: validate (names, sizes, NaN/inf, time_from_start = j dt), then one linear implicit
Euler step of the chosen formulation (GC3 or RC3; GC5/RC5 only for experiments) to t_{k+1} with point 1, and
publish u_d = u_{k+1} to be held from t_k (zero-order hold), y_d, v_d at t_k and (v_{k+1} - v_k)/dt
(Eq. 49). Restart and recovery rules: crane_sc.nodes.feedforward_stream. On a SolverError nothing is published
for that message (the feedback controller's watchdog stops the crane) and /diagnostics reports ERROR until the
solver restarts from a reference at rest. Solve time per message and Newton iterations are in /diagnostics.
"""
from __future__ import annotations

import sys
import time

from trajectory_msgs.msg import JointTrajectory

from ..core.solvers import SolverError
from .base import CraneNode
from .conversions import MessageError, feedforward_msg, reference_from_msg, seconds_ns
from ..interfaces import rejection_kinds
from .diagnostics import ERROR, OK, NodeDiagnostics, rejection_counters
from .feedforward_stream import FAULT, ReferenceFollower, ReferenceRejected
from .feedforward_params import SPECS, solver_from_params, validate
from .parameters import NodeParameters, dt_ns
from .qos import publisher_qos, subscription_qos
from .runner import run_node

__all__ = ["ScFeedforward", "SPECS", "main"]

_DROP_KINDS = rejection_kinds(MessageError, ReferenceRejected)
_COUNTERS = ("received", "published", "restarts", "discontinuities", "bridged", "solver_errors",
             *rejection_counters("dropped", _DROP_KINDS))


class ScFeedforward(CraneNode):
    """/crane/reference -> /crane/feedforward, one solver step per message."""

    def __init__(self, **node_kwargs):
        super().__init__("sc_feedforward", **node_kwargs)
        self.params = NodeParameters(self, SPECS, validate=validate, on_change=self._on_params)
        v = self.params.values
        self.dt_ns = dt_ns(v)
        self.dt = self.dt_ns * 1e-9
        self.tol_ns = seconds_ns(v["stamp_tolerance"])
        self.solver = solver_from_params(v)
        self.stream = ReferenceFollower(self.solver, self.dt_ns, self.tol_ns)
        if v["formulation"] in ("gc5", "rc5"):
            self.get_logger().warn(f"formulation {v['formulation']} is index 5, for experiments only: GC5 diverges "
                                   "while hoisting, both amplify rounding below dt = 10 ms (use gc3 or rc3)")

        self.pub = self.create_publisher(JointTrajectory, v["topics.feedforward"], publisher_qos("feedforward"))
        self.create_subscription(JointTrajectory, v["topics.reference"], self._on_reference,
                                 subscription_qos("reference"))
        self.diag = NodeDiagnostics(self, v["topics.diagnostics"], _COUNTERS, v["diagnostics.period"])
        self.diag.status(OK, "waiting for the first reference")
        self.monitor = self.diag.loop("callback", self.dt)
        self.solve_time = self.diag.stats("solve time [ms]")
        self.iterations = self.diag.stats("newton iterations")
        self.residual = self.diag.stats("newton residual")
        self.latency = self.diag.stats("reference age at arrival [ms]")   # clock - t_k: transport, clock mismatch
        self.reference_watch = self.diag.watch("reference", v["reference_timeout"])
        self.get_logger().info(f"{v['formulation']} with dt = {self.dt * 1e3:g} ms, newton_max = "
                               f"{v['newton_max']}: {v['topics.reference']} -> {v['topics.feedforward']}")

    def _on_params(self, changed: dict) -> None:
        if "newton_max" in changed:
            self.solver.newton_max = int(changed["newton_max"])
        if "tol" in changed:
            self.solver.tol = float(changed["tol"])
        if "reference_timeout" in changed:
            self.reference_watch.timeout_ns = seconds_ns(changed["reference_timeout"])

    def _on_reference(self, msg: JointTrajectory) -> None:
        now = self.get_clock().now().nanoseconds
        with self.monitor.at(now):
            self.reference_watch.touch(now)
            self.diag.count("received")
            self._handle(msg, now)

    def _handle(self, msg: JointTrajectory, now: int) -> None:
        try:
            ref = reference_from_msg(msg, self.dt_ns, self.tol_ns)
            self.latency.add((now - ref.t_ns) * 1e-6)
            ts = time.perf_counter_ns()
            out = self.stream.on_reference(ref)
            self.solve_time.add((time.perf_counter_ns() - ts) * 1e-6)
        except (MessageError, ReferenceRejected) as exc:
            self.diag.reject("dropped", exc.kind, f"reference dropped ({exc.kind}): {exc}")
            return
        except SolverError as exc:
            self.diag.count("solver_errors")
            self.diag.status(ERROR, f"solver fault, no feedforward until a reference at rest: {exc}")
            self.get_logger().error(f"solver fault: {exc}", throttle_duration_sec=1.0)
            return
        follower = self.stream
        if follower.discontinuity:
            self.diag.count("discontinuities")
            self.get_logger().warn("reference jumped; solver restarted from the new reference",
                                   throttle_duration_sec=1.0)
        if follower.restarted:
            self.diag.count("restarts")
            self.diag.status(OK, f"running ({self.solver.name})")
        if follower.steps == 2:
            self.diag.count("bridged")
        self.iterations.add(out.iterations)
        self.residual.add(out.residual)
        self.pub.publish(feedforward_msg(out))
        self.diag.count("published")

    @property
    def faulted(self) -> bool:
        return self.stream.state == FAULT


def main(args=None) -> int:
    return run_node(ScFeedforward, args)


if __name__ == "__main__":
    sys.exit(main())
