"""rosbag2 recording (crane_bringup --bag) and what reads it back: rosbags, crane-sc plot, crane-sc identify."""
import json
import signal
import time

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from crane_sc.bringup import bag as bagmod
from crane_sc.bringup import graph
from crane_sc.cli.main import main as crane_sc
from crane_sc.core.params import Limits
from crane_sc.interfaces import TOPICS
from ros_harness import REPO, Process, bringup_cmd

#: the paper's trajectory 1 (10 s: 4 m travel, 3 m lowering: enough excitation to identify both drives), then
#: 1 s of settling; about 1150 periods in sim time
STEM = "graph_paper1_sc-lqr"


def _bringup(args, timeout_s=150.0):
    """crane_bringup to completion in its own process group (killed with its nodes on a timeout)."""
    p = Process(bringup_cmd(args), deadline_s=timeout_s + 10.0)
    code = p.wait(timeout_s)
    if code is None:
        code = p.stop(signal.SIGKILL)
    return code, p.output


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """One sim-time bringup run with --bag (the nodes in one process: the bag sees the same topics as with five, and
    it starts faster): (exit code, output, out dir, bag dir, result JSON, wall window)."""
    out = tmp_path_factory.mktemp("bagrun")
    bag = out / "bag"
    t0 = time.time_ns()
    code, text = _bringup(["--sim-time", "--trajectory", "paper1", "--settle", "1", "--out-dir", str(out), "--no-plot",
                           "--deadline", "120", "--bag", str(bag), "--one-process"])
    t1 = time.time_ns()
    res = json.loads((out / f"{STEM}.json").read_text()) if code == 0 else None
    return code, text, out, bag, res, (t0, t1)


def _ok(recorded):
    code, text, *_ = recorded
    assert code == 0, text
    return recorded


def test_bag_holds_every_crane_topic_with_jazzy_types(recorded):
    _, text, out, bag, res, (t0, t1) = _ok(recorded)
    assert "wrote bag" in text
    info = bagmod.bag_info(bag)
    # every topic of the interface contract (sim time: /clock too), with its ROS type
    assert info.keys() == {t.name for t in TOPICS.values()}
    assert all(info[t.name][0] == t.msg_type for t in TOPICS.values())
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    qos = {m["topic_metadata"]["name"]: m["topic_metadata"]["offered_qos_profiles"][0]
           for m in meta["topics_with_message_count"]}
    assert qos["/crane/plan_status"]["durability"] == "transient_local"   # a replay latches it like the generator
    # the crane_sim step count over the plan (its own counter) bounds every 100 Hz stream: the bag subscribes before
    # the nodes start, with a 200-deep reliable queue, so it loses nothing once matched - up to the last steps at
    # shutdown, which crane_sim counts but the bag, stopped first, may not hold (measured on a loaded machine:
    # 1131-1133 messages per stream for 1134 steps)
    steps = res["metrics"]["node_counters"]["crane_sim"]["steps"]
    assert steps >= 1000, steps
    n = {k: info[TOPICS[k].name][1] for k in ("joint_states", "true_state", "rope_force", "state_estimate",
                                                 "commands", "reference", "feedforward", "clock")}
    assert min(n.values()) >= steps - 5, (n, steps)
    # one step publishes /rope_force, truth and /joint_states together, stamped alike: from the step all three
    # were matched (discovery matches each subscription at its own time, tens of ms apart on a loaded machine) to
    # the last step all three hold, the bag has the same stamps on each
    names = [TOPICS[k].name for k in ("joint_states", "true_state", "rope_force")]
    stamps = {name: [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in rows]
              for name, rows in bagmod.read_bag(bag, names).items()}
    lo, hi = max(v[0] for v in stamps.values()), min(v[-1] for v in stamps.values())
    common = [[t for t in v if lo <= t <= hi] for v in stamps.values()]
    assert len(common[0]) >= steps - 10 and all(c == common[0] for c in common), \
        {k: (len(v), v[0], v[-1]) for k, v in stamps.items()}
    assert info["/crane/plan_status"][1] >= 2 and info["/crane/trajectory_request"][1] == 1   # accepted, finished
    assert info["/diagnostics"][1] > 0 and info["/crane/goal"][1] == 0
    # bag times are the DDS publish times of the run (system clock), in order after the reader's sort
    with Reader(bag) as r:
        assert t0 <= r.start_time and r.end_time <= t1


