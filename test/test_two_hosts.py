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

from crane_sc.bringup.processes import params_file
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


#: a driver that re-arms only on a zero command after its watchdog stopped the drives, and the estimator's model of
#: it (docs/deployment.md: what the partition tests need of a driver)
REARM = ["-p", "driver.rearm_on_zero:=true"]


def _driver(hosts: TwoHosts, *ros_args):
    cmd = [sys.executable, "-m", "crane_sim.node", "--ros-args", "--params-file", str(params_file()), *ros_args]
    return hosts.spawn("driver", cmd, deadline_s=120.0, cwd=REPO)


def _bringup(hosts: TwoHosts, out, *args):
    cmd = bringup_cmd(["--without", "crane_sim", "--trajectory", "paper1", "--no-plot", "--out-dir", str(out),
                       "--deadline", "90", "--settle", "1", *args])
    return hosts.spawn("control", cmd, deadline_s=110.0, cwd=REPO)


def _result(out) -> dict:
    return json.loads((out / "graph_paper1_sc-lqr.json").read_text())


def _csv(out) -> dict:
    """The recorded run (columns t from the plan's start, s, l, phi, ds, dl, dphi, u_s, u_l ...)."""
    return read_csv(out / "graph_paper1_sc-lqr.csv")


def test_paper1_across_two_hosts_tracks_as_on_one_host(tmp_path):
    with TwoHosts() as hosts:
        sim = _driver(hosts)
        run = _bringup(hosts, tmp_path, "--one-process")
        code = run.wait(110.0)
        res = _result(tmp_path)
        m = res["metrics"]
        print(f"\ntwo hosts, paper1 (one process on the control host): max {1e3 * m['max_load_error_m']:.2f} mm, "
              f"RMS {1e3 * m['rms_load_error_m']:.2f} mm")
        assert code == 0 and res["ok"], run.output[-3000:] + sim.output[-2000:]
        # the bound of the one-host graph (test_graph)
        assert m["max_load_error_m"] < 5e-3 and m["rms_load_error_m"] < 2.5e-3, m


def test_one_percent_loss_each_way_still_tracks(tmp_path):
    if TwoHosts.nft_missing():
        pytest.skip(TwoHosts.nft_missing())
    with TwoHosts() as hosts:
        hosts.loss(1)
        sim = _driver(hosts)
        run = _bringup(hosts, tmp_path)   # five processes on the control host, as the issue found it
        code = run.wait(110.0)
        res, dropped = _result(tmp_path), hosts.dropped()
        m, c = res["metrics"], res["metrics"]["node_counters"]
        print(f"\ntwo hosts, 1 % loss each way ({dropped} packets dropped): max {1e3 * m['max_load_error_m']:.2f} "
              f"mm, RMS {1e3 * m['rms_load_error_m']:.2f} mm; node counters {c}")
        assert code == 0 and res["ok"], run.output[-3000:] + sim.output[-2000:]
        assert min(dropped.values()) > 10, dropped   # the loss was real, both ways
        assert m["max_load_error_m"] < 5e-3, m


def test_a_partition_stops_the_crane_and_it_does_not_move_again_by_itself(tmp_path):
    """The link between the hosts is cut in the middle of the motion for 150 ms (the drives are still braking when
    it comes back; a 1 s cut: the next test). The driver's watchdog stops the drives (driver.command_timeout 0.1 s,
    within the drive limits); the controller loses the estimates and stops. When the link comes back the crane
    must stay where the driver stopped it: nothing the controller sent during the partition, or derived from it,
    may move it again. Found: the controller's blind stop plan and ramp still commanded -0.75 m/s, the driver took
    them when the link came back and the trolley and hoist moved again (0.18 and 0.39 m/s after 1 s, up to 0.66
    m/s); after 150 ms the damped hold then drove the trolley to 1.6 m/s on the re-initialised filter's phantom
    swing of 26 deg (its predictions had used commands the drives never got)."""
    cut_s = 0.15
    with TwoHosts() as hosts:
        sim = _driver(hosts, *REARM)
        run = _bringup(hosts, tmp_path, "--one-process", "-p", "swing_estimator:driver.rearm_on_zero:=true")
        m = run.wait_line(_START, 40.0)
        assert m, run.output
        t_start = float(m.group(1))
        time.sleep(max(0.0, t_start + 4.0 - time.time()))   # at speed (0.75 m/s at 4 s)
        t_cut = time.time()
        hosts.cut(True)
        time.sleep(cut_s)
        hosts.cut(False)
        t_back = time.time()
        code = run.wait(110.0)
        d = _csv(tmp_path)
        t = d["t"] + t_start
        stop = re.search(_DRIVER_STOP, sim.output)
        # from 0.3 s after the link came back (a 150 ms cut leaves the drives braking under the driver's stop)
        after = t > t_back + 0.3
        assert after.sum() > 100, (after.sum(), run.output[-3000:], sim.output[-3000:])   # the truth came back
        moving = max(np.abs(d["ds"][after]).max(), np.abs(d["dl"][after]).max())
        print(f"\npartition {t_cut - t_start:.2f}-{t_back - t_start:.2f} s: driver stop "
              f"{float(stop.group(1)) - t_cut if stop else float('nan'):.3f} s after the cut; from 0.3 s after the "
              f"link came back the drives moved at most {moving:.2e} m/s, commands at most "
              f"{np.abs(d['u_s'][after]).max():.2e} m/s; peak swing {np.degrees(np.abs(d['phi'])).max():.1f} deg; "
              f"bringup exit {code}")
        assert stop and float(stop.group(1)) - t_cut < 0.3, sim.output[-2000:]
        assert code == 1 and "watchdog" in run.output, run.output[-3000:]
        assert moving < 2e-3, moving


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
        op = hosts.spawn("control", [sys.executable, str(REPO / "test" / "two_host_operator.py")], deadline_s=140.0,
                         cwd=REPO)
        m = op.wait_line(r"AT_SPEED (\d+\.\d+)", 60.0)
        assert m, op.output + ctl.output[-3000:]
        hosts.cut(True)
        time.sleep(1.0)
        hosts.cut(False)
        code = op.wait(130.0)
        res = op.wait_line(r"RESULT (.*)$", 1.0)
        assert res, op.output + ctl.output[-3000:]
        r = json.loads(res.group(1))
        print(f"\n1 s partition: {r}")
        assert "watchdog" in ctl.output and re.search(_DRIVER_STOP, sim.output), ctl.output[-3000:]
        assert r["max_drive_speed_after_return"] is not None and r["max_drive_speed_after_return"] < 2e-3, r
        assert code == 0 and r["goal"].startswith("finished"), (r, ctl.output[-3000:])
