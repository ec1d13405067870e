"""config/real_crane.yaml (the example of docs/real_crane.md) and config/industrial_crane.yaml (the shipped 5 t
crane) are accepted by every node, and no key is a typo."""
import importlib

import pytest
import yaml

from crane_sc.registry import entry
from crane_sc.interfaces import NODE_NAMES
from ros_harness import REPO, node_classes, node_in_context

REAL = REPO / "config" / "real_crane.yaml"
INDUSTRIAL = REPO / "config" / "industrial_crane.yaml"


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def _sections(path) -> dict:
    """section (/** or node name) -> {parameter: value}."""
    return {sec: _flatten(body["ros__parameters"]) for sec, body in yaml.safe_load(path.read_text()).items()}


def _declared(node: str) -> set:
    return {s.name for s in importlib.import_module(entry(node).module).SPECS} | {"use_sim_time"}


def _construct(node: str, ros_args):
    """The node object built in a fresh context whose global arguments are ``ros_args`` (as ros2 run gives)."""
    return node_in_context(node_classes()[node], ros_args)


@pytest.mark.parametrize("path", [REAL, INDUSTRIAL, REPO / "config" / "crane_sc.yaml"], ids=lambda p: p.name)
def test_every_key_is_declared_by_a_node_it_reaches(path):
    """ROS ignores an undeclared key silently; a typo would leave the default in force on the crane."""
    secs = _sections(path)
    assert set(secs) <= {"/**", *NODE_NAMES}, set(secs)
    every = set().union(*(_declared(n) for n in NODE_NAMES))
    assert not set(secs.get("/**", {})) - every, set(secs["/**"]) - every
    for node in NODE_NAMES:
        extra = set(secs.get(node, {})) - _declared(node)
        assert not extra, f"{path.name}: {node} does not declare {sorted(extra)}"


@pytest.mark.parametrize("path", [REAL, INDUSTRIAL], ids=lambda p: p.stem)
@pytest.mark.parametrize("node", NODE_NAMES)
def test_the_crane_file_loads_into_the_node(node, path):
    """Declaration accepts every value (ranges, types, cross-field rules, hardware limits); the values in force are
    the file's (node section over /**)."""
    secs = _sections(path)
    want = {k: v for k, v in {**secs["/**"], **secs.get(node, {})}.items() if k in _declared(node)}
    with _construct(node, ["--params-file", str(path)]) as n:
        got = {k: n.get_parameter(k).value for k in want}
    got = {k: list(v) if not isinstance(v, (str, bool, int, float)) else v for k, v in got.items()}
    assert got == want


def test_rope_force_remapping_of_the_guide_reaches_the_estimator():
    """docs/real_crane.md: with the default topic names, remap /rope_force to the broadcaster's ~/wrench."""
    with _construct("swing_estimator", ["--params-file", str(REPO / "config" / "crane_sc.yaml"),
                                        "-r", "/rope_force:=/force_torque_sensor_broadcaster/wrench"]) as n:
        topics = {s.topic_name for s in n.subscriptions}
    assert "/force_torque_sensor_broadcaster/wrench" in topics and "/rope_force" not in topics


def test_controllers_yaml_of_the_guide_matches_the_crane_sc_config():
    """docs/real_crane_controllers.yaml (ros2_control) and config/real_crane.yaml describe the same interface:
    update rate, controller name = command topic, joint order, broadcaster topic = topics.rope_force."""
    from crane_sc.interfaces import COMMAND_JOINTS, TOPICS
    ctl = yaml.safe_load((REPO / "docs" / "real_crane_controllers.yaml").read_text())
    cm = ctl["controller_manager"]["ros__parameters"]
    shared = _sections(REAL)["/**"]
    assert float(cm["update_rate"]) == shared["rate_hz"]
    assert cm["velocity_controller"]["type"] == "velocity_controllers/JointGroupVelocityController"
    assert TOPICS["commands"].name == "/velocity_controller/commands"   # ~/commands of the controller's name
    assert tuple(ctl["velocity_controller"]["ros__parameters"]["joints"]) == COMMAND_JOINTS
    ft = [name for name, c in cm.items() if isinstance(c, dict) and c.get("type") ==
          "force_torque_sensor_broadcaster/ForceTorqueSensorBroadcaster"]
    assert [f"/{name}/wrench" for name in ft] == [shared["topics.rope_force"]]   # it publishes on ~/wrench
    assert ctl[ft[0]]["ros__parameters"]["frame_id"]                            # required, not empty


@pytest.mark.parametrize("old", ["process_noise.phi", "measurement_noise.rope_force"])
def test_a_parameter_renamed_with_new_units_is_refused_by_name(old):
    """Issue 11 gave the estimator's noise units that scale with the crane (process_noise.load_accel in m/s^2 on the
    load, measurement_noise.rope_force_relative as a fraction of m g). ROS would ignore a file that still sets the
    old names and leave the defaults in force without a word; the node refuses to start and names the new one."""
    from crane_sc.nodes.parameters import ConfigurationError

    with pytest.raises(ConfigurationError, match=rf"{old} \(now "):
        with _construct("swing_estimator", ["-p", f"{old}:=0.5"]):
            pass