def test_bag_type_hashes_are_what_jazzy_nodes_announce(recorded):
    """The message definitions in the bag are the real ROS 2 Jazzy types: their RIHS01 hashes equal the hashes
    rclpy (Jazzy) publishers announce on the graph, which is what ros2 bag play and Foxglove match."""
    _, _, _, bag, *_ = _ok(recorded)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    stored = {m["topic_metadata"]["type"]: m["topic_metadata"]["type_description_hash"]
              for m in meta["topics_with_message_count"]}
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("hash_probe", context=ctx)
    try:
        announced = {}
        for i, msg_type in enumerate(sorted(stored)):
            name = f"/hash_probe_{i}"
            node.create_publisher(bagmod._message_class(msg_type), name, 1)
            announced[msg_type] = str(node.get_publishers_info_by_topic(name)[0].topic_type_hash)
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    assert announced == stored


def test_every_message_deserializes_with_the_rosbags_typestore(recorded):
    """What a tool without ROS (Foxglove, PlotJuggler via the stored definitions) does: decode every message."""
    _, _, _, bag, *_ = _ok(recorded)
    store = bagmod._typestore()
    names = {}
    with Reader(bag) as r:
        n = 0
        for conn, _, data in r.messages():
            msg = store.deserialize_cdr(data, conn.msgtype)
            n += 1
            if conn.topic in ("/joint_states", "/crane_sim/true_state", "/crane/state_estimate"):
                names.setdefault(conn.topic, list(msg.name))
            if conn.topic == "/crane/feedforward":
                names.setdefault(conn.topic, list(msg.joint_names))
    assert n == sum(c for _, c in bagmod.bag_info(bag).values())
    assert names == {"/joint_states": ["trolley", "hoist"], "/crane_sim/true_state": ["trolley", "hoist", "swing"],
                     "/crane/state_estimate": ["trolley", "hoist", "swing"],
                     "/crane/feedforward": ["trolley", "hoist", "swing"]}


def test_the_bag_replays_the_live_evaluation_exactly(recorded):
    """run_from_bag feeds the bag's messages into the bringup's own evaluation: the run equals the bringup's CSV
    (written from the live recording) on every common row, to the CSV's 10 significant digits."""
    _, _, out, bag, res, _ = _ok(recorded)
    run, metrics, rec = bagmod.run_from_bag(bag)
    assert not rec.truth_is_estimate
    csv_rows = np.loadtxt(out / f"{STEM}.csv", delimiter=",", skiprows=1)
    index = {round(t, 6): i for i, t in enumerate(run.t)}
    common = [(index[round(r[0], 6)], r) for r in csv_rows if round(r[0], 6) in index]
    assert len(common) == len(csv_rows) >= 1000
    bag_rows = np.array([np.concatenate([[run.t[i]], run.z_d[i], run.z[i], run.y[i], run.v[i], run.y_hat[i],
                                         run.u[i], run.u_d[i]]) for i, _ in common])
    live = np.array([r for _, r in common])
    rel = np.abs(bag_rows - live) / np.maximum(1.0, np.abs(live))
    assert np.nanmax(rel) < 1e-9, np.nanmax(rel, axis=0)   # %.10g rounding: 5e-10
    assert abs(metrics["max_load_error_m"] - res["metrics"]["max_load_error_m"]) < 1e-4


def test_crane_sc_plot_reads_the_bag(recorded, tmp_path, capsys):
    _, _, out, bag, *_ = _ok(recorded)
    png = tmp_path / "bag.png"
    assert crane_sc(["plot", str(bag), str(out / f"{STEM}.csv"), "--out", str(png)]) == 0
    assert png.stat().st_size > 20000
    assert "load error along the path: max" in capsys.readouterr().out


