"""crane_sc.bringup.recorder.evaluate_timing on a synthetic recording whose timing is known by construction:
missed cycles, extra commands, estimates the recorder lost, command and driver jitter, latency."""
from types import SimpleNamespace

import numpy as np
import pytest

from crane_sc.bringup.recorder import evaluate_timing

DT_NS = 10_000_000


def recording(n=200, lost=(50,), unanswered=(80,), doubled=(120,)):
    """Driver publishes /joint_states k at k dt + j_k (j_k = 0.2 ms on odd k: period jitter 0.2 ms), the estimate
    0.5 ms later, the command 0.3 ms after that (latency 0.8 ms); estimates ``lost`` by the recorder, periods
    ``unanswered`` by the controller, ``doubled`` answered twice."""
    rng = np.random.default_rng(0)
    js, est, cmd = [], [], []
    for k in range(n):
        t = k * DT_NS
        pub = t + (200_000 if k % 2 else 0)
        js.append((t, pub, pub, pub + 50_000))
        if k not in lost:
            y, v = rng.normal(size=3), rng.normal(size=3)
            est.append((t, *y, *v, pub + 500_000, pub + 500_000, pub + 550_000))
        if k not in unanswered:
            cmd.append((pub + 800_000, pub + 800_000, 0.1, 0.0, pub + 850_000))
        if k in doubled:
            cmd.append((pub + 900_000, pub + 900_000, 0.1, 0.0, pub + 950_000))
    return SimpleNamespace(joint_states=js, estimate=est, commands=cmd)


def test_counts_and_timing_of_a_known_recording():
    t = evaluate_timing(recording(), DT_NS * 1e-9)
    assert t["periods"] == 200 and t["estimates_recorded"] == 199 and t["recorder_lost"] == 1
    # judged: a period whose next estimate is one period later: not 49 (50 lost), not 50, not the last
    assert t["periods_judged"] == 197
    assert t["missed_cycles"] == 1 and t["extra_commands"] == 1
    # every period of the driver is 10 ms +- 0.2 ms, and so is every command period (constant latency)
    assert t["joint_states_jitter_ms"]["max"] == pytest.approx(0.2, abs=1e-9)
    assert t["joint_states_jitter_ms"]["p50"] == pytest.approx(0.2, abs=1e-9)
    assert t["command_jitter_ms"]["max"] == pytest.approx(0.2, abs=1e-9)
    assert t["latency_joint_states_to_command_ms"]["p50"] == pytest.approx(0.8, abs=1e-9)
    assert t["latency_joint_states_to_command_ms"]["max"] == pytest.approx(0.8, abs=1e-9)
    assert t["latency_joint_states_to_estimate_ms"]["max"] == pytest.approx(0.5, abs=1e-9)
    assert t["latency_estimate_to_command_ms"]["p50"] == pytest.approx(0.3, abs=1e-9)


def test_nothing_to_evaluate_is_an_error():
    with pytest.raises(ValueError, match="nothing to evaluate"):
        evaluate_timing(SimpleNamespace(joint_states=[], estimate=[], commands=[]), 0.01)
