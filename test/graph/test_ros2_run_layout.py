"""`ros2 run crane_sc <exe>` and `ros2 launch crane_sc crane_sc.launch.py` need the colcon layout: lib/crane_sc/<exe>
under an install prefix found through the ament index, share/crane_sc/{package.xml, config, launch} and the index
marker. pip puts console scripts into bin/, so this is checked on the layouts a ROS user gets:

- ``setup.py install --prefix`` with setup.cfg in effect (what colcon's ament_python build runs), always;
- ``colcon build`` itself, with colcon-common-extensions from PyPI in a temporary directory (skipped with the
  reason when it cannot be installed, e.g. offline).

launch / launch_ros are not installable here: the launch file is compiled and evaluated with stand-ins of their
classes, and the five processes it describes are started from the installed executables.
"""
import importlib.util
import os
import py_compile
import shutil
import signal
import subprocess
import sys
import types
from pathlib import Path

import pytest
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from crane_sc.nodes.qos import subscription_qos
from crane_sc.registry import GRAPH_EXECUTABLE, NODE_NAMES, VIEWER_NAMES
from ros_harness import REPO

EXECUTABLES = (*NODE_NAMES, *VIEWER_NAMES, GRAPH_EXECUTABLE, "crane_bringup", "crane-sc")
SOURCES = ("setup.py", "setup.cfg", "package.xml", "resource", "config", "launch", "docs", "crane_sc", "crane_sim",
           "crane_estimator")
SITE = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"


def _copy_sources(dst: Path) -> Path:
    dst.mkdir(parents=True)
    for name in SOURCES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, dst / name)
    return dst


def _setup_py_install(tmp: Path) -> Path:
    src, prefix = _copy_sources(tmp / "src"), tmp / "prefix"
    subprocess.run([sys.executable, "setup.py", "-q", "egg_info", "build", "install", "--prefix", str(prefix),
                    "--single-version-externally-managed", "--record", str(tmp / "record.txt")],
                   cwd=src, check=True, capture_output=True, timeout=120)
    return prefix


def _colcon_build(tmp: Path) -> Path:
    tools = tmp / "colcon_tools"
    # colcon in a directory of its own (never into .venv); colcon-core wants setuptools < 80
    pip = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                          "--target", str(tools), "colcon-common-extensions", "setuptools<80"],
                         capture_output=True, text=True, timeout=300)
    if pip.returncode != 0:
        pytest.skip("colcon-common-extensions could not be installed from PyPI: " + pip.stderr.strip()[-300:])
    _copy_sources(tmp / "ws" / "src" / "crane_sc")
    env = dict(os.environ, PYTHONPATH=str(tools))
    # run colcon with this interpreter, so the generated scripts start the Python that has rclpy
    subprocess.run([sys.executable, "-c", "import sys; from colcon_core.command import main; sys.exit(main())",
                    "--log-base", "log", "build", "--base-paths", "src", "--build-base", "build",
                    "--install-base", "install"], cwd=tmp / "ws", env=env, check=True, capture_output=True,
                   timeout=300)
    return tmp / "ws" / "install" / "crane_sc"


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """Install prefix of ``setup.py install`` (the layout of colcon's ament_python build)."""
    return _setup_py_install(tmp_path_factory.mktemp("setup_py_install"))


@pytest.fixture(scope="module", params=["setup.py install", "colcon build"])
def layout(request, installed, tmp_path_factory):
    if request.param == "setup.py install":
        return request.param, installed
    return request.param, _colcon_build(tmp_path_factory.mktemp("colcon"))


def _env(prefix: Path) -> dict:
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), PYTHONPATH=str(prefix / SITE), PYTHONUNBUFFERED="1")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def test_layout_has_every_executable_where_ros2_run_looks(layout):
    kind, prefix = layout
    # what `ros2 run` does: the package prefix from the ament index, then lib/<package>/<executable>
    code = ("from ament_index_python.packages import get_package_prefix, get_package_share_directory; "
            "print(get_package_prefix('crane_sc')); print(get_package_share_directory('crane_sc'))")
    out = subprocess.run([sys.executable, "-c", code], env=_env(prefix), capture_output=True, text=True, timeout=60,
                         check=True).stdout.split()
    assert Path(out[0]) == prefix and Path(out[1]) == prefix / "share" / "crane_sc", (kind, out)
    for exe in EXECUTABLES:
        path = prefix / "lib" / "crane_sc" / exe
        assert path.is_file() and os.access(path, os.X_OK), f"{kind}: {path} missing"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / "crane_sc").is_file()
    for rel in ("package.xml", "config/crane_sc.yaml", "launch/crane_sc.launch.py"):
        assert (prefix / "share" / "crane_sc" / rel).is_file(), f"{kind}: share/crane_sc/{rel} missing"


