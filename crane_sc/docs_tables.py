"""The README's topic and parameter tables, generated from the code so that they cannot drift.

Sources: the topic table from crane_sc.interfaces.TOPICS (name, parameter key, type, who publishes and who
subscribes, contents, QoS of both ends); one parameter table per node from its ``SPECS`` (crane_sc.nodes.parameters
ParamSpec rows: name, default, range or choices, read-only, description with SI unit); the rows every node shares
(crane_sc.nodes.parameters.CRANE_SPECS, LIMIT_SPECS) once in their own table. The tables come from the nodes'
ROS-free params modules (crane_sc.registry NodeEntry.params): no rclpy needed.

In README.md each table sits between marker comments, ``<!-- BEGIN topics -->`` ... ``<!-- END topics -->``,
``<!-- BEGIN params:shared -->`` ... and ``<!-- BEGIN params:<node> -->`` ...; test/unit/test_docs_tables.py checks
that the text between them is exactly what this module generates.

    python -m crane_sc.docs_tables                  # print every block with its markers
    python -m crane_sc.docs_tables --check README.md   # exit 1 and name the blocks that differ
    python -m crane_sc.docs_tables --write README.md   # replace the blocks in place (markers must exist)
"""
from __future__ import annotations

import argparse
import dataclasses
import re
import sys

from .interfaces import NODE_NAMES, REQUEST_GRAMMAR, STATUS_EVENTS, TOPICS, QosIntent
from .registry import NODES, VIEWER_NAMES, VIEWERS

#: every node with a parameter table: the graph's, then the viewers
_TABLED = NODE_NAMES + VIEWER_NAMES

__all__ = ["topic_table", "shared_table", "param_table", "blocks", "extract_blocks", "replace_blocks",
           "check", "main"]

_SHARED_GROUPS = {"crane": "crane.*", "limits": "limits.*, hardware.*"}


def _cell(text: str) -> str:
    """Plain text as one markdown table cell (backslashes, pipes, asterisks and the '<' of a tag escaped)."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*").replace("<", "&lt;")


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, str):
        return v if v else '""'
    return repr(v)


def _code(v) -> str:
    return f"`{_value(v)}`"


def _qos(q: QosIntent) -> str:
    return f"{q.reliability.replace('_', ' ')}, {q.durability.replace('_', ' ')}, depth {q.depth}"


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _contents(text: str) -> str:
    """A topic's contents cell, with the names of the grammar and event tables expanded."""
    rules = [" ".join(ln.split()) for ln in REQUEST_GRAMMAR.splitlines() if ":=" in ln and not ln.startswith("request")]
    text = _cell(text.replace("see REQUEST_GRAMMAR", "REQUEST_GRAMMAR").replace("STATUS_EVENTS", "STATUS_EVENTS:"))
    text = text.replace("REQUEST_GRAMMAR", "; ".join("`" + r.replace("|", "\\|") + "`" for r in rules))
    return text.replace("STATUS_EVENTS:", ", ".join(STATUS_EVENTS))


def topic_table() -> str:
    """Every topic of the interface contract."""
    rows = []
    for t in TOPICS.values():
        qos = _qos(t.pub_qos) if t.pub_qos == t.sub_qos else f"pub: {_qos(t.pub_qos)}; sub: {_qos(t.sub_qos)}"
        rows.append([f"`{t.name}` (`topics.{t.key}`)", f"`{t.msg_type}`",
                     _cell(", ".join(t.publishers) + " -> " + ", ".join(t.subscribers)), _contents(t.contents),
                     _cell(qos)])
    return _table(["topic (parameter)", "type", "publishers -> subscribers", "contents (SI units)", "QoS"], rows)


def _node_specs() -> dict:
    """node name -> its SPECS tuple (the ROS-free params modules of crane_sc.registry)."""
    return {n.name: n.specs() for n in NODES + VIEWERS}


def _shared() -> dict:
    """name -> (group, ParamSpec) of the rows the nodes share."""
    from .nodes.parameters import CRANE_SPECS, LIMIT_SPECS
    return {s.name: (group, s) for group, specs in (("crane", CRANE_SPECS), ("limits", LIMIT_SPECS))
            for s in specs}


def _is_shared(spec) -> bool:
    """A shared row as declared (a node may only make it read-only)."""
    hit = _shared().get(spec.name)
    return hit is not None and dataclasses.replace(spec, read_only=hit[1].read_only) == hit[1]


def _is_topic(spec) -> bool:
    from .nodes.parameters import topic_spec
    key = spec.name[len("topics."):]
    return spec.name.startswith("topics.") and key in TOPICS and spec == topic_spec(key)


