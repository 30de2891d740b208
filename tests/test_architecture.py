"""The package layout the Architecture issue asks for, checked so that it stays that way: stage subpackages
whose docstrings are their tables of contents, few modules at the root, no oversized module, and
docs/ARCHITECTURE.md naming every module that exists."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "src" / "napari_skinps"
MODULES = sorted(p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts)
SUBPACKAGES = sorted(p.parent for p in PKG.glob("*/__init__.py"))


def test_root_is_small_and_stages_are_subpackages():
    root_modules = [p.name for p in PKG.glob("*.py")]
    assert len(root_modules) <= 10, root_modules
    stages = {p.name for p in SUBPACKAGES} - {"_widgets", "_napari", "cli"}
    assert len(stages) >= 8, stages


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_no_module_over_500_lines(path):
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= 500, f"{path.relative_to(PKG)} has {n} lines"


@pytest.mark.parametrize("pkg", SUBPACKAGES, ids=lambda p: p.name)
def test_subpackage_docstring_is_its_table_of_contents(pkg):
    doc = ast.get_docstring(ast.parse((pkg / "__init__.py").read_text(encoding="utf-8"))) or ""
    assert doc, f"{pkg.name}/__init__.py has no docstring"
    members = [p.stem for p in pkg.glob("*.py") if p.name != "__init__.py"]
    members += [p.name for p in pkg.iterdir() if (p / "__init__.py").exists()]
    missing = [m for m in members if m not in doc]
    assert not missing, f"{pkg.name}/__init__.py docstring does not list {missing}"


def _documented_tree() -> dict[str, set[str]]:
    """{package path ('' = root): module file names} from the code block under "## Stage map"."""
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text(encoding="utf-8")
    block = re.search(r"## Stage map\s+```text\n(.*?)```", text, re.S).group(1)
    tree: dict[str, set[str]] = {"": set()}
    current = ""
    for line in block.splitlines():
        if not line.strip():
            continue
        head = line.split()[0]
        if not line.startswith(" "):
            if head.endswith("/"):
                current = head.rstrip("/")
                tree.setdefault(current, set())
                continue
            current = ""
            tree[""].add(head)
            continue
        tree[current].update(re.findall(r"(?<![\w/.])(\w+\.py)\b", line))
    return tree


def test_architecture_doc_matches_the_tree():
    actual: dict[str, set[str]] = {}
    for p in MODULES:
        pkg = str(p.parent.relative_to(PKG)).replace(".", "")
        if p.name == "__init__.py" and pkg:
            continue
        actual.setdefault(pkg, set()).add(p.name)
    documented = _documented_tree()
    assert set(documented) == set(actual), (set(actual) ^ set(documented))
    for pkg, names in actual.items():
        assert documented[pkg] == names, f"{pkg or 'root'}: missing {names - documented[pkg]}, " \
                                         f"gone {documented[pkg] - names}"
