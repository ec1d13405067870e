"""One rejection exception with a kind (crane_sc.interfaces.Rejected): every kind raised anywhere is declared in its
class's KINDS, so the nodes' counters, derived from those classes, cover every rejection (no ROS needed)."""
import ast
import os

from crane_estimator.runtime import MeasurementRejected
from crane_sc.interfaces import Rejected, rejection_kinds
from crane_sc.nodes.feedforward_matching import InputRejected
from crane_sc.nodes.feedforward_stream import ReferenceRejected

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))   # (test/unit/ -> the checkout)
CLASSES = {"MeasurementRejected": MeasurementRejected, "InputRejected": InputRejected,
           "ReferenceRejected": ReferenceRejected}
#: helpers that raise a rejection with a kind passed in: name -> (class, position of the kind argument)
HELPERS = {"_bad": (MeasurementRejected, 4), "_anomaly": (ReferenceRejected, 0)}


def _sources():
    for pkg in ("crane_sc", "crane_sim", "crane_estimator"):
        for dirpath, _, files in os.walk(os.path.join(ROOT, pkg)):
            for f in files:
                if f.endswith(".py"):
                    path = os.path.join(dirpath, f)
                    with open(path) as fh:
                        yield os.path.relpath(path, ROOT), ast.parse(fh.read())


def _name(func):
    return func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else None


def _assigned(func) -> dict:
    """name -> the string constants assigned to it in ``func`` (``kind = "a" if .. else "b"``)."""
    out = {}
    for node in ast.walk(func):
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            consts = [c.value for c in ast.walk(node.value) if isinstance(c, ast.Constant) and isinstance(c.value, str)]
            out.setdefault(node.targets[0].id, set()).update(consts)
    return out


def test_every_kind_raised_is_declared_by_its_class():
    from crane_sc.nodes.conversions import MessageError
    classes = dict(CLASSES, MessageError=MessageError)
    seen = set()
    for path, tree in _sources():
        for func in ast.walk(tree):
            if not isinstance(func, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            assigned, params = _assigned(func), {a.arg for a in func.args.args}
            for node in ast.walk(func):
                if not isinstance(node, ast.Call):
                    continue
                name = _name(node.func)
                if name in classes:
                    cls, pos = classes[name], 0
                elif name in HELPERS:
                    cls, pos = HELPERS[name]
                else:
                    continue
                if len(node.args) <= pos:
                    continue
                arg, where = node.args[pos], f"{path}:{node.lineno}"
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    kinds = {arg.value}
                elif isinstance(arg, ast.Name) and arg.id in assigned:
                    kinds = assigned[arg.id]
                elif isinstance(arg, ast.Name) and arg.id in params and func.name in HELPERS:
                    continue   # the helper passes its caller's kind on: checked at the call
                else:
                    raise AssertionError(f"{where}: {name} with a kind this test cannot check: {ast.unparse(arg)}")
                assert kinds and kinds <= set(cls.KINDS), f"{where}: {name}({sorted(kinds)}) not in {cls.KINDS}"
                seen.update((cls.__name__, k) for k in kinds)
    # and every declared kind is raised somewhere (no counter that can never count)
    declared = {(c.__name__, k) for c in classes.values() for k in c.KINDS}
    assert declared <= seen, declared - seen


def test_the_classes_share_one_base_and_the_counters_derive_from_them():
    from crane_sc.nodes.conversions import MessageError
    for cls in (MessageError, *CLASSES.values()):
        assert issubclass(cls, Rejected) and cls.KINDS
        exc = cls(cls.KINDS[0], "why")
        assert exc.kind == cls.KINDS[0] and str(exc) == "why" and isinstance(exc, ValueError)
    n = len(MessageError.KINDS)
    assert rejection_kinds(MessageError, "no_clock", MeasurementRejected)[:n + 1] == (*MessageError.KINDS, "no_clock")
    assert len(set(rejection_kinds(MessageError, ReferenceRejected))) == len(rejection_kinds(MessageError,
                                                                                             ReferenceRejected))
