"""The package is really installed: code from site-packages, data files in share/, ament index marker."""
import importlib
import os
import sys

import pytest

import crane_sc

REQUIRE_INSTALLED = os.environ.get("CRANE_SC_REQUIRE_INSTALLED") == "1"


@pytest.mark.skipif(not REQUIRE_INSTALLED, reason="run through `make test` to check the installed package")
def test_tests_run_against_the_installed_package():
    assert os.path.realpath(crane_sc.__file__).startswith(os.path.realpath(sys.prefix)), crane_sc.__file__


@pytest.mark.skipif(not REQUIRE_INSTALLED, reason="run through `make test` to check the installed package")
def test_share_directory_found_through_the_ament_index():
    from ament_index_python.packages import get_package_share_directory

    share = get_package_share_directory("crane_sc")
    assert os.path.isfile(os.path.join(share, "package.xml"))


#: the modules that talk to ROS: the node adapters and what they share, and the bringup's recorder and report
#: (live subscriptions). Every other module of the three packages is the ROS-free core and must import without
#: rclpy: the offline simulator, the tools and the embedded controller run on it alone.
ROS_SIDE = {"crane_sc.nodes." + m for m in ("base", "conversions", "crane_markers", "diagnostics", "executor",
                                            "feedback_controller", "limits_sync", "peers", "qos", "runner",
                                            "sc_feedforward", "trajectory_generator")} | {
    "crane_sim.node", "crane_estimator.node", "crane_sc.bringup.recorder", "crane_sc.bringup.report",
    "crane_sc.bringup.__main__"}   # (__main__ runs crane_bringup)
_ROS_LOADED = ("import sys, importlib\nfor m in sys.argv[1:]: importlib.import_module(m)\n"
               "ros = sorted(k for k in sys.modules if k.split('.')[0] == 'rclpy' or k.startswith(('rcl_', 'rosidl', "
               "'rmw')))\nsys.exit(f'loaded {ros[:3]}' if ros else 0)")


def test_every_core_module_imports_without_rclpy():
    import pkgutil
    import subprocess
    mods = []
    for pkg in ("crane_sc", "crane_sim", "crane_estimator"):
        mods += [pkg] + [m.name for m in pkgutil.walk_packages(importlib.import_module(pkg).__path__, pkg + ".")]
    core = [m for m in mods if m not in ROS_SIDE]
    assert len(core) > 60 and not ROS_SIDE - set(mods), (len(core), ROS_SIDE - set(mods))   # the list is current
    run = subprocess.run([sys.executable, "-c", _ROS_LOADED, *core], capture_output=True, text=True, timeout=120)
    if run.returncode != 0:   # which one: each alone
        culprits = [m for m in core if subprocess.run([sys.executable, "-c", _ROS_LOADED, m], capture_output=True,
                                                      timeout=60).returncode != 0]
        pytest.fail(f"these modules import ROS (add them to ROS_SIDE only if they are node adapters): {culprits}; "
                    f"{run.stderr.strip()[-500:]}")