def test_a_generated_executable_starts_and_stops(layout, tmp_path):
    kind, prefix = layout
    proc = subprocess.Popen([str(prefix / "lib" / "crane_sc" / "sc_feedforward"), "--ros-args", "-p",
                             "formulation:=rc3"], env=_env(prefix), cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        lines = []
        for line in proc.stdout:          # "running" is logged by run_node once the node spins
            lines.append(line)
            if "running" in line:
                break
        assert any("rc3 with dt = 10 ms" in ln for ln in lines), (kind, "".join(lines))
        os.killpg(proc.pid, signal.SIGTERM)
        assert proc.wait(15.0) == 0, (kind, "".join(lines) + proc.stdout.read())
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10.0)


# ------------------------------------------------------------------------------------------- launch file
def _stub(monkeypatch):
    """Stand-ins for launch / launch_ros: record what the launch file builds."""
    class Obj:
        def __init__(self, *args, **kw):
            self.args, self.kw = args, kw

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    mods = {"launch": dict(LaunchDescription=Obj), "launch.actions": dict(DeclareLaunchArgument=Obj,
                                                                         OpaqueFunction=Obj),
            "launch.substitutions": dict(LaunchConfiguration=LaunchConfiguration),
            "launch_ros": {}, "launch_ros.actions": dict(Node=Obj)}
    for name, attrs in mods.items():
        m = types.ModuleType(name)
        m.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, m)


def launched_nodes(prefix: Path, monkeypatch, **arguments):
    """The Node actions the installed launch file creates for ``arguments`` (defaults from the file)."""
    path = prefix / "share" / "crane_sc" / "launch" / "crane_sc.launch.py"
    py_compile.compile(str(path), doraise=True)
    _stub(monkeypatch)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    spec = importlib.util.spec_from_file_location("crane_sc_launch", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    desc = mod.generate_launch_description()
    actions = desc.args[0]
    context = {a.args[0]: a.kw["default_value"] for a in actions if "default_value" in a.kw}
    context.update(arguments)
    opaque = [a for a in actions if "function" in a.kw][0]
    return [n.kw for n in opaque.kw["function"](context)]


def test_launch_file_names_installed_executables_and_params(installed, monkeypatch):
    prefix = installed
    nodes = launched_nodes(prefix, monkeypatch, controller="smc", use_sim_time="true")
    assert [n["executable"] for n in nodes] == list(NODE_NAMES)
    for n in nodes:
        assert n["package"] == "crane_sc" and (prefix / "lib" / "crane_sc" / n["executable"]).is_file()
        assert Path(n["parameters"][0]) == prefix / "share" / "crane_sc" / "config" / "crane_sc.yaml"
        assert Path(n["parameters"][0]).is_file()
    args = {n["executable"]: " ".join(n["ros_arguments"]) for n in nodes}
    assert "feedback_controller:mode:=smc" in args["feedback_controller"]
    assert "crane_sim:sim_time.publish_clock:=true" in args["crane_sim"]
    assert "trajectory_generator:use_sim_time:=true" in args["trajectory_generator"]


def test_the_launched_processes_run_the_graph(installed, ros, monkeypatch, tmp_path):  # noqa: F811
    """The five command lines the launch file describes (real time), from the installed executables."""
    prefix = installed
    nodes = launched_nodes(prefix, monkeypatch)
    cmd_rec = ros.recorder(Float64MultiArray, "/velocity_controller/commands", subscription_qos("commands"))
    ff_rec = ros.recorder(JointTrajectory, "/crane/feedforward", subscription_qos("feedforward"))
    env = _env(prefix)
    procs = []
    try:
        for n in nodes:
            cmd = [str(prefix / "lib" / "crane_sc" / n["executable"]), "--ros-args", "-r",
                   f"__node:={n['name']}", "--params-file", n["parameters"][0], *n["ros_arguments"]]
            log = open(tmp_path / f"{n['name']}.log", "w")
            procs.append(subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True))
            log.close()
        # the controller answers every estimate (zero until it tracks), the feedforward streams at rest
        assert ros.wait_for(lambda: len(cmd_rec) > 50 and len(ff_rec) > 50, 40.0), (len(cmd_rec), len(ff_rec))
        assert all(p.poll() is None for p in procs), [p.poll() for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        codes = []
        for p in procs:
            try:
                codes.append(p.wait(10.0))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                codes.append(p.wait(10.0))
    logs = {n["name"]: (tmp_path / f"{n['name']}.log").read_text()[-3000:] for n, c in zip(nodes, codes) if c != 0}
    assert codes == [0] * 5, (codes, logs)
