"""The layout of the Python code: the modules of ``softsnake`` and ``training``
import each other without cycles, and no module reaches into another package's
private (underscored) modules or names.

The import graph is read from the sources with ``ast`` (every ``import`` and
``from ... import``, also the ones inside functions, which run later but still
tie the modules together), so the test needs neither the compiled core nor any
optional dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: The packages whose modules are checked: (folder, package name).
ROOTS = ((REPO / "python" / "softsnake", "softsnake"), (REPO / "training", "training"))


def module_files(roots=ROOTS) -> dict[str, Path]:
    """``{dotted module name: source file}`` of every module under ``roots`` (a
    compiled module by its ``.pyi`` stub: ``softsnake._core``)."""
    out: dict[str, Path] = {}
    for folder, package in roots:
        paths = sorted(folder.rglob("*.py"))
        paths += [p for p in sorted(folder.rglob("*.pyi")) if p.with_suffix(".py") not in paths]
        for path in paths:
            parts = [package, *path.relative_to(folder).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _is_package(name: str, files: dict[str, Path]) -> bool:
    return files[name].name == "__init__.py"


def imports_of(name: str, files: dict[str, Path]) -> list[tuple[int, str]]:
    """``(line, dotted name)`` of everything module ``name`` imports: a module, or
    ``module.attribute`` for ``from module import attribute``; relative imports
    resolved."""
    tree = ast.parse(files[name].read_text(), str(files[name]))
    package = name if _is_package(name, files) else name.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            out += [(node.lineno, f"{module}.{alias.name}") for alias in node.names if alias.name != "*"]
    return out


def import_graph(files: dict[str, Path]) -> dict[str, set[str]]:
    """Edges between the modules of ``files`` (``from pkg import mod`` is an edge to
    ``pkg.mod`` when that is a module, else to ``pkg``)."""
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name in files:
        for _, target in imports_of(name, files):
            parts = target.split(".")
            while parts and ".".join(parts) not in files:
                parts.pop()
            dep = ".".join(parts)
            # a module that imports itself (``python -m`` scripts do, under
            # ``if __name__ == "__main__"``, to run the importable copy) makes no cycle
            if dep and dep != name:
                graph[name].add(dep)
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan),
    each as a sorted list."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def private_imports(files: dict[str, Path], repo: Path = REPO) -> list[str]:
    """Imports of an underscored module or name (``_x``, not ``__x__``) from outside
    the package that holds it: ``softsnake.envs._common`` belongs to
    ``softsnake.envs`` and ``softsnake.envs.soft_snake._spaces`` to
    ``softsnake.envs`` too; ``softsnake._core`` (the compiled core) belongs to
    ``softsnake``, so every ``softsnake`` module may import it."""
    out = []
    for name in sorted(files):
        for line, target in imports_of(name, files):
            parts = target.split(".")
            for i, part in enumerate(parts):
                if not part.startswith("_") or (part.startswith("__") and part.endswith("__")):
                    continue
                owner = ".".join(parts[:i])
                if owner in files and not _is_package(owner, files):
                    # a private name of a plain module belongs to the package around it
                    owner = owner.rpartition(".")[0]
                if not owner or not (name == owner or name.startswith(owner + ".")):
                    out.append(f"{files[name].relative_to(repo)}:{line}: {name} imports {target}")
                break
    return out


def test_the_modules_are_found():
    files = module_files()
    for name in ("softsnake", "softsnake._core", "softsnake.envs.soft_snake", "softsnake.sb3", "training.train"):
        assert name in files, name
    graph = import_graph(files)
    assert "softsnake.envs.base" in graph["softsnake.sb3"]
    assert "softsnake._core" in graph["softsnake.envs.base"]
    assert "softsnake.tools.measure" in graph["softsnake.tools.cli"]


def test_no_import_cycle():
    cycles = find_cycles(import_graph(module_files()))
    assert not cycles, "import cycles among the modules:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_no_private_import_across_packages():
    bad = private_imports(module_files())
    assert not bad, "imports of another package's private modules or names:\n" + "\n".join(bad)


@pytest.mark.parametrize(
    ("importer", "line", "ok"),
    [
        ("pkg/sub/a.py", "from ._b import x", True),  # a private module of its own package
        ("pkg/sub/a.py", "from .b import _x", True),  # a private name of its own package
        ("pkg/c.py", "from .sub.b import _x", False),
        ("pkg/c.py", "from .sub._b import x", False),
        ("pkg/c.py", "import pkg.sub._b", False),
        ("pkg/c.py", "from ._core import x", True),  # the compiled core, from inside the package
        ("pkg/sub/a.py", "from .._core import x", True),
        ("other/d.py", "from pkg._core import x", False),
        ("other/d.py", "from pkg.sub import _x", False),  # a private name of a package's __init__
    ],
)
def test_the_private_rule(tmp_path, importer, line, ok):
    for rel in ("pkg/__init__.py", "pkg/sub/__init__.py", "pkg/sub/b.py", "pkg/sub/_b.py", "other/__init__.py"):
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("")
    (tmp_path / importer).write_text(line + "\n")
    files = module_files(((tmp_path / "pkg", "pkg"), (tmp_path / "other", "other")))
    assert (private_imports(files, tmp_path) == []) == ok


def test_a_cycle_is_found(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "a.py").write_text("from .b import f\n")
    (tmp_path / "pkg" / "b.py").write_text("def f():\n    from .c import g\n")  # lazily
    (tmp_path / "pkg" / "c.py").write_text("import pkg.a\n")
    (tmp_path / "pkg" / "d.py").write_text("from pkg import a\nif __name__ == '__main__':\n    from pkg.d import x\n")
    graph = import_graph(module_files(((tmp_path / "pkg", "pkg"),)))
    assert find_cycles(graph) == [["pkg.a", "pkg.b", "pkg.c"]]
