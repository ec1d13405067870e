"""The package is really installed: code from site-packages, data files in share/, ament index marker."""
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


def test_core_imports_without_rclpy():
    import subprocess
    code = ("import sys; import crane_sc.core.solvers, crane_sc.core.feasibility, crane_sc.analysis.accuracy; "
            "sys.exit(1 if 'rclpy' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0
