"""``CraneNode``: the rclpy Node every crane_sc node (and the bringup's recorder) derives from.

Real-time discipline for the executor's wait set. rclpy gives every publisher and subscription two QoS event
handlers by default (incompatible QoS, incompatible type) that only log; each is a Waitable that the
SingleThreadedExecutor puts into the wait set and checks on every wake-up, several wake-ups per 10 ms period.
For the swing estimator (three subscriptions, five publishers with /parameter_events) they cost about 2.5 % of a
core at 100 Hz, a sixth of its whole budget (measured side by side; bench/graph.py has the per-node CPU).
CraneNode creates publishers and subscriptions without them unless a caller passes its own ``event_callbacks``.

What the handlers would have said: crane_sc's QoS (crane_sc.interfaces) makes the subscriptions to measurement
topics a foreign driver publishes best-effort / volatile (compatible with every writer), every publisher reliable
/ volatile (compatible with every reader except a transient-local one) and its internal streams reliable on both
ends; a mismatch is still logged by the other end of the pair (ros2 topic echo, rclcpp and rclpy nodes with their
defaults), and a missing stream shows on /diagnostics as a stale input.
"""
from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node

__all__ = ["CraneNode", "RuntimeEvents", "log_events"]


def log_events(logger, events) -> bool:
    """Log a runtime's ``(level, text)`` events (level info, warn, warn_throttled - a warning at most once a second
    - or error); True if one was an error. One call site per severity: rclpy refuses a change of severity at one
    call site (it raises, inside the callback: a warning then an error would take the node down)."""
    error = False
    for level, text in events:
        if level == "error":
            logger.error(text)
            error = True
        elif level == "warn":
            logger.warn(text)
        elif level == "warn_throttled":
            logger.warn(text, throttle_duration_sec=1.0)
        else:
            logger.info(text)
    return error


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


class RuntimeEvents:
    """For a node whose policy lives in a ROS-free runtime (``self.runtime``: ``events``, a list of ``(level,
    text)``, and ``drain_events()``) and that publishes ``self.diag`` (crane_sc.nodes.diagnostics)."""

    def _events(self) -> bool:
        """Log what the runtime reported since the last call, once each; an error publishes /diagnostics at once
        (True then). Called after every input, so nothing is allocated when there is nothing to say."""
        if self.runtime.events and log_events(self.get_logger(), self.runtime.drain_events()):
            self.diag.publish()
            return True
        return False

    def _on_peer(self, watch, level: str, text: str) -> None:
        """DDS lost or found the peer of a watched topic (crane_sc.nodes.peers): logged, on /diagnostics at once
        (once: a window's statistics are reset by each publication)."""
        self.runtime.events.append((level, text))
        if not self._events():
            self.diag.publish()
