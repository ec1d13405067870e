"""Launch the crane_sc graph on a full ROS 2 Jazzy install (launch / launch_ros):

    ros2 launch crane_sc crane_sc.launch.py [controller:=sc|sc+lqr|smc] [use_sim_time:=true|false]
                                            [autostart:=true|false] [params_file:=/path/crane_sc.yaml]

Starts the five nodes (trajectory_generator, sc_feedforward, feedback_controller, swing_estimator, crane_sim)
with the installed share/crane_sc/config/crane_sc.yaml, the same as ``crane_bringup`` does without launch.
use_sim_time:=true makes crane_sim the /clock source in lockstep with the commands (sim_time.publish_clock) and
every other node follow /clock. Overrides are node-specific ``-p node:name:=value`` arguments, which win over the
node sections of the params file. Then send a plan, e.g.

    ros2 topic pub --once /crane/trajectory_request std_msgs/msg/String "{data: paper1}"

and stop / re-enable the controller with ``ros2 service call /feedback_controller/stop std_srvs/srv/Trigger`` and
``ros2 service call /feedback_controller/enable std_srvs/srv/SetBool "{data: true}"``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from crane_sc.registry import NODE_NAMES

PACKAGE = "crane_sc"
#: executables (console scripts installed to lib/crane_sc), one node each; node name = executable name
EXECUTABLES = NODE_NAMES
#: controller argument -> feedback_controller mode
CONTROLLERS = {"sc": "sc", "sc+lqr": "lqr", "smc": "smc"}
#: params file inside share/crane_sc
PARAMS_FILE = os.path.join("config", "crane_sc.yaml")


def _flag(context, name: str) -> bool:
    return LaunchConfiguration(name).perform(context).strip().lower() in ("true", "1", "yes")


def node_overrides(exe: str, controller: str, sim_time: bool, autostart: bool) -> list:
    """The ``-p node:name:=value`` ros arguments of one executable."""
    def p(name, value):
        return ["-p", f"{exe}:{name}:={value}"]
    args = p("sim_time.publish_clock", str(sim_time).lower()) if exe == "crane_sim" else \
        p("use_sim_time", str(sim_time).lower())
    if exe == "feedback_controller":
        args += p("mode", CONTROLLERS[controller]) + p("autostart", str(autostart).lower())
        if sim_time:   # crane_sim's lockstep waits for every answer: no coasting
            args += p("supervision.coast", "false")
    return args


def _nodes(context):
    controller = LaunchConfiguration("controller").perform(context)
    if controller not in CONTROLLERS:
        raise ValueError(f"controller must be one of {sorted(CONTROLLERS)}, got {controller!r}")
    params = LaunchConfiguration("params_file").perform(context)
    sim, autostart = _flag(context, "use_sim_time"), _flag(context, "autostart")
    exes = EXECUTABLES if _flag(context, "simulator") else tuple(e for e in EXECUTABLES if e != "crane_sim")
    return [Node(package=PACKAGE, executable=exe, name=exe, output="screen", emulate_tty=True,
                 parameters=[params], ros_arguments=node_overrides(exe, controller, sim, autostart))
            for exe in exes]


def generate_launch_description():
    share = get_package_share_directory(PACKAGE)
    return LaunchDescription([
        DeclareLaunchArgument("controller", default_value="sc+lqr", choices=sorted(CONTROLLERS),
                              description="feedback: sc (feedforward only), sc+lqr (Eq. 37-39), smc (Eq. 40-49)"),
        DeclareLaunchArgument("use_sim_time", default_value="false", choices=["true", "false"],
                              description="crane_sim publishes /clock in lockstep; the other nodes follow it"),
        DeclareLaunchArgument("autostart", default_value="true", choices=["true", "false"],
                              description="the feedback controller tracks as soon as its inputs are consistent "
                                          "(false: call ~/enable)"),
        DeclareLaunchArgument("simulator", default_value="true", choices=["true", "false"],
                              description="start crane_sim; false on a real crane (its driver publishes "
                                          "/joint_states and /rope_force and runs the velocity controller)"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(share, PARAMS_FILE),
                              description="node parameters (YAML)"),
        OpaqueFunction(function=_nodes),
    ])
