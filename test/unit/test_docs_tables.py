"""The README's topic and parameter tables are the ones crane_sc.docs_tables generates from the code."""
import importlib
import re
from pathlib import Path

from crane_sc import docs_tables
from crane_sc.registry import VIEWER_NAMES, entry
from crane_sc.interfaces import NODE_NAMES, TOPICS

REPO = Path(__file__).resolve().parents[2]   # (ROS-free: not from ros_harness)

README = REPO / "README.md"


def _names(table: str) -> set:
    """Parameter / topic names in the first column of a generated table."""
    return {n for n in re.findall(r"^\| `([^`]+)`", table, re.M) if "*" not in n}   # not the summary row


def test_every_topic_and_every_declared_parameter_has_a_row():
    gen = docs_tables.blocks()
    assert list(gen) == ["topics", "params:shared"] + [f"params:{n}" for n in NODE_NAMES + VIEWER_NAMES]
    assert _names(gen["topics"]) == {t.name for t in TOPICS.values()}
    shared = _names(gen["params:shared"])
    for node in NODE_NAMES + VIEWER_NAMES:
        declared = {s.name for s in importlib.import_module(entry(node).module).SPECS}
        own = _names(gen[f"params:{node}"])
        # every declared parameter is in the node's table or in the shared table (which the node's table names)
        assert declared <= own | shared, declared - own - shared
        assert own <= declared, own - declared
        if declared & shared:
            assert "the shared parameters" in gen[f"params:{node}"]


def test_a_cell_cannot_break_the_table():
    row = docs_tables._row(docs_tables._shared()["limits.phi_max"][1])
    assert "\\|swing angle phi\\|" in row[-1]               # |x| escaped: no extra columns
    assert docs_tables._cell("'<event> <plan id>'") == "'&lt;event> &lt;plan id>'"   # no HTML tag
    assert docs_tables._cell("lqr.*") == "lqr.\\*"


def test_replace_and_check_find_a_stale_block(tmp_path):
    gen = docs_tables.blocks()
    stale = "intro\n" + "".join(f"<!-- BEGIN {n} -->\nold\n<!-- END {n} -->\n\n" for n in gen) + "outro\n"
    assert len(docs_tables.check(stale)) == len(gen)         # every block differs
    fresh = docs_tables.replace_blocks(stale, gen)
    assert docs_tables.check(fresh) == [] and fresh.startswith("intro\n") and fresh.endswith("outro\n")
    edited = fresh.replace("| `crane.tau_s` | `0.03` |", "| `crane.tau_s` | `0.04` |")
    assert docs_tables.check(edited) == ["params:shared: differs from the code (python -m crane_sc.docs_tables "
                                         "--write README.md)"]
    f = tmp_path / "README.md"
    f.write_text(stale)
    assert docs_tables.main(["--check", str(f)]) == 1
    assert docs_tables.main(["--write", str(f)]) == 0 and f.read_text() == fresh
    assert docs_tables.main(["--check", str(f)]) == 0


def test_readme_tables_match_the_code():
    text = README.read_text(encoding="utf-8")
    # (a README without the markers fails too: the tables must be there to be checked)
    assert "<!-- BEGIN " in text, ("README.md has lost its generated-table markers: paste the output of "
                                   "`python -m crane_sc.docs_tables` into it (the blocks carry their markers)")
    problems = docs_tables.check(text)
    assert not problems, "README.md: " + "; ".join(problems) + " - run python -m crane_sc.docs_tables --write README.md"
