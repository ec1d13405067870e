"""What the driver host sees, for test_two_hosts (started there with ``ip netns exec``): crane_sim's true state and
every node's /diagnostics, until SIGTERM, then written to the JSON file given as the argument.

``truth``: rows [wall s, s, l, phi, ds, dl] of /crane_sim/true_state; ``diagnostics``: the latest key-values of each
node's status; ``messages``: each distinct (node, level, message) of a status that was not OK, in order of arrival.
DiagLog is also the operator's (two_host_operator.py).
"""
from __future__ import annotations

import json
import signal
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from crane_sc.nodes.qos import subscription_qos


class DiagLog:
    """/diagnostics as the tests read it: the latest values per node, and the distinct non-OK statuses."""

    def __init__(self, node):
        self.values, self.messages = {}, []
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on, subscription_qos("diagnostics"))

    def _on(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            name = st.name.split("/")[-1]
            self.values[name] = {kv.key: kv.value for kv in st.values}
            entry = [name, int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level),
                     st.message]
            if entry[1] != 0 and entry not in self.messages:
                self.messages.append(entry)

    def as_dict(self) -> dict:
        return {"diagnostics": self.values, "messages": self.messages}


def main() -> int:
    out = sys.argv[1]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)   # (rclpy's own would take SIGTERM)
    node = rclpy.create_node("two_host_observer")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    truth = []
    node.create_subscription(JointState, "/crane_sim/true_state",
                             lambda m: truth.append([time.time(), *m.position[:3], *m.velocity[:2]]),
                             subscription_qos("true_state"))
    diag = DiagLog(node)
    print("OBSERVING", flush=True)
    while not stop.is_set():
        ex.spin_once(timeout_sec=0.05)
    with open(out, "w") as f:
        json.dump({"truth": truth, **diag.as_dict()}, f)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
