"""The operator on the control host for test_two_hosts (started there with ``ip netns exec``; no ros2 CLI).

Enables the controller, sends paper1 and prints ``AT_SPEED <wall s>`` once the trolley runs at 0.5 m/s (the test
then cuts the link). After the plan's outcome (failed at once when the controller stops) and 3 s of the truth
after the link came back it recovers the way docs/deployment.md tells a user: ``~/resync`` on
trajectory_generator polled every 0.25 s, ``~/damp`` on feedback_controller once while the resync is refused for
the swing, then ``~/enable`` and a new goal, and waits for it to finish. Meanwhile it records the true drive speeds
(crane_sim's /crane_sim/true_state, across the link) and prints one ``RESULT {json}`` line: the largest drive speed
from 0.3 s after the truth came back until the operator's first call, the recovery's replies and the goal's outcome.
Exit 0 when the goal finished, 1 otherwise. With a path argument it also writes the run as a CSV with the
bringup's columns (crane_sc.bringup.report; t from the plan's start, the truth, the estimate and the command in
force at each true sample; the columns it cannot know are NaN) for docs/partition_plot.py, and prints
``PLAN_START <wall s>``.
"""
from __future__ import annotations

import json
import math
import re
import sys
import time

import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from std_msgs.msg import Float64MultiArray

from crane_sc.bringup.report import write_csv
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from two_host_observer import DiagLog

GOAL = (14.0, 5.0)   # m, load x and z (down): back towards the start, reachable from where a cut stops paper1


def main() -> int:
    rclpy.init()
    node = rclpy.create_node("two_host_operator")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    status, truth, speed = [], [], [0.0]
    rows, est, cmd = [], [math.nan] * 3, [math.nan] * 2   # the CSV's rows; the latest estimate and command

    def on_truth(m):
        now = time.time()
        truth.append((now, abs(m.velocity[0]), abs(m.velocity[1])))
        rows.append([now] + [math.nan] * 4 + list(m.position[:3]) + list(m.velocity[:3]) + est + cmd
                    + [math.nan] * 2)

    def on_estimate(m):
        speed[0] = abs(m.velocity[0])
        est[:] = list(m.position[:3])

    node.create_subscription(String, "/crane/plan_status", lambda m: status.append(m.data),
                             subscription_qos("plan_status"))
    node.create_subscription(JointState, "/crane_sim/true_state", on_truth, subscription_qos("true_state"))
    node.create_subscription(JointState, "/crane/state_estimate", on_estimate, subscription_qos("state_estimate"))
    node.create_subscription(Float64MultiArray, "/velocity_controller/commands",
                             lambda m: cmd.__setitem__(slice(None), list(m.data[:2])), subscription_qos("commands"))
    request = node.create_publisher(String, "/crane/trajectory_request", publisher_qos("trajectory_request"))
    goal = node.create_publisher(PointStamped, "/crane/goal", publisher_qos("goal"))
    enable = node.create_client(SetBool, "/feedback_controller/enable")
    damp = node.create_client(Trigger, "/feedback_controller/damp")
    resync = node.create_client(Trigger, "/trajectory_generator/resync")
    diag = DiagLog(node)

    def spin_until(pred, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise TimeoutError(what)
            ex.spin_once(timeout_sec=0.01)

    def wait(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)

    def call(client, req):
        spin_until(client.service_is_ready, 20.0, f"service {client.srv_name}")
        fut = client.call_async(req)
        spin_until(fut.done, 10.0, f"reply of {client.srv_name}")
        return fut.result()

    def outcome(n0: int):
        return next((s for s in status[n0:] if s.startswith(("finished", "failed", "refused"))), None)

    result = {}
    try:
        spin_until(lambda: request.get_subscription_count() > 0 and len(truth) > 0, 30.0, "discovery")
        end = time.monotonic() + 30.0
        while not call(enable, SetBool.Request(data=True)).success:   # the estimate converges meanwhile
            if time.monotonic() > end:
                raise TimeoutError("enable")
            wait(0.2)
        n0 = len(status)
        request.publish(String(data="paper1"))
        spin_until(lambda: speed[0] > 0.5, 30.0, "the trolley at speed")
        print(f"AT_SPEED {time.time():.3f}", flush=True)
        spin_until(lambda: outcome(n0) is not None, 60.0, "the end of paper1")
        result["paper1"] = outcome(n0)   # (failed at once when the controller stops: the cut may still last)

        def returned():
            """The truth's return after the cut: the first sample after a gap of more than 0.5 s."""
            t = [r[0] for r in truth]
            return next((t[i] for i in range(1, len(t)) if t[i] - t[i - 1] > 0.5), None)

        # 3 s of the truth after the link came back, before anything is called: the crane must not move by itself
        spin_until(lambda: returned() is not None and time.time() - returned() > 3.0, 30.0, "the truth back")
        back = returned()
        t_call = time.time()
        result["truth_back_s_before_recovery"] = None if back is None else t_call - back
        after = [max(r[1], r[2]) for r in truth if back is not None and back + 0.3 <= r[0] <= t_call]
        result["max_drive_speed_after_return"] = max(after) if after else None
        replies, damped, end = [], False, time.monotonic() + 60.0
        while True:
            r = call(resync, Trigger.Request())
            if r.success:
                break
            replies.append(r.message)
            if not damped:
                d = call(damp, Trigger.Request())
                replies.append(f"damp: {d.success}: {d.message}")
                damped = d.success
            if time.monotonic() > end:
                raise TimeoutError(f"resync refused for 60 s: {replies[-1]}")
            wait(0.25)
        result["recovery"] = replies[:3] + [f"resync: {r.message}"]
        # the true swing over the last 5 s before the resync held the reference: what the estimate called rest
        t_resync = time.time()
        phis = [abs(row[7]) for row in rows if t_resync - 5.0 <= row[0] <= t_resync]
        result["true_swing_at_resync_deg"] = math.degrees(max(phis)) if phis else None
        end = time.monotonic() + 10.0   # the feedforward restarts from the held reference first
        while not (e := call(enable, SetBool.Request(data=True))).success and time.monotonic() < end:
            wait(0.1)
        result["enable"] = e.message
        n1 = len(status)
        msg = PointStamped()
        msg.point.x, msg.point.z = GOAL
        goal.publish(msg)
        spin_until(lambda: outcome(n1) is not None, 60.0, "the goal to finish")
        result["goal"] = outcome(n1)
    except TimeoutError as exc:
        result["timeout"] = str(exc)
    result.update(diag.as_dict())
    start = next((float(m.group(1)) for m in map(re.compile(r"starts at t = (\d+\.\d+) s").search, status) if m),
                 None)
    if len(sys.argv) > 1 and start is not None:
        print(f"PLAN_START {start:.3f}", flush=True)
        write_csv(sys.argv[1], [(r[0] - start, *r[1:]) for r in rows])
    print("RESULT " + json.dumps(result), flush=True)
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0 if str(result.get("goal", "")).startswith("finished") else 1


if __name__ == "__main__":
    sys.exit(main())
