"""The graph on two hosts (issue 13): crane_sim on the driver host, the control graph on the other, real time, over
a veth link between two network namespaces (two_hosts.TwoHosts), discovery as docs/deployment.md tells a user.

crane_bringup runs on the control host with ``--without crane_sim``, exactly as next to a real driver: it starts the
graph, enables the controller, sends paper1, records (the true state crosses the link from crane_sim) and judges
the run. Faults are made on the link: packet loss each way and a partition (two_hosts: nftables rules).
"""
from __future__ import annotations

import json
import re
import sys
import time

import numpy as np
import pytest
import yaml

from crane_sc.bringup.processes import params_file
from crane_sc.nodes.parameters import file_values
from crane_sc.bringup.report import read_csv
from ros_harness import REPO, bringup_cmd
from test_one_process import _graph_cmd
from two_hosts import TwoHosts, unavailable

_WHY = unavailable()
pytestmark = pytest.mark.skipif(_WHY is not None, reason=_WHY or "")

#: the start line of crane_bringup: "... starts at t = 1797909925.999 s ..." (real time: system clock)
_START = r"starts at t = (\d+\.\d+) s"
#: crane_sim's watchdog line, "[WARN] [1797909930.133905378] [crane_sim]: no valid command for 0.105 s: ..."
_DRIVER_STOP = r"\[(\d+\.\d+)\] \[crane_sim\]: no valid command for"
#: the controller's first stop line, "[ERROR] [1797918253.898] [feedback_controller]: stopping: watchdog: state ..."
_CONTROLLER_STOP = r"\[(\d+\.\d+)\] \[feedback_controller\]: stopp(?:ing|ed): (.*)"
#: the controller's line when a stop has ended (the ramp or the swing-aware stop plan at zero)
_CONTROLLER_STOPPED = r"\[(\d+\.\d+)\] \[feedback_controller\]: stopped: "


#: a driver that re-arms only on a zero command after its watchdog stopped the drives, and the estimator's model of
#: it (docs/deployment.md: what the partition tests need of a driver)
REARM = ["-p", "driver.rearm_on_zero:=true"]


def _driver(hosts: TwoHosts, *ros_args, static_peers: bool = False):
    cmd = [sys.executable, "-m", "crane_sim.node", "--ros-args", "--params-file", str(params_file()), *ros_args]
    return hosts.spawn("driver", cmd, deadline_s=120.0, cwd=REPO, static_peers=static_peers)


def _bringup(hosts: TwoHosts, out, *args, static_peers: bool = False):
    cmd = bringup_cmd(["--without", "crane_sim", "--trajectory", "paper1", "--no-plot", "--out-dir", str(out),
                       "--deadline", "90", "--settle", "1", *args])
    return hosts.spawn("control", cmd, deadline_s=110.0, cwd=REPO, static_peers=static_peers)


def _result(out) -> dict:
    return json.loads((out / "graph_paper1_sc-lqr.json").read_text())


def _csv(out) -> dict:
    """The recorded run (columns t from the plan's start, s, l, phi, ds, dl, dphi, u_s, u_l ...)."""
    return read_csv(out / "graph_paper1_sc-lqr.csv")


def test_paper1_across_two_hosts_tracks_as_on_one_host_also_with_one_percent_loss(tmp_path):
    """Paper trajectory 1 with the five processes on the control host (as the issue found it: one watchdog trip at
    1 % loss stopped the crane part way), discovery by static peers (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST,
    ROS_STATIC_PEERS = the other host; SUBNET in the other tests: both ways docs/deployment.md gives), 1 % of the
    packets dropped each way from the plan's start: within the bound of the one-host graph, and DDS's watch never
    takes the lossy link for a lost peer. (One process on the control host: the bad-network and killed-host
    tests.)"""
    if TwoHosts.nft_missing():
        pytest.skip(TwoHosts.nft_missing())
    with TwoHosts() as hosts:
        sim = _driver(hosts, static_peers=True)
        run = _bringup(hosts, tmp_path, static_peers=True)
        assert run.wait_line(_START, 40.0), run.output
        hosts.loss(1)
        code = run.wait(110.0)
        res, dropped = _result(tmp_path), hosts.dropped()
        m, c = res["metrics"], res["metrics"]["node_counters"]
        print(f"\ntwo hosts, paper1, 1 % loss each way ({dropped} packets dropped): max "
              f"{1e3 * m['max_load_error_m']:.2f} mm, RMS {1e3 * m['rms_load_error_m']:.2f} mm; node counters {c}")
        assert code == 0 and res["ok"], run.output[-3000:] + sim.output[-2000:]
        assert min(dropped.values()) > 10, dropped   # the loss was real, both ways
        # the bound of the one-host graph (test_graph)
        assert m["max_load_error_m"] < 5e-3 and m["rms_load_error_m"] < 2.5e-3, m
        assert c["swing_estimator"]["joint_states DDS liveliness lost"] == 0, c
        assert c["crane_sim"]["commands DDS liveliness lost"] == 0, c


