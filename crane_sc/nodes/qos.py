"""Translate the QoS intents of crane_sc.interfaces into rclpy QoSProfiles (the one place rclpy QoS is built)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..interfaces import QosIntent, topic

__all__ = ["qos_profile", "publisher_qos", "subscription_qos"]

_RELIABILITY = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}


def qos_profile(intent: QosIntent) -> QoSProfile:
    """Keep-last QoSProfile of ``intent``."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=intent.depth,
                      reliability=_RELIABILITY[intent.reliability], durability=_DURABILITY[intent.durability])


def publisher_qos(key: str) -> QoSProfile:
    """QoS a publisher of topic ``key`` (crane_sc.interfaces.TOPICS) uses."""
    return qos_profile(topic(key).pub_qos)


def subscription_qos(key: str) -> QoSProfile:
    """QoS a subscription to topic ``key`` uses."""
    return qos_profile(topic(key).sub_qos)
