"""The crane's picture without ROS (crane_sc.viz.scene, issue 14): geometry of Eq. 50 in the view frame (z up),
limit violations in red with their text, sizes that scale with the crane, nothing drawn that is not known."""
import math

import pytest

from crane_sc.core.params import Limits
from crane_sc.viz.scene import SceneInput, scene, violations

LAB = Limits()                                         # rail 0-20 m, rope 3-12 m
BIG = Limits(s=(0.0, 40.0), l=(2.0, 20.0))


def by_name(shapes):
    out = {}
    for sh in shapes:
        out.setdefault(sh.name, []).append(sh)
    return out


def test_rope_and_load_follow_eq_50_with_z_up():
    y = (10.0, 5.0, 0.1)
    shapes = by_name(scene(LAB, (-0.5, 20.5), SceneInput(measured=((10.0, 5.0), (0.0, 0.0)), estimate=y)))
    (rope,), (load,), (trolley,) = shapes["rope"], shapes["load"], shapes["trolley"]
    assert rope.points[0] == (10.0, 0.0) and trolley.points[0] == (10.0, 0.0)
    assert rope.points[1] == pytest.approx((10.0 + 5.0 * math.sin(0.1), -5.0 * math.cos(0.1)))
    assert load.points[0] == rope.points[1]
    assert [s.points[0][0] for s in shapes["end_stops"]] == [-0.5, 20.5]
    assert shapes["rail"][0].points == ((0.0, 0.0), (20.0, 0.0))
    assert "violations" not in shapes and "load_true" not in shapes and "load_desired" not in shapes


def test_true_desired_and_path_are_drawn_when_known():
    inp = SceneInput(estimate=(10.0, 5.0, 0.0), true=(10.0, 5.0, 0.02), desired=(11.0, 6.0),
                     path=((10.0, -5.0), (12.0, -6.0)))
    shapes = by_name(scene(LAB, (0.0, 20.0), inp))
    assert shapes["load_desired"][0].points[0] == (11.0, -6.0)                 # z down -> z up
    assert shapes["load_true"][0].points[0] == pytest.approx((10.0 + 5.0 * math.sin(0.02), -5.0 * math.cos(0.02)))
    assert shapes["planned_path"][0].points == ((10.0, -5.0), (12.0, -6.0))


def test_without_an_estimate_the_rope_hangs_straight_and_grey_and_no_load_is_drawn():
    shapes = by_name(scene(LAB, (0.0, 20.0), SceneInput(measured=((4.0, 6.0), (0.0, 0.0)))))
    rope = shapes["rope"][0]
    assert rope.points == ((4.0, 0.0), (4.0, -6.0)) and rope.color[:3] == (0.55, 0.55, 0.6)
    assert "load" not in shapes
    assert set(by_name(scene(LAB, (0.0, 20.0), SceneInput()))) == {"rail", "end_stops"}


@pytest.mark.parametrize("inp, text", [
    (SceneInput(measured=((20.3, 5.0), (0.0, 0.0))), "trolley s 20.300 m outside [0, 20]"),
    (SceneInput(measured=((10.0, 12.5), (0.0, 0.0))), "rope l 12.500 m outside [3, 12]"),
    (SceneInput(measured=((10.0, 5.0), (3.2, 0.0))), "trolley speed 3.200 m/s outside [-3, 3]"),
    (SceneInput(measured=((10.0, 5.0), (0.0, 0.0)), estimate=(10.0, 5.0, -0.25)), "swing -0.250 rad outside"),
])
def test_a_broken_limit_turns_trolley_and_rope_red_with_its_text(inp, text):
    assert any(v.startswith(text) for v in violations(LAB, inp)), violations(LAB, inp)
    shapes = by_name(scene(LAB, (0.0, 20.0), inp))
    assert text in shapes["violations"][0].text
    assert shapes["trolley"][0].color == shapes["rope"][0].color == shapes["violations"][0].color


def test_sizes_scale_with_the_crane():
    inp = SceneInput(estimate=(10.0, 5.0, 0.0))
    lab, big = by_name(scene(LAB, (0.0, 20.0), inp)), by_name(scene(BIG, (0.0, 40.0), inp))
    assert big["load"][0].size == pytest.approx(2.0 * lab["load"][0].size)
    assert lab["load"][0].size == pytest.approx(0.02 * 20.0)
