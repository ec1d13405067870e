"""The RViz config and the Foxglove layout in docs/ (issue 14) against the contract: every topic they show exists
with the type the display needs, every message field a plot reads exists, the fixed frame is the markers' frame,
and the RViz subscriptions' QoS is compatible with the publishers'. (Neither viewer can be installed here, so what
is checked is that they are pointed at the right things.)"""
import importlib
import json
import re

import yaml

from crane_sc.interfaces import TOPICS, VIEW_FRAME
from ros_harness import REPO

BY_NAME = {t.name: t for t in TOPICS.values()}


def _message_class(msg_type: str):
    pkg, _, name = msg_type.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _has_field(msg_type: str, path: str) -> bool:
    """``path`` (e.g. "points[0].positions[1]") names a field of ``msg_type``'s message (rosidl field types:
    "double", "sequence<double>", "std_msgs/Header", "sequence<trajectory_msgs/JointTrajectoryPoint>")."""
    cls = _message_class(msg_type)
    for part in path.split("."):
        name, _, index = part.partition("[")
        types = {} if cls is None else cls.get_fields_and_field_types()
        if name not in types:
            return False
        ftype = types[name]
        if index:
            m = re.fullmatch(r"sequence<([^,>]+)(, \d+)?>|([^\[]+)\[\d+\]", ftype)
            if m is None:
                return False
            ftype = m.group(1) or m.group(3)
        cls = _message_class(ftype.replace("/", "/msg/", 1)) if "/" in ftype else None
    return True


def test_the_rviz_config_shows_the_markers_and_the_path_in_the_crane_frame():
    cfg = yaml.safe_load((REPO / "docs" / "crane_sc.rviz").read_text())
    vm = cfg["Visualization Manager"]
    assert vm["Global Options"]["Fixed Frame"] == VIEW_FRAME and vm["Views"]["Current"]["Target Frame"] == VIEW_FRAME
    kinds = {"rviz_default_plugins/MarkerArray": "visualization_msgs/msg/MarkerArray",
             "rviz_default_plugins/Path": "nav_msgs/msg/Path"}
    shown = {}
    for d in vm["Displays"]:
        if d["Class"] in kinds:
            t = BY_NAME[d["Topic"]["Value"]]
            assert t.msg_type == kinds[d["Class"]], d
            # a transient-local reader needs a transient-local writer (the viewers' QoS is latched)
            assert d["Topic"]["Durability Policy"].lower().replace(" ", "_") == t.pub_qos.durability, d
            assert d["Topic"]["Reliability Policy"].lower() == t.pub_qos.reliability, d
            shown[t.key] = d["Name"]
    assert set(shown) == {"markers", "planned_path"}, shown


def test_the_foxglove_layout_reads_fields_that_exist():
    layout = json.loads((REPO / "docs" / "foxglove_layout.json").read_text())
    panels = layout["configById"]
    assert panels["3D!crane"]["followTf"] == VIEW_FRAME
    assert set(panels["3D!crane"]["topics"]) == {TOPICS["markers"].name, TOPICS["planned_path"].name}
    # every panel of configById is placed in the layout tree
    placed = set(re.findall(r'"([A-Za-z0-9]+![A-Za-z0-9]+)"', json.dumps(layout["layout"])))
    assert placed == set(panels), (placed, set(panels))
    paths = [p["value"] for cfg in panels.values() for p in cfg.get("paths", ())]
    assert len(paths) >= 7
    for path in paths:
        topic, _, field = path.partition(".")
        assert topic in BY_NAME, path
        assert _has_field(BY_NAME[topic].msg_type, field), path
