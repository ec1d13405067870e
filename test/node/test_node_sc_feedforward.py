"""sc_feedforward node, in process: equals the core solver on paper1, drops bad references, recovers from faults."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from trajectory_msgs.msg import JointTrajectory

from crane_sc.core.flatness import flat_input
from crane_sc.core.params import CraneParams
from crane_sc.core.solvers import make_solver
from crane_sc.core.trajectory import paper_trajectory
from crane_sc.core.records import ReferenceSample
from crane_sc.nodes.conversions import duration_msg, feedforward_from_msg, reference_msg
from crane_sc.nodes.qos import publisher_qos, subscription_qos
from crane_sc.nodes.sc_feedforward import ScFeedforward
from ros_harness import last_status

DT_NS = 10_000_000
DT = DT_NS * 1e-9
T0_NS = 1_000 * 1_000_000_000   # stamp of message k = 0
K0 = 10                          # message k samples the trajectory at t = (k - K0) dt: starts 0.1 s at rest


class Rig:
    def __init__(self, ros, **params):
        self.ros = ros
        self.node = ros.add(ScFeedforward, **{"diagnostics.period": 0.1, **params})
        self.ref_pub = ros.publisher(JointTrajectory, "/crane/reference", publisher_qos("reference"))
        self.ff = ros.recorder(JointTrajectory, "/crane/feedforward", subscription_qos("feedforward"))
        self.diag = ros.recorder(DiagnosticArray, "/diagnostics", subscription_qos("diagnostics"))
        assert ros.wait_matched(self.ref_pub) and ros.wait_matched(self.ff.subscription)

    def send(self, msg, expect_output=True):
        """Publish one reference and wait until the node handled it (output, or a counter moved)."""
        n_ff, n_rx = len(self.ff), self.node.diag.counters["received"]
        self.ref_pub.publish(msg)
        assert self.ros.wait_for(lambda: self.node.diag.counters["received"] > n_rx, 5.0)
        if expect_output:
            assert self.ros.wait_for(lambda: len(self.ff) > n_ff, 5.0)
            return feedforward_from_msg(self.ff.last)
        assert len(self.ff) == n_ff, "no output expected for this reference"
        return None

    def latest_status(self):
        return last_status(self.diag, "sc_feedforward")


def times(n):
    return [(k - K0) * DT for k in range(n + 2)]


def ref(traj, ts, k):
    return reference_msg(ReferenceSample(T0_NS + k * DT_NS, [traj.sample(ts[k + j]) for j in range(3)]), DT_NS)


@pytest.mark.parametrize("formulation", ["gc3", "rc3"])
def test_feedforward_equals_core_solver_on_paper1(ros, formulation):  # noqa: F811
    rig = Rig(ros, formulation=formulation)
    p, traj = CraneParams(), paper_trajectory("paper1")
    n = int(round(traj.tf / DT)) + 2 * K0
    ts = times(n)
    core = make_solver(formulation, p, DT)
    prev = core.reset(ts[0], traj.sample(ts[0]))
    err_u = err_y = e_flat = 0.0
    for k in range(n):
        out = rig.send(ref(traj, ts, k))
        r = core.step(traj.sample(ts[k + 1]))
        assert out.t_ns == T0_NS + k * DT_NS
        # u_{k+1} for [t_k, t_k+1) with the desired state at t_k and the acceleration over the interval (Eq. 49)
        err_u = max(err_u, np.max(np.abs(np.subtract(out.u, r.u))))
        err_y = max(err_y, np.max(np.abs(np.subtract(out.y, prev.y))), np.max(np.abs(np.subtract(out.v, prev.v))),
                    np.max(np.abs(np.asarray(out.dv) - (np.array(r.v) - prev.v) / DT)) * DT,
                    abs(out.rope_force - r.rope_force) / 1e3)
        prev = r
        e_flat = max(e_flat, np.max(np.abs(np.subtract(out.u, flat_input(traj.sample(ts[k + 1]), p)))))
    # same samples, same solver code: only message float64 round trips separate them (exact in practice)
    assert err_u <= 1e-12 and err_y <= 1e-12, (err_u, err_y)
    # the paper-level accuracy (Fig. 2: e_max about 1.44e-3 m/s at dt = 10 ms for GC3 / RC3)
    assert 1.0e-3 < e_flat < 2.0e-3, e_flat
    c = rig.node.diag.counters
    assert c["published"] == n and c["dropped"] == 0 and c["restarts"] == 1
    dur = rig.node.monitor.duration
    print(f"\n{formulation}: callback {1e3 * dur.summary(reset=False)['mean']:.3f} ms mean, "
          f"{1e3 * dur.max_ever:.3f} ms max over {dur.total} messages")
    # the node keeps up with the period (measured ~0.2 ms a message when quiet, 3.6 ms once on a loaded shared
    # machine: a cost target belongs in `make bench`, this only checks that the step fits the 10 ms period)
    assert dur.summary(reset=False)["mean"] < 10e-3


def test_lost_message_is_bridged_exactly(ros):  # noqa: F811
    rig = Rig(ros)
    p, traj = CraneParams(), paper_trajectory("paper1")
    ts = times(400)
    core = make_solver("gc3", p, DT)
    core.reset(ts[0], traj.sample(ts[0]))
    for k in range(400):
        r = core.step(traj.sample(ts[k + 1]))
        if k == 300:   # lost in transport, mid-motion
            continue
        out = rig.send(ref(traj, ts, k))
        assert np.max(np.abs(np.subtract(out.u, r.u))) <= 1e-12, k
    assert rig.node.diag.counters["bridged"] == 1 and rig.node.diag.counters["restarts"] == 1


def _bad(msg, what):
    pt = msg.points[1]
    if what == "nan":
        pt.positions = [math.nan, pt.positions[1]]
    elif what == "size":
        pt.velocities = [0.0]
    elif what == "names":
        msg.joint_names = ["load_z", "load_x"]
    elif what == "timing":
        pt.time_from_start = duration_msg(DT_NS // 2)   # a 200 Hz generator
    elif what == "inf":
        msg.points[2].accelerations = [math.inf, 0.0]
    return msg


def test_invalid_references_are_dropped_and_counted(ros):  # noqa: F811
    rig = Rig(ros)
    traj = paper_trajectory("paper1")
    ts = times(200)
    for k in range(30):
        rig.send(ref(traj, ts, k))
    k = 30
    for what, kind in (("nan", "nonfinite"), ("size", "size"), ("names", "names"), ("timing", "timing"),
                       ("inf", "nonfinite")):
        rig.send(_bad(ref(traj, ts, k), what), expect_output=False)
        k += 1
        rig.send(ref(traj, ts, k))     # next one is 2 dt later: bridged
        k += 1
    rig.send(ref(traj, ts, k - 1), expect_output=False)   # duplicate stamp: dropped, stream unchanged
    rig.send(ref(traj, ts, k))
    rig.send(ref(traj, ts, k - 5), expect_output=False)   # backwards: dropped, next message restarts
    out = rig.send(ref(traj, ts, k + 1))
    assert out.t_ns == T0_NS + (k + 1) * DT_NS
    c = rig.node.diag.counters
    assert (c["dropped_nonfinite"], c["dropped_size"], c["dropped_names"], c["dropped_timing"]) == (2, 1, 1, 1)
    assert (c["dropped_stamp_duplicate"], c["dropped_stamp_backwards"], c["dropped"]) == (1, 1, 7)
    assert c["bridged"] == 5 and c["restarts"] == 2

    def reported():
        st = rig.latest_status()
        kv = {} if st is None else {v.key: v.value for v in st.values}
        return kv.get("dropped") == "7" and "solve time [ms] min/mean/max/p99" in kv
    assert ros.wait_for(reported, 5.0), "diagnostics must carry the counters and solve-time statistics"


def test_solver_fault_reports_error_and_restarts_only_at_rest(ros):  # noqa: F811
    rig = Rig(ros)
    traj = paper_trajectory("paper1")
    ts = times(300)
    for k in range(150):
        rig.send(ref(traj, ts, k))
    # the reference continues (point 0) but asks for 1 m within the next step: the solver's solution is
    # implausible (SolverDivergedError)
    jumped = [traj.sample(ts[150 + j]) + np.array([[float(j > 0), 0.0]] + [[0.0, 0.0]] * 4) for j in range(3)]
    rig.send(reference_msg(ReferenceSample(T0_NS + 150 * DT_NS, jumped), DT_NS), expect_output=False)
    assert rig.node.diag.counters["solver_errors"] == 1 and rig.node.faulted
    assert ros.wait_for(lambda: (rig.latest_status() is not None
                                 and rig.latest_status().level == DiagnosticStatus.ERROR), 5.0)
    rig.send(ref(traj, ts, 151), expect_output=False)    # still moving: no restart mid-way
    assert rig.node.diag.counters["dropped_waiting_for_rest"] == 1
    rest = [np.vstack([traj.sample(ts[152])[:1], np.zeros((4, 2))])] * 3
    out = rig.send(reference_msg(ReferenceSample(T0_NS + 152 * DT_NS, rest), DT_NS))
    assert not rig.node.faulted and rig.node.diag.counters["restarts"] == 2
    assert np.max(np.abs(np.asarray(out.u))) < 1e-9, "at rest the feedforward input is zero"
    # recovered: no longer ERROR (WARN is possible here: no further reference arrives, so it goes stale)
    assert ros.wait_for(lambda: rig.latest_status().level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
                        and "running" in rig.latest_status().message, 5.0)


def test_reference_discontinuity_restarts_the_solver_from_the_new_reference(ros):  # noqa: F811
    """The generator re-synchronised to where the crane stopped: the rest reference jumps; the solver restarts
    there (counted) instead of faulting, and its output is the rest state at the new position."""
    rig = Rig(ros)
    traj = paper_trajectory("paper1")
    ts = times(300)
    for k in range(200):
        rig.send(ref(traj, ts, k))
    here = traj.sample(ts[120])[0] + (0.05, 0.0)
    rest = [np.vstack([here, np.zeros((4, 2))])] * 3
    out = rig.send(reference_msg(ReferenceSample(T0_NS + 200 * DT_NS, rest), DT_NS))
    c = rig.node.diag.counters
    assert c["discontinuities"] == 1 and c["restarts"] == 2 and c["solver_errors"] == 0 and not rig.node.faulted
    assert np.allclose(out.u, 0.0, atol=1e-12) and np.allclose(out.y, (here[0], here[1], 0.0), atol=1e-12)
