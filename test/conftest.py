"""Test-wide set-up: DDS stays on loopback, each pytest run has its own ROS domain and log folder; each test is
marked with its layer, the folder it lives in:

- ``unit``: the ROS-free core, the offline tools and the runtimes (no rclpy, no DDS);
- ``node``: one node (or the ROS plumbing the nodes share) in this process, in sim time where it can be;
- ``graph``: several nodes - on one executor, as processes, on two hosts - the bringup and the installed package.

``pytest -m unit`` (or ``pytest unit``) runs one layer alone; the shared helpers (ros_harness, two_hosts) stay here
and the fixtures ``ros`` and ``launcher`` come from node/ and graph/'s conftest.py.
"""
import os
from pathlib import Path
import shutil
import tempfile

import pytest

# Before anything imports rclpy: loopback discovery, a domain of our own (two runs at once must not see each
# other), logs in a temporary folder.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
if "ROS_LOG_DIR" not in os.environ:
    _OWN_LOG_DIR = os.environ["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="crane_sc_roslog_")
else:
    _OWN_LOG_DIR = None


def pytest_unconfigure(config):
    """The log folder this run made goes with it (every process a test starts has ended by now)."""
    if _OWN_LOG_DIR is not None:
        shutil.rmtree(_OWN_LOG_DIR, ignore_errors=True)


#: the layers of the test tree: folder (= marker) -> what it holds
LAYERS = {"unit": "ROS-free core, offline tools and runtimes (test/unit)",
          "node": "one node or the ROS plumbing in this process (test/node)",
          "graph": "several nodes, processes, hosts, the bringup and the installed package (test/graph)"}


def pytest_configure(config):
    for name, text in LAYERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")


def pytest_collection_modifyitems(config, items):
    for item in items:
        layer = Path(str(item.fspath)).parent.name
        if layer in LAYERS:
            item.add_marker(layer)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Each phase's report on the test item (``rep_setup``, ``rep_call``), for fixtures that add to a failure's
    output (the launcher prints its processes' output)."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)
