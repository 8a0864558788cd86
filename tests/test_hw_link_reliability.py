"""docs/reliability.md is checked, not trusted: every test a row names exists, and each
issue item a section claims has a row."""
from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "reliability.md"
REF = re.compile(r"`(tests/[\w/]+\.py)::(\w+)`")


def sections() -> dict[str, list[str]]:
    """Section heading -> its table rows (without header and rule)."""
    out: dict[str, list[str]] = {}
    current = None
    for line in DOC.read_text().splitlines():
        if line.startswith("## "):
            current = line[3:]
            out[current] = []
        elif current and line.startswith("| ") and not line.startswith(("| item", "| ---")):
            out[current].append(line)
    return out


def functions_in(path: str) -> set[str]:
    tree = ast.parse((ROOT / path).read_text())
    return {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}


def test_every_test_a_row_names_exists():
    rows = [r for rs in sections().values() for r in rs]
    assert rows
    for row in rows:
        refs = REF.findall(row)
        assert refs, f"a row names no test: {row[:80]}"
        for path, name in refs:
            assert name in functions_in(path), f"{path}::{name} does not exist"


def test_the_hardware_section_covers_items_7_and_9_to_16():
    (rows,) = [rs for title, rs in sections().items() if title.startswith("Hardware link")]
    items = {int(r.split("|")[1]) for r in rows}
    assert items == {7, 9, 10, 11, 12, 13, 14, 15, 16}


def test_the_campaign_section_covers_items_1_to_6_and_8():
    (rows,) = [rs for title, rs in sections().items() if title.startswith("Campaign isolation")]
    items = {int(r.split("|")[1]) for r in rows}
    assert items == {1, 2, 3, 4, 5, 6, 8}


def test_the_second_round_section_covers_items_1_to_11():
    (rows,) = [rs for title, rs in sections().items() if title.startswith("Second hardening")]
    items = {int(r.split("|")[1]) for r in rows}
    assert items == set(range(1, 12))


def test_the_watchdog_section_covers_items_1_to_7():
    (rows,) = [rs for title, rs in sections().items() if title.startswith("Watchdog stops")]
    items = {int(r.split("|")[1]) for r in rows}
    assert items == set(range(1, 8))


def test_the_issue_34_section_covers_items_1_to_16():
    (rows,) = [rs for title, rs in sections().items() if title.startswith("Every counted")]
    items = {int(r.split("|")[1]) for r in rows}
    assert items == set(range(1, 17))


def test_the_issue_35_rig_section_covers_items_1_and_2():
    (rows,) = [rs for title, rs in sections().items() if title.startswith("The rig and the bank")]
    items = {int(r.split("|")[1]) for r in rows}
    assert items == {1, 2}
