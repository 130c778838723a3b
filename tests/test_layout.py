"""The package layout: core <- engine <- gym, no cycles, at most 9 import floors, one concept a module."""

from __future__ import annotations

import pathlib

import pytest
from import_map import cycles, graph, longest_chain

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "safe_joints"
LAYERS = {"core": 0, "engine": 1, "gym": 2}


@pytest.fixture(scope="module")
def imports() -> dict[str, set[str]]:
    return graph(PACKAGE)


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


def test_no_import_cycles(imports):
    assert cycles(imports) == []


def test_the_longest_import_chain_has_at_most_nine_modules(imports):
    chain = longest_chain(imports)
    assert len(chain) <= 9, " -> ".join(chain)


def test_layers_import_only_the_layers_below(imports):
    backwards = [(m, d) for m, deps in imports.items() for d in deps
                 if _layer(m) is not None and _layer(d) is not None and _layer(d) > _layer(m)]
    assert backwards == []


def test_subpackage_inits_import_nothing(imports):
    assert {m: imports[m] for m in ("safe_joints.core", "safe_joints.engine", "safe_joints.gym")} == {
        "safe_joints.core": set(), "safe_joints.engine": set(), "safe_joints.gym": set()}


def _code_lines(path: pathlib.Path) -> int:
    """Lines of ``path`` outside docstrings (a class's documentation is not implementation)."""
    import ast

    source = path.read_text()
    doc = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(
                    first.value.value, str):
                doc.update(range(first.lineno, first.end_lineno + 1))
    return len(source.splitlines()) - len(doc)


def test_every_module_has_at_most_300_lines_of_code():
    long = {str(p.relative_to(ROOT)): n for p in PACKAGE.rglob("*.py") if (n := _code_lines(p)) > 300}
    assert long == {}


def test_envs_and_train_import_only_safe_joints_public_names():
    """docs/architecture.md: envs/ and train/ import ``safe_joints``' public names, never one of its modules."""
    inner = []
    for folder in ("envs", "train"):
        for p in (ROOT / folder).rglob("*.py"):
            for line in p.read_text().splitlines():
                s = line.strip()
                if s.startswith(("from safe_joints.", "import safe_joints.")):
                    inner.append(f"{p.relative_to(ROOT)}: {s}")
    assert inner == []
