"""Figures of the package's structure: modules, the longest ones, the longest function,
and the longest chain of flexdyn-internal imports (function-level imports included), so
that a change of structure can be measured (issue: one time-stepping core).

Run: ``python3 bench/structure.py [TREE]`` (default this tree; TREE e.g. a worktree of an
earlier commit, for the figures before).
"""

from __future__ import annotations

import ast
import functools
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "flexdyn"


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path, name: str, known: set) -> set:
    """flexdyn modules imported anywhere in the file (relative or absolute)."""
    tree = ast.parse(path.read_text())
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            for alias in node.names:
                full = f"{base}.{alias.name}"
                found.add(full if full in known else base)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {m for m in found if m in known and m != name}


def main() -> int:
    global PKG
    if len(sys.argv) > 1:
        PKG = Path(sys.argv[1]).resolve() / "flexdyn"
    files = {module_name(p): p for p in PKG.rglob("*.py")}
    known = set(files)
    graph = {m: imports(p, m, known) for m, p in files.items()}

    @functools.lru_cache(maxsize=None)
    def chain(m: str, stack: tuple = ()) -> tuple:
        best = (m,)
        for d in graph[m]:
            if d in stack:
                continue
            c = (m,) + chain(d, stack + (m,))
            best = max(best, c, key=len)
        return best

    longest = max((chain(m) for m in graph), key=len)
    lines = sorted(((len(p.read_text().splitlines()), m) for m, p in files.items()), reverse=True)
    fn = max(((n.end_lineno - n.lineno + 1, f"{m}.{n.name}") for m, p in files.items()
              for n in ast.walk(ast.parse(p.read_text()))
              if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))))
    print(f"modules: {len(files)}; over 600 lines: "
          f"{[f'{m} ({n})' for n, m in lines if n > 600] or 'none'}")
    print("longest modules: " + ", ".join(f"{m} {n}" for n, m in lines[:5]))
    print(f"longest function: {fn[1]} ({fn[0]} lines)")
    print(f"longest import chain: {len(longest)} modules: {' -> '.join(longest)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
