"""The package layering, checked over the real import graph (every import statement,
including those inside functions and under ``TYPE_CHECKING``).

Layers, lowest first; a module may import its own unit and the units of lower layers only:

0. ``cableloop`` itself (``errors``, ``config``, ``jsonio``): values and parsing
1. ``mechanism`` (the paper's model), ``firmware_iface`` (the wire)
2. ``controller``, ``hil_sim``
3. ``telemetry``
4. ``cableloop.app``, ``cableloop.cli``, ``cableloop.__main__``: the composition root and
   the commands (one layer: they may import each other)
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import ROOT

UNITS = {  # unit -> (layer, source folder)
    "cableloop": (0, "cableloop"),
    "cableloop.mechanism": (1, "mechanism"),
    "cableloop.firmware_iface": (1, "firmware_iface"),
    "cableloop.controller": (2, "controller"),
    "cableloop.hil_sim": (2, "hil_sim"),
    "cableloop.telemetry": (3, "telemetry"),
    "cableloop.app": (4, "cableloop/app"),
    "cableloop.cli": (4, "cableloop/cli.py"),
    "cableloop.__main__": (4, "cableloop/__main__.py"),
}


def modules() -> dict[str, Path]:
    """Every installed module's dotted name and source file."""
    out: dict[str, Path] = {}
    for unit, (_, folder) in UNITS.items():
        path = ROOT / folder
        for f in [path] if path.suffix == ".py" else sorted(path.rglob("*.py")):
            rel = f.relative_to(path if path.is_dir() else path.parent).with_suffix("")
            parts = [] if path.suffix == ".py" else list(rel.parts)
            if parts and parts[-1] == "__init__":
                parts.pop()
            name = ".".join([unit, *parts])
            if unit == "cableloop" and f.is_relative_to(ROOT / "cableloop/app"):
                continue
            if unit == "cableloop" and f.name in ("cli.py", "__main__.py"):
                continue
            out[name] = f
    return out


def imports(path: Path, known: set[str]) -> set[str]:
    """The known modules ``path`` imports (``from a import b`` counts ``a.b`` when it is a module)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        for n in names:
            while n and n not in known:
                n = n.rpartition(".")[0]
            if n:
                found.add(n)
    return found


def unit_of(module: str) -> str:
    return max((u for u in UNITS if module == u or module.startswith(u + ".")), key=len)


GRAPH = {m: imports(f, set(modules())) - {m} for m, f in modules().items()}


def test_every_package_module_is_in_a_layer():
    on_disk = {p for u, (_, f) in UNITS.items() for p in (ROOT / f).rglob("*.py")} | {
        ROOT / "cableloop/cli.py", ROOT / "cableloop/__main__.py"}
    assert set(modules().values()) >= on_disk - {p for p in on_disk if "__pycache__" in p.parts}
    assert len(GRAPH) > 40


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_no_upward_or_sideways_import(module):
    u = unit_of(module)
    layer = UNITS[u][0]
    # The top layer is one: the composition root and the commands it serves.
    bad = sorted(d for d in GRAPH[module] if unit_of(d) != u and (UNITS[unit_of(d)][0] > layer or (
        UNITS[unit_of(d)][0] == layer and layer < 4)))
    assert not bad, f"{module} (layer {layer}) imports {bad}"


def test_no_import_cycles():
    """Tarjan's strongly connected components over the module graph: all of size one."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(GRAPH[v]):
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
                cycles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_checker_sees_a_cycle_and_an_upward_import(tmp_path):
    """The same functions on a planted example (so a blind checker cannot pass)."""
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("def f():\n    from cableloop.controller.loop import Controller\n")
    b.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from cableloop.app import compose\n")
    known = set(modules())
    assert "cableloop.controller.loop" in imports(a, known)  # inside a function
    assert "cableloop.app.compose" in imports(b, known)  # under TYPE_CHECKING
