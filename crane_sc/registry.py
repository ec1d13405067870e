"""The crane_sc nodes, listed once.

Every place that needs the list of nodes reads it here: setup.py (one console script per node, installed to
lib/crane_sc for ``ros2 run``), the launch file, ``crane_bringup`` (which processes it starts), ``crane_graph``
(which nodes it builds in one process), the README tables and the tests. A node's name is its executable's name,
its section in the parameters file and its ROS node name.

This module imports nothing beyond the standard library: setup.py reads it before any dependency is installed.
"""
from __future__ import annotations

import importlib
from typing import NamedTuple

__all__ = ["NodeEntry", "NODES", "NODE_NAMES", "VIEWERS", "VIEWER_NAMES", "GRAPH_EXECUTABLE", "GRAPH_ENTRY_POINT",
           "entry", "console_scripts"]


class NodeEntry(NamedTuple):
    name: str       #: node name = executable = parameters-file section
    module: str     #: the module with the node class and ``main`` (``python -m <module>`` runs the node)
    cls: str        #: the rclpy Node subclass; built without arguments it reads its parameters from --ros-args
    role: str       #: one line for the docs
    params: str     #: the ROS-free module with the node's parameter table ``SPECS`` and what it builds

    def load(self):
        """The node class (imports the module, and rclpy with it)."""
        return getattr(importlib.import_module(self.module), self.cls)

    def specs(self) -> tuple:
        """The node's parameter table (ROS-free: the params module needs no rclpy)."""
        return importlib.import_module(self.params).SPECS


#: in the order of the data flow: plan -> feedforward -> feedback -> plant -> estimate
NODES = (
    NodeEntry("trajectory_generator", "crane_sc.nodes.trajectory_generator", "TrajectoryGenerator",
              "plans load goals and the paper's trajectories, streams the reference z_d",
              "crane_sc.nodes.generator_params"),
    NodeEntry("sc_feedforward", "crane_sc.nodes.sc_feedforward", "ScFeedforward",
              "servo-constraint inverse of the reference: feedforward input and desired state",
              "crane_sc.nodes.feedforward_params"),
    NodeEntry("feedback_controller", "crane_sc.nodes.feedback_controller", "FeedbackController",
              "SC, SC+LQR or SMC on the state estimate; watchdog, supervision, stops; velocity commands",
              "crane_sc.nodes.feedback_params"),
    NodeEntry("swing_estimator", "crane_estimator.node", "SwingEstimatorNode",
              "UKF of the swing from rope length and rope force (and a swing sensor if there is one)",
              "crane_estimator.params"),
    NodeEntry("crane_sim", "crane_sim.node", "CraneSimNode",
              "the simulated crane behind a ros2_control driver's interface", "crane_sim.params"),
)
NODE_NAMES = tuple(n.name for n in NODES)
#: nodes that only look at the graph: not part of the control loop (crane_graph does not run them, their failure
#: never stops the crane); ``crane_bringup --markers`` (or ``--bag``) starts them as processes of their own
VIEWERS = (
    NodeEntry("crane_markers", "crane_sc.nodes.crane_markers", "CraneMarkers",
              "visualization_msgs/MarkerArray of the crane for RViz and Foxglove (rail, trolley, rope, loads, plan)",
              "crane_sc.nodes.markers_params"),
)
VIEWER_NAMES = tuple(n.name for n in VIEWERS)
#: the one-process graph: every node above (or those not left out) on one executor (crane_sc.nodes.one_process)
GRAPH_EXECUTABLE = "crane_graph"
GRAPH_ENTRY_POINT = "crane_sc.nodes.one_process:main"


def entry(name: str) -> NodeEntry:
    """The entry of node ``name``; KeyError naming the known nodes."""
    for n in NODES + VIEWERS:
        if n.name == name:
            return n
    raise KeyError(f"unknown node {name!r} (crane_sc nodes: {', '.join(NODE_NAMES + VIEWER_NAMES)})")


def console_scripts() -> list:
    """setup.py's console scripts of the nodes and the one-process graph (``name = module:main``)."""
    return [f"{n.name} = {n.module}:main" for n in NODES + VIEWERS] + [f"{GRAPH_EXECUTABLE} = {GRAPH_ENTRY_POINT}"]