def test_the_bag_holds_the_crane_markers_and_crane_sc_scene_draws_them(recorded, tmp_path, capsys):
    """Issue 14: crane_markers runs with --bag; its /crane/markers show the crane in the view frame through the
    run (5 Hz), the planned path of paper1 is latched once, and crane-sc scene draws the recorded markers."""
    _, _, _, bag, res, _ = _ok(recorded)
    rows = bagmod.read_bag(bag, (TOPICS["markers"].name, TOPICS["planned_path"].name))
    markers, paths = rows[TOPICS["markers"].name], rows[TOPICS["planned_path"].name]
    stamp = [arr.markers[0].header.stamp.sec + 1e-9 * arr.markers[0].header.stamp.nanosec for _, arr in markers]
    span = stamp[-1] - stamp[0]   # sim time (the run goes faster than real time)
    assert span > 10.0 and len(markers) >= 4.0 * span, (len(markers), span)   # 5 Hz of the node clock
    drawn = {m.ns for _, arr in markers[len(markers) // 2:] for m in arr.markers if m.action == 0}
    assert {"rail", "end_stops", "trolley", "rope", "load", "load_true", "load_desired", "planned_path"} <= drawn
    assert len(paths) == 1 and len(paths[0][1].poses) > 50 and paths[0][1].header.frame_id == "crane"
    end = paths[0][1].poses[-1].pose.position
    assert abs(end.x - 11.0) < 1e-6 and abs(end.z + 7.0) < 1e-6   # paper1 ends at (11, 7) m, z down
    png = tmp_path / "scene.png"
    assert crane_sc(["scene", str(bag), "--at", "1", "5", "--out", str(png)]) == 0
    assert png.stat().st_size > 20000 and str(png) in capsys.readouterr().out
    assert crane_sc(["scene", str(bag), "--at", "999", "--out", str(png)]) == 2
    assert "after the last /crane/markers" in capsys.readouterr().err


def test_a_bag_is_judged_against_the_limits_of_its_run(recorded, tmp_path, capsys):
    """The bringup stores the run's limits.* in the bag (LIMITS_FILE); plot and run_from_bag judge violations
    against them, or against an explicit --params-file (a bag recorded on another crane)."""
    _, _, _, bag, *_ = _ok(recorded)
    lim, source = bagmod.bag_limits(bag)
    assert source == str(bag / bagmod.LIMITS_FILE) and lim == Limits()   # the shipped config = the defaults
    _, metrics, _ = bagmod.run_from_bag(bag)
    assert not metrics["limit_violations"]
    tight = tmp_path / "tight.yaml"   # paper1 drives the trolley at up to 0.8 m/s
    tight.write_text('"/**":\n  ros__parameters:\n    limits:\n      ds_max: 0.5\n')
    _, metrics, rec = bagmod.run_from_bag(bag, tight)
    assert rec.limits_source == str(tight) and metrics["limit_violations"], metrics
    assert crane_sc(["plot", str(bag), "--params-file", str(tight), "--out", str(tmp_path / "t.png")]) == 0
    assert f"limits of {tight}" in capsys.readouterr().out
    assert crane_sc(["plot", str(bag), "--params-file", str(tmp_path / "missing.yaml")]) == 2
    bad = tmp_path / "bad.yaml"
    bad.write_text("limits: [unclosed\n")
    with pytest.raises(bagmod.BagError, match="cannot read the params file"):
        bagmod.bag_limits(bag, bad)


def test_a_bag_without_the_simulator_truth_is_plotted_from_the_estimate(recorded, tmp_path):
    """A real crane has no /crane_sim/true_state: the estimate stands in for the actual state."""
    _, _, _, bag, *_ = _ok(recorded)
    real = tmp_path / "real"
    with Reader(bag) as r, Writer(real, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=bagmod._typestore())
                 for c in r.connections if c.topic != "/crane_sim/true_state"}
        for c, t, data in r.messages():
            if c.id in conns:
                w.write(conns[c.id], t, data)
    run, _, rec = bagmod.run_from_bag(real)
    assert rec.truth_is_estimate and len(run.t) >= 1000
    assert np.array_equal(run.y, run.y_hat)
    assert crane_sc(["plot", str(real), "--out", str(tmp_path / "real.png")]) == 0


@pytest.mark.parametrize("joint, tau", [("trolley", 0.03), ("hoist", 0.02)])
def test_identify_fits_the_simulated_drives_from_the_bag(recorded, joint, tau, capsys):
    """The commands of the run excite the drives; crane_sim's drives have tau_s = 30 ms, tau_l = 20 ms (Table 1)
    and no dead time. Measured on this run: 29.9 +/- 0.35 ms and 20.5 +/- 0.36 ms (1 sigma), dead time 0 (on its
    bound). Bounds: 15 % of tau (8 sigma); a command aligned one period off shows as a dead time of 10 ms (bound
    3 ms). (A 3.6 s line to (14, 5) m was too little hoisting: tau_l 17 +/- 3.2 ms.)"""
    _, _, _, bag, *_ = _ok(recorded)
    assert crane_sc(["identify", str(bag), "--joint", joint, "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)
    assert abs(fit["tau"] - tau) < 0.15 * tau and fit["dead_time"] < 3e-3, fit


# --------------------------------------------------------------------------------- in-process recorder
def test_bag_recorder_writes_what_was_published_in_order(tmp_path):
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    ex = SingleThreadedExecutor(context=ctx)
    node = Node("bag_probe", context=ctx)
    ex.add_node(node)
    try:
        specs = (TOPICS["joint_states"], TOPICS["plan_status"])
        rec = bagmod.BagRecorder(tmp_path / "b", specs, node=node)
        with pytest.raises(bagmod.BagError, match="exists"):
            bagmod.BagRecorder(tmp_path / "b", specs, node=node)
        js = node.create_publisher(JointState, "/joint_states", 10)
        st = node.create_publisher(String, "/crane/plan_status",
                                   QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        st.publish(String(data="accepted 1: latched before the bag matched"))
        deadline = time.monotonic() + 10.0
        while (js.get_subscription_count() == 0 or st.get_subscription_count() == 0) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.01)
        for k in range(50):
            m = JointState(name=["trolley", "hoist"], position=[0.01 * k, 3.0], velocity=[0.0, 0.0])
            m.header.stamp.sec, m.header.stamp.nanosec = 1, 10_000_000 * k
            js.publish(m)
            ex.spin_once(timeout_sec=0.0)
        while sum(rec.counts.values()) < 51 and time.monotonic() < deadline:   # taken, queued and written
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.shutdown(timeout_sec=1.0)
        counts = rec.close()
        node.destroy_node()
        ctx.try_shutdown()
    assert counts == {"/joint_states": 50, "/crane/plan_status": 1} and rec.error is None
    got = bagmod.read_bag(tmp_path / "b", {"/joint_states", "/crane/plan_status"})
    assert [m.position[0] for _, m in got["/joint_states"]] == pytest.approx([0.01 * k for k in range(50)])
    assert got["/crane/plan_status"][0][1].data.startswith("accepted 1")
    stamps = [t for t, _ in got["/joint_states"]]
    assert stamps == sorted(stamps) and stamps[0] > 1.6e18   # DDS source times (system clock, ns)


def test_bringup_refuses_an_existing_bag_directory_before_starting_anything(tmp_path, capsys):
    assert graph.main(["--sim-time", "--bag", str(tmp_path), "--out-dir", str(tmp_path / "o")]) == 1
    assert "exists" in capsys.readouterr().out and not (tmp_path / "o").exists()


def _step_module():
    """docs/step_response.py (a script of the guide, not a package module)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("step_response", REPO / "docs" / "step_response.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_identify_a_drive_step_recorded_at_the_driver(ros, tmp_path, capsys):
    """The guide's procedure (docs/real_crane.md, section 5): docs/step_response.py commands a velocity step straight
    to the driver, the bag records /joint_states and the commands, crane-sc identify fits. crane_sim (sim time,
    lockstep, lab sensor noise) with tau_s = 150 ms stands in for the crane; the step publisher follows /clock, so
    the command of row k is held over [t_k, t_k+1) (no dead time). Measured: tau = 149.9 +/- 0.8 ms, dead time
    0.05 ms. Bounds: tau within 10 %, dead time below 3 ms (a command one period off: 10 ms)."""
    from crane_sim.node import CraneSimNode
    from rclpy.parameter import Parameter

    step = _step_module()
    sim = ros.add(CraneSimNode, **{"sim_time.publish_clock": True, "crane.tau_s": 0.15})
    rec = bagmod.BagRecorder(tmp_path / "step", (TOPICS["joint_states"], TOPICS["commands"]), node=ros.helper)
    pub = step.StepPublisher("trolley", 0.2, 0.5, 1.5, 1.5, 100.0, context=ros.context,
                             parameter_overrides=[Parameter("use_sim_time", value=True)])
    ros.adopt(pub)
    try:
        assert ros.wait_for(lambda: pub.done, timeout=60.0)
    finally:
        for n in (pub, sim):
            ros.remove(n)
        counts = rec.close()
    assert counts["/joint_states"] >= 350 and rec.error is None, counts
    assert crane_sc(["identify", str(tmp_path / "step"), "--joint", "trolley", "--json"]) == 0
    fit = json.loads(capsys.readouterr().out)
    assert abs(fit["tau"] - 0.15) < 0.015 and fit["dead_time"] < 3e-3, fit


def test_step_publisher_profile_and_refusals(ros):
    step = _step_module()
    pub = step.StepPublisher("hoist", -0.05, 1.0, 2.0, 1.0, 100.0, context=ros.context)
    try:
        assert [pub.command(t) for t in (0.0, 0.999, 1.0, 2.999, 3.0, 4.0)] == \
            [[0.0, 0.0]] * 2 + [[0.0, -0.05]] * 2 + [[0.0, 0.0]] * 2
    finally:
        pub.destroy_node()
    for bad in (dict(joint="swing"), dict(step=0.6), dict(hold=-1.0), dict(rate=0.0)):
        kw = dict(joint="trolley", step=0.05, before=1.0, hold=1.0, after=1.0, rate=100.0, context=ros.context)
        kw.update(bad)
        with pytest.raises(ValueError):
            step.StepPublisher(**kw)