#: bursts of the bad network test: (s after the plan's start, length in s)
_BURSTS = ((2.0, 0.05), (3.5, 0.10), (5.0, 0.20))


def test_a_bad_network_tracks_or_stops_safely_and_never_moves_the_crane_by_itself(tmp_path):
    """10 % of the UDP packets dropped each way for the whole run, and three bursts in which every packet is dropped
    (50, 100, 200 ms, at speed), the default driver (no re-arm). Each burst is ridden through (tracking within the
    bound) or ends in a safe stop: the driver's watchdog brakes, the controller's stops with its reason, the commands
    stay within the limits, and once stopped the crane stays stopped (nothing sent blind moves it when the link comes
    back). Found before: the controller's blind stop plan and ramp moved the crane the driver had stopped again when
    the link came back (up to 0.66 m/s), and the damped hold drove the trolley to 1.6 m/s on the re-initialised
    filter's phantom swing (its predictions had used commands the drives never got)."""
    with TwoHosts() as hosts:
        sim = _driver(hosts)
        # (a stop fails the plan at once: the bringup records the stop to its end and 3 s more)
        run = _bringup(hosts, tmp_path, "--one-process", "--settle", "3")
        m = run.wait_line(_START, 40.0)
        assert m, run.output
        # the loss from the plan's start on: under 10 % loss DDS's endpoint discovery can miss an announcement and
        # repeat it only with the next heartbeat, and the driver then took the controller's commands only 1.1 s
        # into the motion (seen once in six runs; docs/deployment.md)
        hosts.loss(10)
        t_start = float(m.group(1))
        bursts = []
        for at, length in _BURSTS:
            time.sleep(max(0.0, t_start + at - time.time()))
            t0 = time.time()
            hosts.cut(True)
            time.sleep(length)
            hosts.cut(False)
            bursts.append((t0 - t_start, time.time() - t_start))
        code = run.wait(110.0)
        d, dropped = _csv(tmp_path), hosts.dropped()
        err = np.hypot(d["z_x"] - d["zd_x"], d["z_z"] - d["zd_z"])
        stops = [float(x) - t_start for x in re.findall(_DRIVER_STOP, sim.output)]
        log = (tmp_path / "logs" / "crane_graph.log").read_text()
        halt = re.search(_CONTROLLER_STOP, log)
        t_halt = float(halt.group(1)) - t_start if halt else None
        # the stop ended (a swing-aware stop plan that was not abandoned runs for seconds)
        t_ended = max((float(x) - t_start for x in re.findall(_CONTROLLER_STOPPED, log)), default=None)
        # the burst the controller stopped in (its watchdog trips within 0.3 s of the burst's end)
        burst = next((i for i, (b0, b1) in enumerate(bursts) if t_halt is not None and b0 <= t_halt <= b1 + 0.3),
                     None)
        before = d["t"] < (bursts[burst][0] if burst is not None else np.inf)
        # from 1 s after that burst and the end of the stop: the drives braked by then
        after = d["t"] > (max(bursts[burst][1], t_ended or 0.0) + 1.0 if burst is not None else np.inf)
        moving = max(np.abs(d["ds"][after]).max(), np.abs(d["dl"][after]).max()) if after.any() else 0.0
        u_max = (np.abs(d["u_s"]).max(), np.abs(d["u_l"]).max())
        lim = _limits()
        rise, t_brake = 0.0, None
        if burst is not None:
            t_brake = min((x for x in stops if bursts[burst][0] <= x <= bursts[burst][1] + 0.3), default=None)
        if t_brake is not None:
            w = (d["t"] >= t_brake) & (d["t"] <= bursts[burst][1] + 0.1)   # until 10 periods after the return
            rise = max(float((np.abs(d[k][w]) - np.minimum.accumulate(np.abs(d[k][w]))).max()) for k in ("ds", "dl"))
        print(f"\nbad network: 10 % loss each way ({dropped} packets dropped) and bursts "
              + ", ".join(f"{b0:.2f}-{b1:.2f} s" for b0, b1 in bursts) + ": driver watchdog stops at "
              f"{[round(x, 2) for x in stops]} s; "
              + (f"the controller stopped at {t_halt:.2f} s (burst {burst})" if halt else "tracked to the end")
              + f"; load error max {1e3 * err[before].max():.2f} mm before; commands max {u_max[0]:.3f}, "
              f"{u_max[1]:.3f} m/s; drives from 1 s after that burst and the stop at most {moving:.2e} m/s, from the "
              f"driver's stop "
              f"at most {rise:.3f} m/s above their slowest; bringup exit {code}"
              f"\nfigure: python docs/partition_plot.py {tmp_path / 'graph_paper1_sc-lqr.csv'} "
              + " ".join(f"--cut {b0:.2f} {b1:.2f}" for b0, b1 in bursts))
        assert min(dropped.values()) > 50, dropped
        assert err[before].max() < 15e-3, err[before].max()
        if halt is None:
            assert code == 0, run.output[-3000:] + sim.output[-2000:]
        else:
            # in a burst, with its reason, and the crane stays where the driver stopped it
            assert code == 1 and burst is not None and "watchdog" in halt.group(2), (stops, bursts, halt.group(0))
            # at rest; after a swing-aware stop that went on as planned the damped hold may still take the last
            # of the swing out (measured: 0.005 m/s 1 s after), never after one it abandoned
            held = "drives not following" not in log
            assert after.sum() > 100 and moving < (0.02 if held else 2e-3), (after.sum(), moving, held)
            # from the driver's watchdog stop on, no drive speeds up by more than the controller's tolerance for
            # drives that follow its commands (2 tau a + 2 % of the top speed: 0.24 m/s on the lab crane): within
            # it the estimates that come back show the stop plan being followed, and it goes on (measured 0.01 -
            # 0.20 m/s); beyond it the plan is abandoned for the ramp from the drives' speed. Before, the filter
            # gated 100 ms of samples after the burst while the blind plan reached the drives (0.35 m/s)
            assert rise < 0.24, (rise, t_brake)
        assert u_max[0] <= lim["limits.ds_max"] + 1e-9 and u_max[1] <= lim["limits.dl_max"] + 1e-9, u_max


