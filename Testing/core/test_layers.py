"""The package's layers: each layer imports only the layers before it, and no module imports
itself back through others (deferred imports inside functions included)."""

from __future__ import annotations

import ast
from pathlib import Path

import liverplan

PACKAGE = Path(liverplan.__file__).resolve().parent
# errors first, the commands, then the command line last; the facade (liverplan/__init__.py) is exempt.
ORDER = ("errors", *liverplan.LAYERS, "commands", "cli")


def modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        if "__pycache__" in path.parts:
            continue
        parts = ("liverplan", *path.relative_to(PACKAGE).with_suffix("").parts)
        found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def imported(name: str, path: Path, known: set[str]) -> set[str]:
    """liverplan modules that module ``name`` imports anywhere in its body."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # ``from pkg import module`` imports the module; ``from module import name`` the module
            targets = [f"{stem}.{a.name}" if f"{stem}.{a.name}" in known else stem for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name and target != "liverplan":
                out.add(target)
    return out


def graph() -> dict[str, set[str]]:
    found = modules()
    return {name: imported(name, path, set(found)) for name, path in found.items()}


def rank(module: str) -> int:
    return ORDER.index(module.split(".")[1])


def test_layers_import_only_earlier_layers():
    wrong = sorted(
        f"{name} -> {target}"
        for name, targets in graph().items()
        if name != "liverplan"
        for target in targets
        if rank(target) > rank(name)
    )
    assert wrong == []


def test_no_import_cycles():
    edges = {name: {t for t in targets if t != "liverplan"} for name, targets in graph().items() if name != "liverplan"}
    # a subpackage's __init__ imports nothing, so modules are the nodes
    cycles, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, stack)
        stack.pop()
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node, [])
    assert cycles == []


def test_the_checker_sees_deferred_and_relative_imports(tmp_path):
    # the oracle of the two tests above: a module whose only import is deferred in a function
    found = modules()
    source = tmp_path / "probe.py"
    source.write_text("def f():\n    from ..planning import plan\n    from .case import Case\n", encoding="utf-8")
    assert imported("liverplan.cases.probe", source, set(found)) == {"liverplan.planning.plan", "liverplan.cases.case"}
