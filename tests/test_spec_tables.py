"""The constants printed in the normative documents are the code's: every table marked
`<!-- constants: module ... -->` (name | value | meaning) or `<!-- table: module.NAME -->`
(index | ... | value) in docs/*.md is parsed and compared with the named modules, so the text a
second implementation is written from cannot drift from the decoder."""
import ast
import importlib
import re
from pathlib import Path

import numpy as np
import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
MARK = re.compile(r"<!--\s*(constants|table):\s*(.*?)\s*-->")


def _tables() -> list[tuple[str, str, str, list[list[str]]]]:
    """(document, kind, argument, rows of cells) of every marked table."""
    out = []
    for doc in sorted(DOCS.glob("*.md")):
        lines = doc.read_text(encoding="utf-8").splitlines()
        for i, line in enumerate(lines):
            m = MARK.search(line)
            if not m:
                continue
            rows = []
            for row in lines[i + 3:]:            # after the header and separator rows
                if not row.startswith("|"):
                    break
                rows.append([c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]])
            out.append((doc.name, m.group(1), m.group(2), rows))
    return out


TABLES = _tables()


def _number(node):
    """Value of a literal expression: integers, lists, ^ as a power, unary minus."""
    if isinstance(node, ast.Constant) and isinstance(node.value, int):
        return node.value
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
        return -_number(node.operand)
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitXor):
        return _number(node.left) ** _number(node.right)
    if isinstance(node, ast.List):
        return [_number(e) for e in node.elts]
    raise ValueError(f"not a literal value: {ast.dump(node)}")


def parse_values(cell: str) -> list:
    """'14, 16384' -> [14, 16384]; '2^26' -> [67108864]; '2..8' -> [(2, 8)]; '[1, 2]' ->
    [[1, 2]]; '−469' (U+2212) -> [-469]."""
    text = cell.replace("−", "-").replace("`", "")
    m = re.fullmatch(r"\s*(-?\d+)\s*\.\.\s*(-?\d+)\s*", text)
    if m:
        return [(int(m.group(1)), int(m.group(2)))]
    tree = ast.parse(f"[{text}]", mode="eval").body
    return [_number(e) for e in tree.elts]


def _code_value(name: str, modules: list):
    for mod in modules:
        if hasattr(mod, name):
            v = getattr(mod, name)
            return v.tolist() if isinstance(v, np.ndarray) else v
    raise AssertionError(f"{name} is in no module of the table's marker")


def test_the_documents_have_their_tables():
    found = {(doc, kind) for doc, kind, _, _ in TABLES}
    for doc in ("bitstream.md", "geometry-coding.md", "motion-prediction.md",
                "colour-coding.md"):
        assert (doc, "constants") in found, doc
    assert ("geometry-coding.md", "table") in found       # SQUASH_KNOTS
    assert ("motion-prediction.md", "table") in found     # PARENTS


@pytest.mark.parametrize("doc,modules,rows", [(d, a, r) for d, k, a, r in TABLES
                                              if k == "constants"], ids=lambda x: str(x)[:40])
def test_constants_tables_match_the_code(doc, modules, rows):
    mods = [importlib.import_module(m) for m in modules.split()]
    assert rows, f"{doc}: empty constants table"
    for cells in rows:
        names = re.findall(r"`([A-Z][A-Z0-9_]*)`", cells[0])
        values = parse_values(cells[1])
        assert names, f"{doc}: row without a name: {cells}"
        if len(values) == 1:
            values = values * len(names)
        assert len(values) == len(names), f"{doc}: {cells[0]} has {len(values)} values"
        for name, value in zip(names, values):
            assert _code_value(name, mods) == value, f"{doc}: {name} is {value} in the text"


@pytest.mark.parametrize("doc,target,rows", [(d, a, r) for d, k, a, r in TABLES
                                             if k == "table"], ids=lambda x: str(x)[:40])
def test_value_tables_match_the_code(doc, target, rows):
    module, name = target.rsplit(".", 1)
    want = _code_value(name, [importlib.import_module(module)])
    assert [int(c[0]) for c in rows] == list(range(len(want))), f"{doc}: {name}'s indices"
    assert [parse_values(c[-1])[0] for c in rows] == list(want), f"{doc}: {name}"


def test_parser_reads_what_the_tables_print():
    assert parse_values("14, 16384") == [14, 16384]
    assert parse_values("2^26") == [1 << 26]
    assert parse_values("2..8") == [(2, 8)]
    assert parse_values("[[871, −469], [0, 1]]") == [[[871, -469], [0, 1]]]
    assert parse_values("0x9E3779B97F4A7C15") == [0x9E3779B97F4A7C15]
    with pytest.raises((ValueError, SyntaxError)):
        parse_values("see skeleton_model.py")