def _limits() -> dict:
    """The shipped operating limits (config/crane_sc.yaml, as the nodes read them)."""
    return file_values(yaml.safe_load(params_file().read_text()), "feedback_controller")


def test_a_killed_controller_host_stops_the_crane_as_a_cut_link_does(tmp_path):
    """Every process on the control host killed at once at speed (the host crashed): the driver's watchdog brakes
    the drives within their acceleration limit to rest, and DDS tells the driver that the controller is lost.
    (Found: differencing the truth by its stamps read 3.08-3.15 m/s^2 against the limit of 3; per plant step it is
    the limit.)"""
    with TwoHosts() as hosts:
        sim = _driver(hosts)
        obs = hosts.spawn("driver", [sys.executable, str(REPO / "test" / "two_host_observer.py"),
                                     str(tmp_path / "observed.json")], deadline_s=100.0, cwd=REPO)
        assert obs.wait_output("OBSERVING", 30.0), obs.output
        run = _bringup(hosts, tmp_path, "--one-process")
        m = run.wait_line(_START, 40.0)
        assert m, run.output
        t_start = float(m.group(1))
        time.sleep(max(0.0, t_start + 4.0 - time.time()))   # at speed
        t_kill = time.time()
        assert hosts.kill("control")
        time.sleep(2.5)
        obs.stop()
        seen = json.loads((tmp_path / "observed.json").read_text())
        truth = np.array(seen["truth"])   # stamp, s, l, phi, ds, dl
        t, ds, dl = truth[:, 0], truth[:, 4], truth[:, 5]
        stop = re.search(_DRIVER_STOP, sim.output)
        at_kill = np.abs(ds[np.searchsorted(t, t_kill)])
        moving = (np.abs(ds) > 2e-3) | (np.abs(dl) > 2e-3)
        rest = t[np.nonzero(moving)[0][-1] + 1] - t_kill
        lim = _limits()
        # per plant step: the truth comes once per step of dt, its stamps on the step grid up to the timer's phase
        # learning (a stamp difference of 9.5 ms for one step would read as 5 % more deceleration)
        dt = 1.0 / lim["rate_hz"]
        acc = (np.abs(np.diff(ds)) / (np.maximum(np.round(np.diff(t) / dt), 1.0) * dt))[t[1:] > t_kill]
        sim_diag = seen["diagnostics"].get("crane_sim", {})
        lost = [msg for node, level, msg in seen["messages"] if node == "crane_sim" and "controller is lost" in msg]
        print(f"\nkilled control host at {t_kill - t_start:.2f} s ({at_kill:.2f} m/s): driver stop "
              f"{float(stop.group(1)) - t_kill if stop else float('nan'):.3f} s after, at rest {rest:.3f} s after, "
              f"largest deceleration {acc.max():.2f} m/s^2; crane_sim DDS: "
              f"{ {k: v for k, v in sim_diag.items() if 'DDS' in k} }, {lost[:1]}")
        assert at_kill > 0.3, at_kill   # it was moving
        assert stop and float(stop.group(1)) - t_kill < 0.3, sim.output[-2000:]
        # the stated time: the watchdog's timeout, the braking at the limit, the drive's lag
        assert rest < lim["driver.command_timeout"] + at_kill / lim["limits.accel_s_max"] + 0.3, rest
        assert acc.max() <= lim["limits.accel_s_max"] * (1.0 + 1e-6), acc.max()
        assert int(sim_diag.get("commands DDS liveliness lost", 0)) >= 1 and lost, (sim_diag, seen["messages"])


