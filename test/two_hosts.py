"""Two hosts on one machine for the tests (issue 13): two Linux network namespaces joined by a veth pair.

``driver`` runs what a crane's driver computer runs (crane_sim), ``control`` the control graph. Each namespace has
its loopback up and one address of a private /24 that exists only between the two (10.213.X.1 and .2, X from the
test process id so that parallel runs do not meet); DDS discovers across it with
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, as docs/deployment.md tells a user. Network faults are made on the veth
ends with nftables rules (this kernel has no netem qdisc): ``cut`` drops every UDP packet both ways (a partition),
``loss`` a random share of them (``numgen random``). Everything is removed afterwards, whatever happened:
every process started here (own process group, hard deadline) is killed, then the namespaces are deleted, which
deletes the veth pair. Needs root (``ip netns add``) and, for ``loss``, the nft tool: where either is missing the
tests skip with the reason.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess

from ros_harness import Process

__all__ = ["TwoHosts", "unavailable"]


def _ip(*args, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10, check=check)


def unavailable() -> str | None:
    """Why two hosts cannot be made here, or None."""
    if os.geteuid() != 0:
        return "needs root for network namespaces (ip netns add)"
    if shutil.which("ip") is None:
        return "needs iproute2 (ip)"
    probe = f"cscprobe{os.getpid()}"
    r = _ip("netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


class TwoHosts:
    """See the module docstring. Use as a context manager."""

    HOSTS = ("driver", "control")

    def __init__(self):
        tag = os.getpid() % 100_000
        self.ns = {"driver": f"csc{tag}d", "control": f"csc{tag}c"}
        self.dev = {"driver": f"csc{tag}d0", "control": f"csc{tag}c0"}
        octet = 100 + os.getpid() % 100
        self.addr = {"driver": f"10.213.{octet}.1", "control": f"10.213.{octet}.2"}
        self.procs: list = []

    def __enter__(self) -> "TwoHosts":
        try:
            for h in self.HOSTS:
                _ip("netns", "add", self.ns[h])
            _ip("link", "add", self.dev["driver"], "type", "veth", "peer", "name", self.dev["control"])
            for h in self.HOSTS:
                ns, dev = self.ns[h], self.dev[h]
                _ip("link", "set", dev, "netns", ns)
                _ip("-n", ns, "addr", "add", f"{self.addr[h]}/24", "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", dev, "up")
        except Exception:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        for p in self.procs:
            p.stop()
        for h in self.HOSTS:
            _ip("netns", "del", self.ns[h], check=False)   # the veth pair goes with its namespace

    # ------------------------------------------------------------------------------------------ processes
    def spawn(self, host: str, cmd, deadline_s: float = 60.0, cwd=None, static_peers: bool = False) -> Process:
        """``cmd`` on ``host`` (own process group, killed at ``deadline_s`` and at close) with SUBNET discovery, or
        with ``static_peers`` the other way docs/deployment.md gives: LOCALHOST and the other host's address in
        ROS_STATIC_PEERS."""
        other = self.addr[next(h for h in self.HOSTS if h != host)]
        env = ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_STATIC_PEERS": other} if static_peers
               else {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
        p = Process(["ip", "netns", "exec", self.ns[host], *cmd], deadline_s, cwd=cwd, env=env)
        self.procs.append(p)
        return p

    # ------------------------------------------------------------------------------------------ faults
    def kill(self, host: str) -> list:
        """Every process in ``host``'s namespace killed at once (SIGKILL): the host crashed. Their pids."""
        pids = _ip("netns", "pids", self.ns[host]).stdout.split()
        for pid in pids:
            try:
                os.kill(int(pid), signal.SIGKILL)
            except ProcessLookupError:
                pass
        return pids

    def cut(self, down: bool) -> None:
        """A partition (True) or its end (False): every UDP packet on the link dropped both ways (nftables), or,
        without the nft tool, the link down (which also flushes its routes: DDS then took up to 1 s longer to come
        back after a 100 ms cut)."""
        if self.nft_missing():
            _ip("-n", self.ns["driver"], "link", "set", self.dev["driver"], "down" if down else "up")
            return
        # both ways on the driver's end in one nft call: the cut starts and ends at once (one call takes ~10 ms)
        dev = self.dev["driver"]
        self._nft("driver", "add table inet crane_cut\n"
                            "add chain inet crane_cut out { type filter hook output priority 0; }\n"
                            "add chain inet crane_cut in { type filter hook input priority 0; }\n"
                            f"add rule inet crane_cut out oifname {dev} meta l4proto udp drop\n"
                            f"add rule inet crane_cut in iifname {dev} meta l4proto udp drop\n"
                  if down else "delete table inet crane_cut\n")

    def loss(self, percent: int) -> None:
        """Drop ``percent`` % of the UDP packets leaving each host on the link (nftables)."""
        for h in self.HOSTS:
            self._nft(h, self._drop_rules("crane_test", h, f"numgen random mod 100 < {int(percent)} counter "))

    def dropped(self) -> dict:
        """Packets each host's loss rule dropped so far."""
        out = {}
        for h in self.HOSTS:
            words = self._nft(h, "list table inet crane_test\n").split()
            out[h] = int(words[words.index("packets") + 1]) if "packets" in words else 0
        return out

    def _drop_rules(self, table: str, host: str, match: str) -> str:
        """nft rules: drop the UDP packets leaving ``host`` on the link that ``match`` selects."""
        return (f"add table inet {table}\nadd chain inet {table} out {{ type filter hook output priority 0; }}\n"
                f"add rule inet {table} out oifname {self.dev[host]} meta l4proto udp {match}drop\n")

    def _nft(self, host: str, script: str) -> str:
        """Run an nft script in ``host``'s namespace; its output."""
        return subprocess.run(["ip", "netns", "exec", self.ns[host], "nft", "-f", "-"], input=script, text=True,
                              capture_output=True, timeout=10, check=True).stdout

    @staticmethod
    def nft_missing() -> str | None:
        return None if shutil.which("nft") else "needs the nft tool (Debian package nftables) for packet loss"