def _range(s) -> str:
    if s.choices is not None:
        return "one of " + ", ".join(f"`{c}`" for c in s.choices)
    if s.range is not None:
        return f"[{_value(s.range[0])}, {_value(s.range[1])}]"
    return ""


def _row(s, read_only: str | None = None) -> list:
    ro = ("yes" if s.read_only else "") if read_only is None else read_only
    return [f"`{s.name}`", _code(s.default), _range(s), ro, _cell(s.description)]


_HEADER = ["parameter", "default", "range", "read-only", "description"]


def shared_table() -> str:
    """The shared rows (Table 1 crane parameters, Table 2 limits, hardware ratings) with the nodes declaring them."""
    specs = _node_specs()
    declared = {name: {s.name: s for s in sp} for name, sp in specs.items()}
    groups = {g: [n for n in _TABLED if any(_is_shared(s) and _shared()[s.name][0] == g for s in specs[n])]
              for g in _SHARED_GROUPS}
    lines = ["Declared by " + "; ".join(f"`{_SHARED_GROUPS[g].replace(', ', '`, `')}`: {', '.join(nodes)}"
                                        for g, nodes in groups.items()) + ".", "", ""]
    rows = []
    for name, (group, s) in _shared().items():
        nodes = [n for n in groups[group] if name in declared[n]]
        ro = [n for n in nodes if declared[n][name].read_only]
        cell = "yes" if ro and len(ro) == len(nodes) else ("in " + ", ".join(ro) if ro else "")
        rows.append(_row(s, cell))
    return "\n".join(lines) + _table(_HEADER, rows)


def param_table(node: str) -> str:
    """Parameters of ``node`` (its own rows; topic names and shared rows summarised)."""
    specs = _node_specs()[node]
    rows = [_row(s) for s in specs if not _is_shared(s) and not _is_topic(s)]
    for s in specs:
        if _is_topic(s):
            t = TOPICS[s.name[len("topics."):]]
            rows.append([f"`{s.name}`", _code(s.default), "", "yes" if s.read_only else "",
                         f"name of the `{t.msg_type}` topic (topic table)"])
    groups = [g for g in _SHARED_GROUPS if any(_is_shared(s) and _shared()[s.name][0] == g for s in specs)]
    if groups:
        rows.append([", ".join(f"`{p}`" for g in groups for p in _SHARED_GROUPS[g].split(", ")), "", "", "",
                     "the shared parameters (shared table)"])
    return _table(_HEADER, rows)


def blocks() -> dict:
    """marker name -> generated markdown, in README order."""
    out = {"topics": topic_table(), "params:shared": shared_table()}
    out.update({f"params:{n}": param_table(n) for n in _TABLED})
    return out


def _pattern(name: str):
    return re.compile(r"(<!-- BEGIN " + re.escape(name) + r" -->)(.*?)(<!-- END " + re.escape(name) + r" -->)", re.S)


def extract_blocks(text: str) -> dict:
    """marker name -> the text between its BEGIN / END markers, for the blocks present in ``text``."""
    out = {}
    for name in blocks():
        m = _pattern(name).search(text)
        if m:
            out[name] = m.group(2).strip("\n")
    return out


def replace_blocks(text: str, generated: dict) -> str:
    """``text`` with every present block replaced by ``generated[name]``."""
    for name, body in generated.items():
        text = _pattern(name).sub(lambda m, b=body: m.group(1) + "\n" + b + "\n" + m.group(3), text)
    return text


def check(text: str) -> list:
    """Problems of ``text`` against the generated blocks: missing markers and blocks that differ."""
    gen, have = blocks(), extract_blocks(text)
    return ([f"{name}: markers missing" for name in gen if name not in have]
            + [f"{name}: differs from the code (python -m crane_sc.docs_tables --write README.md)"
               for name in gen if name in have and have[name].strip() != gen[name].strip()])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crane_sc.docs_tables", description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--check", metavar="README", help="exit 1 if the file's blocks differ from the code")
    g.add_argument("--write", metavar="README", help="replace the blocks of the file (their markers must exist)")
    args = ap.parse_args(argv)
    if args.check or args.write:
        path = args.check or args.write
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        if args.write:
            new = replace_blocks(text, blocks())
            with open(path, "w", encoding="utf-8") as fh:
                fh.write(new)
        problems = check(new if args.write else text)
        for p in problems:
            print(f"{path}: {p}", file=sys.stderr)
        return 1 if problems else 0
    for name, body in blocks().items():
        print(f"<!-- BEGIN {name} -->\n{body}\n<!-- END {name} -->\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