def test_after_a_one_second_partition_the_crane_stays_and_the_documented_steps_bring_it_back(tmp_path):
    """A 1 s cut at speed (the drives at rest when the link comes back), a driver without the re-arm rule (the
    default): the controller's own rule keeps the crane where the driver stopped it, and the operator's steps of
    docs/deployment.md (~/resync, refused for the swing, so ~/damp; ~/enable; a new goal) bring the graph back into
    tracking: the goal finishes. The operator runs on the control host (two_host_operator.py) next to
    crane_graph."""
    with TwoHosts() as hosts:
        sim = _driver(hosts)   # the default driver: it obeys the first command after its watchdog stop
        ctl = hosts.spawn("control", _graph_cmd("--without", "crane_sim", "--ros-args", "--params-file",
                                                str(params_file())), deadline_s=150.0, cwd=REPO)
        run_csv = tmp_path / "partition.csv"
        op = hosts.spawn("control", [sys.executable, str(REPO / "test" / "two_host_operator.py"), str(run_csv)],
                         deadline_s=140.0, cwd=REPO)
        m = op.wait_line(r"AT_SPEED (\d+\.\d+)", 60.0)
        assert m, op.output + ctl.output[-3000:]
        t0 = time.time()
        hosts.cut(True)
        time.sleep(1.0)
        hosts.cut(False)
        t1 = time.time()
        code = op.wait(130.0)
        res = op.wait_line(r"RESULT (.*)$", 1.0)
        assert res, op.output + ctl.output[-3000:]
        start = op.wait_line(r"PLAN_START (\d+\.\d+)", 1.0)
        if start:   # docs/figures/partition.png is drawn from such a run
            t_plan = float(start.group(1))
            print(f"\nfigure: python docs/partition_plot.py {run_csv} --cut {t0 - t_plan:.2f} {t1 - t_plan:.2f}")
        r = json.loads(res.group(1))
        diag = r.pop("diagnostics")
        dds = {n: {k: v for k, v in kv.items() if "DDS" in k} for n, kv in diag.items()}
        dds["joint_states age at arrival [ms]"] = diag["swing_estimator"].get(
            "joint_states age at arrival [ms] min/mean/max/p99")
        said = r.pop("messages")
        print(f"\n1 s partition: {r}; DDS: {dds}; not OK on /diagnostics: {said}")
        assert "watchdog" in ctl.output and re.search(_DRIVER_STOP, sim.output), ctl.output[-3000:]
        assert r["max_drive_speed_after_return"] is not None and r["max_drive_speed_after_return"] < 2e-3, r
        assert code == 0 and r["goal"].startswith("finished"), (r, ctl.output[-3000:])
        # the load was really at rest when the estimate said so (found: the re-initialised filter had locked onto
        # the mirror image, the damped hold fed the true swing to 8.5 deg, and resync and the goal ran on it)
        assert r["true_swing_at_resync_deg"] is not None and r["true_swing_at_resync_deg"] < 1.0, r
        # both sides learnt of the lost peer from DDS too, and the control side said the driver was lost
        assert int(dds["crane_sim"]["commands DDS liveliness lost"]) >= 1, dds
        assert int(dds["swing_estimator"]["joint_states DDS liveliness lost"]) >= 1, dds
        assert int(dds["swing_estimator"]["joint_states DDS deadline missed"]) >= 1, dds
        assert any(n == "swing_estimator" and "driver lost" in m for n, _, m in said), said
