"""crane_sc.nodes.executor.LeanExecutor (issue 12): what rclpy's SingleThreadedExecutor delivers, with a wait set
gathered once per change of the entities - messages in order, timers, services and clients, entities created
and destroyed while it spins, nodes added and removed, the timeout."""
import time

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String
from std_srvs.srv import Trigger

from crane_sc.nodes.base import CraneNode
from crane_sc.nodes.executor import LeanExecutor


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


def _spin_until(ex, predicate, timeout=10.0) -> bool:
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    return predicate()


def _scenario(ex, ctx, tag: str, node_cls=CraneNode) -> dict:
    a, b = node_cls(f"lean_a_{tag}", context=ctx), node_cls(f"lean_b_{tag}", context=ctx)
    got, late, ticks = [], [], []
    pub = a.create_publisher(String, f"/lean_{tag}", 10)
    sub = b.create_subscription(String, f"/lean_{tag}", lambda m: got.append(m.data), 10)
    timer = a.create_timer(0.01, lambda: ticks.append(time.monotonic()))

    def serve(req, res):
        res.success, res.message = True, "served"
        return res
    b.create_service(Trigger, f"/lean_srv_{tag}", serve)
    cli = a.create_client(Trigger, f"/lean_srv_{tag}")
    ex.add_node(a)
    ex.add_node(b)
    try:
        assert _spin_until(ex, lambda: pub.get_subscription_count() > 0 and cli.service_is_ready())
        for i in range(20):
            pub.publish(String(data=str(i)))
            ex.spin_once(timeout_sec=0.01)
        assert _spin_until(ex, lambda: len(got) == 20)
        gathered = getattr(ex, "_plan", None) is not None   # LeanExecutor waited with its own wait set
        fut = cli.call_async(Trigger.Request())
        assert _spin_until(ex, fut.done)
        reply = fut.result().message
        # an entity created while spinning is waited on at once
        pub2 = a.create_publisher(String, f"/lean2_{tag}", 10)
        b.create_subscription(String, f"/lean2_{tag}", lambda m: late.append(m.data), 10)
        assert _spin_until(ex, lambda: pub2.get_subscription_count() > 0)
        pub2.publish(String(data="late"))
        assert _spin_until(ex, lambda: late == ["late"])
        # a destroyed subscription is no longer served (and nothing breaks)
        b.destroy_subscription(sub)
        pub.publish(String(data="after"))
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        # a removed node's timer stops
        n_ticks = len(ticks)
        ex.remove_node(a)
        t0 = time.monotonic()
        ex.spin_once(timeout_sec=0.2)     # nothing left that fires: returns at the timeout
        idle = time.monotonic() - t0
        stopped = len(ticks) == n_ticks
        timer.cancel()
        return dict(got=list(got), reply=reply, late=list(late), ticks=n_ticks, stopped=stopped, idle=idle,
                    gathered=gathered)
    finally:
        ex.shutdown()
        a.destroy_node()
        b.destroy_node()


def test_the_lean_executor_delivers_what_rclpys_executor_delivers(context):
    """On crane_sc's nodes (CraneNode: no QoS event waitables) the lean wait set is used; a plain rclpy Node's
    default event handlers are waitables, for which the executor waits the rclpy way: both deliver alike."""
    lean = _scenario(LeanExecutor(context=context), context, "lean")
    fallback = _scenario(LeanExecutor(context=context), context, "fallback", Node)
    ref = _scenario(SingleThreadedExecutor(context=context), context, "rclpy")
    print(f"\nlean: {lean['ticks']} timer ticks, idle spin {lean['idle']:.3f} s; rclpy: {ref['ticks']} ticks, "
          f"{ref['idle']:.3f} s")
    assert lean["gathered"] and not fallback["gathered"]
    for r in (lean, fallback, ref):
        assert r["got"] == [str(i) for i in range(20)] and "after" not in r["got"]
        assert r["reply"] == "served" and r["late"] == ["late"] and r["stopped"] and r["ticks"] > 10
        assert 0.15 < r["idle"] < 1.0, r["idle"]
