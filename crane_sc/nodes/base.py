"""``CraneNode``: the rclpy Node every crane_sc node (and the bringup's recorder) derives from.

Real-time discipline for the executor's wait set. rclpy gives every publisher and subscription two QoS event
handlers by default (incompatible QoS, incompatible type) that only log; each is a Waitable that the
SingleThreadedExecutor puts into the wait set and checks on every wake-up, several wake-ups per 10 ms period.
For the swing estimator (three subscriptions, five publishers with /parameter_events) they cost about 2.5 % of a
core at 100 Hz, a sixth of its whole budget (measured side by side; bench/graph.py has the per-node CPU).
CraneNode creates publishers and subscriptions without them unless a caller passes its own ``event_callbacks``.

Nothing is lost in practice: the QoS of crane_sc (crane_sc.interfaces) makes every subscription best-effort /
volatile (compatible with every writer) and every publisher reliable / volatile (compatible with every reader
except a transient-local one), and the other end of an incompatible pair (ros2 topic echo, rclcpp and rclpy nodes
with their defaults) still logs the mismatch.
"""
from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node

__all__ = ["CraneNode"]


class CraneNode(Node):
    """rclpy Node whose publishers and subscriptions carry no default QoS event handlers (module docstring)."""

    def create_publisher(self, *args, **kwargs):
        if kwargs.get("event_callbacks") is None:
            kwargs["event_callbacks"] = PublisherEventCallbacks(use_default_callbacks=False)
        return super().create_publisher(*args, **kwargs)

    def create_subscription(self, *args, **kwargs):
        if kwargs.get("event_callbacks") is None:
            kwargs["event_callbacks"] = SubscriptionEventCallbacks(use_default_callbacks=False)
        return super().create_subscription(*args, **kwargs)
