"""crane-sc op lifecycle when DDS loses a new client's request or answer (seen in CI): the node's state decides -
the transition took place (ok), or nothing happened (asked once more) - and a transition to the state the node is
in already is refused without asking. The services are stubbed: what is tested is the tool's reasoning."""
import pytest
from lifecycle_msgs.srv import ChangeState, GetState

from crane_sc.cli import op


class _Node:
    """A managed node's answers: its state, and for each ChangeState call whether it is lost before or after."""

    def __init__(self, state, change_fates):
        self.state, self.fates, self.changes = state, list(change_fates), 0

    def call(self, s, typ, name, request, quiet=False, attempts=1):
        if typ is GetState:
            res = GetState.Response()
            res.current_state.label = self.state
            return res
        self.changes += 1
        fate = self.fates.pop(0)
        if fate in ("done", "answer lost"):
            self.state = op._REACHES[{v: k for k, v in op._TRANSITIONS.items()}[request.transition.id]]
        if fate == "answer lost" or fate == "request lost":
            return None
        res = ChangeState.Response()
        res.success = True
        return res


@pytest.mark.parametrize("fates, ok, changes, text", [
    (["done"], True, 1, "deactivate: ok\n"),
    (["answer lost"], True, 1, "ok (its answer was lost"),
    (["request lost", "done"], True, 2, "deactivate: ok\n"),
    (["request lost", "request lost"], False, 2, "no answer within 5 s (the node is active)"),
])
def test_a_lost_request_or_answer_is_judged_by_the_nodes_state(monkeypatch, capsys, fates, ok, changes, text):
    node = _Node("active", fates)
    monkeypatch.setattr(op, "_call", node.call)
    session = type("S", (), {"timeout": 5.0})()
    assert op._transition(session, "deactivate") is ok
    assert node.changes == changes and text in capsys.readouterr().out


def test_a_transition_to_the_state_the_node_is_in_is_refused_without_asking(monkeypatch, capsys):
    node = _Node("active", [])
    monkeypatch.setattr(op, "_call", node.call)
    assert op._transition(type("S", (), {"timeout": 5.0})(), "activate") is False
    assert node.changes == 0 and "refused (the node is active already)" in capsys.readouterr().out
