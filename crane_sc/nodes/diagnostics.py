"""Per-node run-time statistics, preallocated, published on /diagnostics by a separate (steady-clock) timer.

Nothing here logs per tick: callbacks only record numbers into fixed-size ring buffers and counters (O(1), no
allocation); the statistics of the window since the previous report are computed and published at
``period`` s (default 1 Hz) as one diagnostic_msgs/DiagnosticStatus named ``crane_sc/<node>``.

RingStats    - fixed-size ring buffer of samples: window min / mean / max / p99 and lifetime max
LoopMonitor  - callback duration (wall, perf_counter) and period (node clock) of a periodic callback:
               jitter, overruns (duration > deadline) and late starts (period > 1.5 nominal)
InputWatch   - an input expected every ``timeout`` s: age, stale flag and stale events
NodeDiagnostics - owns the above, the counters and the node's status level; builds and publishes the message;
               ``reject`` counts and logs a dropped input under the counters of ``rejection_counters``
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

from ..interfaces import DIAGNOSTIC_HARDWARE_ID
from .conversions import seconds_ns
from .qos import publisher_qos

__all__ = ["RingStats", "LoopMonitor", "InputWatch", "NodeDiagnostics", "rejection_counters", "OK", "WARN", "ERROR",
           "STALE"]

OK, WARN, ERROR, STALE = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE
_LEVEL_ORDER = {OK: 0, WARN: 1, ERROR: 2, STALE: 3}


class RingStats:
    """Fixed-size ring buffer of float samples (``size`` preallocated slots)."""

    def __init__(self, size: int = 1024):
        if size < 2:
            raise ValueError("ring buffer size must be >= 2")
        self._buf = np.zeros(size)
        self._i = 0
        self._n = 0            # samples in the current window (capped at size)
        self.total = 0         # samples ever
        self.max_ever = -np.inf

    def add(self, x: float) -> None:
        self._buf[self._i] = x
        self._i = (self._i + 1) % self._buf.size
        if self._n < self._buf.size:
            self._n += 1
        self.total += 1
        if x > self.max_ever:
            self.max_ever = x

    def window(self) -> np.ndarray:
        """Copy of the samples of the current window, oldest first."""
        n, i, size = self._n, self._i, self._buf.size
        idx = (np.arange(i - n, i)) % size
        return self._buf[idx]

    def summary(self, reset: bool = True) -> dict | None:
        """{n, min, mean, max, p99} of the window (None if empty); ``reset`` starts a new window."""
        if self._n == 0:
            return None
        w = self.window()
        out = {"n": int(w.size), "min": float(w.min()), "mean": float(w.mean()), "max": float(w.max()),
               "p99": float(np.percentile(w, 99.0))}
        if reset:
            self._n = 0
        return out


class LoopMonitor:
    """Timing of one periodic callback: wrap its body in ``with monitor.at(now_ns):`` (or call
    ``t0 = begin(now_ns)`` first and ``end(t0)`` last).

    Durations are wall time (perf_counter, s); periods are measured on the node clock ``now_ns`` (so under sim
    time they are sim-time periods, as the timer's are). ``at`` keeps the start on the monitor and returns the
    monitor itself, so the ``with`` form allocates nothing per call; it is not re-entrant (one callback, one
    monitor).
    """

    def __init__(self, period_s: float, deadline_s: float | None = None, size: int = 1024):
        self.nominal = float(period_s)
        self.deadline = float(deadline_s if deadline_s is not None else period_s)
        self.duration = RingStats(size)
        self.period = RingStats(size)
        self.overruns = 0
        self.late = 0
        self._last_ns = None
        self._window_overruns = 0
        self._window_late = 0
        self._t0_ns = 0

    def at(self, now_ns: int | None = None) -> LoopMonitor:
        """``with monitor.at(now_ns):`` times the block (its end is recorded also on return or exception)."""
        self._t0_ns = self.begin(now_ns)
        return self

    def __enter__(self) -> LoopMonitor:
        return self

    def __exit__(self, *exc) -> bool:
        self.end(self._t0_ns)
        return False

    def begin(self, now_ns: int | None = None) -> int:
        if now_ns is not None:
            if self._last_ns is not None and now_ns > self._last_ns:
                period = (now_ns - self._last_ns) * 1e-9
                self.period.add(period)
                if period > 1.5 * self.nominal:
                    self.late += 1
                    self._window_late += 1
            self._last_ns = now_ns
        return time.perf_counter_ns()

    def end(self, t0_ns: int) -> float:
        """Record the duration since ``t0_ns`` (from ``begin``); returns it in s."""
        dur = (time.perf_counter_ns() - t0_ns) * 1e-9
        self.duration.add(dur)
        if dur > self.deadline:
            self.overruns += 1
            self._window_overruns += 1
        return dur

    def report(self, prefix: str, out: list) -> bool:
        """Append key/values for the window; returns True if the window had overruns or late starts."""
        d, p = self.duration.summary(), self.period.summary()
        if d:
            out.append((f"{prefix} duration min/mean/max/p99 [ms]",
                        "/".join(f"{1e3 * d[k]:.3f}" for k in ("min", "mean", "max", "p99"))))
            out.append((f"{prefix} calls in window", str(d["n"])))
        if p:
            jitter = max(abs(p["max"] - self.nominal), abs(p["min"] - self.nominal))
            out.append((f"{prefix} period min/mean/max [ms]",
                        "/".join(f"{1e3 * p[k]:.3f}" for k in ("min", "mean", "max"))))
            out.append((f"{prefix} period jitter max [ms]", f"{1e3 * jitter:.3f}"))
        out.append((f"{prefix} overruns (> {1e3 * self.deadline:.1f} ms) window/total",
                    f"{self._window_overruns}/{self.overruns}"))
        out.append((f"{prefix} late starts (> 1.5 period) window/total", f"{self._window_late}/{self.late}"))
        bad = bool(self._window_overruns or self._window_late)
        self._window_overruns = self._window_late = 0
        return bad


class InputWatch:
    """An input expected at least every ``timeout_s`` (node clock)."""

    def __init__(self, timeout_s: float):
        self.timeout_ns = seconds_ns(timeout_s)
        self.last_ns = None
        self.stale_events = 0
        self._stale = False

    def touch(self, now_ns: int) -> None:
        self.last_ns = now_ns
        self._stale = False

    def stale(self, now_ns: int) -> bool:
        """True if the input is older than the timeout (never received counts as not stale: not started)."""
        is_stale = self.last_ns is not None and now_ns - self.last_ns > self.timeout_ns
        if is_stale and not self._stale:
            self.stale_events += 1
        self._stale = is_stale
        return is_stale

    def age(self, now_ns: int) -> float | None:
        return None if self.last_ns is None else (now_ns - self.last_ns) * 1e-9


def rejection_counters(prefix: str, kinds) -> tuple:
    """Counter names of ``NodeDiagnostics.reject``: ``prefix`` (all), ``prefix_<kind>`` for each kind and
    ``prefix_other`` (a kind nobody declared)."""
    return (prefix, *(f"{prefix}_{k}" for k in kinds), f"{prefix}_other")


class NodeDiagnostics:
    """Diagnostics of one node, published every ``period_s`` on a steady-clock timer (also under sim time).

    ``status(level, message)`` sets the node's own verdict; the published level is raised to WARN when a
    monitored loop overran or started late in the window or an input is stale. ``extra()`` (optional callable
    returning (key, value) pairs) adds node-specific values at publish time.
    """

    def __init__(self, node, topic_name: str, counters=(), period_s: float = 1.0, extra=None):
        self._node = node
        self.name = f"{DIAGNOSTIC_HARDWARE_ID}/{node.get_name()}"
        self._pub = node.create_publisher(DiagnosticArray, topic_name, publisher_qos("diagnostics"))
        self.counters = dict.fromkeys(counters, 0)
        self.loops: dict = {}
        self.series: dict = {}
        self.inputs: dict = {}
        self._extra = extra
        self._level, self._message = OK, "starting"
        self.published = 0
        self._timer = node.create_timer(period_s, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    # ------------------------------------------------------------------------------------ recording
    def loop(self, name: str, period_s: float, deadline_s: float | None = None, size: int = 1024) -> LoopMonitor:
        self.loops[name] = LoopMonitor(period_s, deadline_s, size)
        return self.loops[name]

    def stats(self, name: str, size: int = 1024) -> RingStats:
        """A named series (the unit belongs in ``name``, e.g. 'solve time [ms]')."""
        self.series[name] = RingStats(size)
        return self.series[name]

    def watch(self, name: str, timeout_s: float) -> InputWatch:
        self.inputs[name] = InputWatch(timeout_s)
        return self.inputs[name]

    def count(self, key: str, n: int = 1) -> None:
        self.counters[key] += n   # KeyError on a typo: counters are declared up front

    def reject(self, prefix: str, kind: str, message: str) -> None:
        """A dropped input: count it under ``prefix`` and ``prefix_<kind>`` (rejection_counters) and warn with
        ``message``, at most once a second (one call site per node: all its drops share the throttle). A kind the
        node did not declare is counted as ``prefix_other``: dropping an input never raises inside a callback
        (which would stop the crane: crane_sc.nodes.runner)."""
        self.counters[prefix] += 1
        key = f"{prefix}_{kind}"
        self.counters[key if key in self.counters else f"{prefix}_other"] += 1
        self._node.get_logger().warn(message, throttle_duration_sec=1.0)

    def status(self, level: bytes, message: str) -> None:
        self._level, self._message = level, message

    @property
    def level(self) -> bytes:
        return self._level

    @property
    def message(self) -> str:
        return self._message

    # ------------------------------------------------------------------------------------ publishing
    def build(self) -> DiagnosticStatus:
        now_ns = self._node.get_clock().now().nanoseconds
        extra = list(self._extra()) if self._extra is not None else []   # may update the status first
        level, msgs, kv = self._level, [self._message], []
        for name, mon in self.loops.items():
            if mon.report(name, kv) and _LEVEL_ORDER[level] < _LEVEL_ORDER[WARN]:
                level = WARN
                msgs.append(f"{name} overran or started late")
        for name, watch in self.inputs.items():
            age = watch.age(now_ns)
            kv.append((f"{name} age [s]", "never" if age is None else f"{age:.3f}"))
            kv.append((f"{name} stale events", str(watch.stale_events)))
            if watch.stale(now_ns):
                msgs.append(f"{name} stale ({age:.2f} s)")
                if _LEVEL_ORDER[level] < _LEVEL_ORDER[WARN]:
                    level = WARN
        for name, series in self.series.items():
            s = series.summary()
            if s:
                kv.append((f"{name} min/mean/max/p99", "/".join(f"{s[k]:.4g}" for k in ("min", "mean", "max",
                                                                                        "p99"))))
        kv.extend((k, str(v)) for k, v in self.counters.items())
        kv.extend((k, str(v)) for k, v in extra)
        return DiagnosticStatus(level=level, name=self.name, message="; ".join(msgs),
                                hardware_id=DIAGNOSTIC_HARDWARE_ID,
                                values=[KeyValue(key=k, value=v) for k, v in kv])

    def publish(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self._node.get_clock().now().to_msg()
        arr.status = [self.build()]
        self._pub.publish(arr)
        self.published += 1
