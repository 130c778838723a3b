"""The import map of a package: module-level imports at run time, longest chain, modules per subpackage.

Run it to print the map: ``python tests/import_map.py safe_joints``. ``tests/test_layout.py`` holds the
layout to its targets with it. Imports under ``if TYPE_CHECKING:`` and inside functions (lazy) are not
run-time floors; a module's own ancestor packages are imported anyway and are not counted either.
"""
from __future__ import annotations

import ast
import pathlib
import sys
from collections import Counter
from functools import lru_cache


def module_name(root: pathlib.Path, path: pathlib.Path) -> str:
    """Dotted name of the module at ``path`` in the package ``root``."""
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def graph(root: pathlib.Path) -> dict[str, set[str]]:
    """``{module: modules of the package it imports at module level}``."""
    mods = {module_name(root, p): p for p in root.rglob("*.py")}
    g: dict[str, set[str]] = {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.parse(p.read_text()).body:
            if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
                continue
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = pkg.split(".")
                    base = base[: len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                candidates = [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                candidates = [a.name for a in node.names]
            else:
                continue
            for c in candidates:
                if c in mods and c != m and not m.startswith(c + "."):
                    g[m].add(c)
    return g


def longest_chain(g: dict[str, set[str]]) -> tuple[str, ...]:
    """The longest import chain (a cycle raises RecursionError... reported by :func:`cycles`)."""
    @lru_cache(None)
    def chain(m: str) -> tuple[str, ...]:
        best: tuple[str, ...] = (m,)
        for d in g[m]:
            c = chain(d)
            if len(c) + 1 > len(best):
                best = (m,) + c
        return best
    return max((chain(m) for m in g), key=len)


def cycles(g: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """Import cycles (each found once from its first module by depth-first search)."""
    found, state = [], {}
    def visit(m, stack):
        state[m] = 1
        for d in sorted(g[m]):
            if state.get(d) == 1:
                found.append(tuple(stack[stack.index(d):] + [d]))
            elif d not in state:
                visit(d, stack + [d])
        state[m] = 2
    for m in sorted(g):
        if m not in state:
            visit(m, [m])
    return found


def main(argv: list[str]) -> None:
    root = pathlib.Path(argv[0] if argv else "safe_joints").resolve()
    g = graph(root)
    chain = longest_chain(g)
    print(f"modules: {len(g)}; per subpackage: {dict(Counter(m.split('.')[1] if '.' in m else '(top)' for m in g))}")
    print(f"longest chain: {len(chain)} modules: {' -> '.join(chain)}")
    print(f"cycles: {cycles(g) or 'none'}")


if __name__ == "__main__":
    main(sys.argv[1:])
