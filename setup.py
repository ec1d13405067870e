import os
import runpy
from glob import glob

from setuptools import find_packages, setup

package_name = "crane_sc"
# the node list lives in crane_sc/registry.py (standard library only, so it can be read before installing)
_registry = runpy.run_path(os.path.join(os.path.dirname(os.path.abspath(__file__)), "crane_sc", "registry.py"))

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        (os.path.join("share", package_name), ["package.xml"]),
        (os.path.join("share", package_name, "config"), glob("config/*.yaml")),
        (os.path.join("share", package_name, "launch"), glob("launch/*.py")),
        (os.path.join("share", package_name, "docs"), ["docs/crane_sc.rviz", "docs/foxglove_layout.json"]),
    ],
    install_requires=["setuptools", "numpy", "scipy", "control", "filterpy", "matplotlib", "rosbags", "pyyaml"],
    zip_safe=True,
    maintainer="crane_sc maintainers",
    maintainer_email="maintainers@crane-sc.org",
    description="Servo-constraint load trajectory control of an overhead crane (ROS 2 Jazzy)",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "pytest-xdist"]},
    entry_points={
        "console_scripts": ["crane-sc = crane_sc.cli.main:main", "crane_bringup = crane_sc.bringup:main",
                            *_registry["console_scripts"]()],
    },
)
