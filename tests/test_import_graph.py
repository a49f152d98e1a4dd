"""The house has no circles: the import graph of drumctl, function-level imports included.

The graph is read from the source with ``ast`` (nothing is imported): an edge A -> B for every
``import`` or ``from ... import`` in module A, wherever it stands, that names a drumctl module
B (``from drumctl import analysis`` names ``drumctl.analysis``). A package's ``__init__`` is the
package's own node. Run this file alone to check a layout: ``python -m pytest
tests/test_import_graph.py``.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules(root: Path, package: str = "drumctl") -> dict[str, Path]:
    return {module_name(p, root): p for p in sorted((root / package).rglob("*.py"))}


def imported(path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that the file at ``path`` imports, at any depth."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [f"{node.module}.{alias.name}" for alias in node.names] + [node.module]
        else:
            continue
        for name in names:
            # the longest known prefix: drumctl.markov.model.TransitionModel -> the module
            parts = name.split(".")
            for k in range(len(parts), 0, -1):
                candidate = ".".join(parts[:k])
                if candidate in known:
                    out.add(candidate)
                    break
    return out


@cache
def graph(root: Path = ROOT) -> dict[str, set[str]]:
    """``{module: modules it imports}`` for every module of drumctl under ``root``."""
    mods = modules(root)
    known = set(mods)
    g = {}
    for name, path in mods.items():
        edges = imported(path, known) - {name}
        # ``from drumctl.markov import X`` inside drumctl.markov.ck names the package only when
        # X is no submodule; a submodule's own package is implied, not a dependency
        g[name] = {e for e in edges if not name.startswith(e + ".")}
    return g


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_function_level_imports():
    # the check is only worth something if it reads imports inside functions
    g = graph()
    assert "drumctl.dem" in g["drumctl.commands.simulate"]  # imported inside _simulate
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles_among_drumctl_modules():
    found = cycles(graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_no_library_module_imports_the_command_line():
    g = graph()
    cli = {m for m in g if m == "drumctl.cli" or m.startswith("drumctl.commands")}
    bad = {m: sorted(g[m] & cli) for m in g if m not in cli and g[m] & cli}
    assert not bad, f"library modules importing the CLI: {bad}"


def test_studies_import_library_code_only():
    studies = modules(ROOT, "studies")
    known = set(modules(ROOT)) | set(studies)
    shared = {"studies._common"}
    bad = {}
    # a study run as a script can import another one by its bare name
    bare = {p.stem: m for m, p in studies.items() if p.stem != "__init__"}
    for name, path in studies.items():
        found = imported(path, known | set(bare))
        other = {bare.get(m, m) for m in found if m.startswith("studies") or m in bare}
        other -= shared | {"studies", name}
        if other:
            bad[name] = sorted(other)
        for where in path_changes(path):
            bad.setdefault(name, []).append(f"sys.path gets {where}")
    assert not bad, f"studies reaching into other studies: {bad}"


def path_changes(path: Path) -> list[str]:
    """The arguments of ``sys.path.insert/append`` calls in the file that point into the
    checkout (``__file__`` or a ``studies`` folder): the way one study imports another. A path
    made at run time (a copy of the package in a temporary folder) is no such import."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr in ("insert", "append")
                and ast.unparse(node.func.value) == "sys.path"):
            arg = ast.unparse(node.args[-1]) if node.args else ""
            if "__file__" in arg or "studies" in arg:
                out.append(arg)
    return out


def test_the_studies_check_sees_a_path_into_the_checkout(tmp_path):
    study = tmp_path / "study.py"
    study.write_text("import sys\nfrom pathlib import Path\n\n"
                     "def main(tmp):\n    sys.path.insert(0, str(tmp))\n\n"
                     "sys.path.insert(0, str(Path(__file__).parent))\n")
    assert path_changes(study) == ["str(Path(__file__).parent)"]
