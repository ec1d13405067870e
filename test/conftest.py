"""Test-wide set-up: DDS stays on loopback, each pytest run has its own ROS domain and log folder."""
import os
import shutil
import tempfile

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
