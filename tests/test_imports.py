"""Imports among core/ and app/ modules point one way: down the layers (core/'s top modules < sim < models < sae
< analysis < steering < experiments, training < app < cli), and there are no cycles. Every import
counts, also those inside functions (a lazy import hides a cycle from Python, not from a reader)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "app")
# A module's layer is its package under core/ (or app), ranked bottom up; it may import its own layer and
# those below. Rank 0, the base: the modules at core/'s top (paths, files, hashes, ...) that every layer uses.
LAYERS = {"sim": 1, "models": 2, "sae": 3, "analysis": 4, "steering": 5, "experiments": 6, "training": 6, "app": 7,
          "cli": 8, "__main__": 8}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path, modules: set[str]) -> set[str]:
    """The project modules `path` imports ("from a.b import c" counts a.b.c when that is a module)."""
    out = set()
    here = module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([base] if base else []))
            out.add(base)
            out |= {f"{base}.{a.name}" for a in node.names}
    return {m for m in out if m in modules and m != here}


def graph() -> dict[str, set[str]]:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    modules = {module_name(p) for p in files}
    return {module_name(p): imports(p, modules) for p in files}


def find_cycle(g: dict[str, set[str]]) -> list[str] | None:
    """One cycle of `g` as [a, b, …, a], or None (iterative DFS, colours white/grey/black)."""
    colour = dict.fromkeys(g, 0)
    for start in sorted(g):
        if colour[start]:
            continue
        stack = [(start, iter(sorted(g[start])))]
        path = [start]
        colour[start] = 1
        while stack:
            node, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                colour[node] = 2
                stack.pop()
                path.pop()
            elif colour[nxt] == 1:
                return path[path.index(nxt):] + [nxt]
            elif colour[nxt] == 0:
                colour[nxt] = 1
                stack.append((nxt, iter(sorted(g[nxt]))))
                path.append(nxt)
    return None


def layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.get(parts[0] if parts[0] == "app" else parts[1] if len(parts) > 1 else "", 0)


def upward(g: dict[str, set[str]]) -> list[str]:
    """Every import of `g` from a lower layer to a higher one, as "a -> b"."""
    return sorted(f"{a} -> {b}" for a, bs in g.items() for b in bs if layer(b) > layer(a))


def test_the_walk_sees_imports():
    g = graph()
    assert "core.steering.kinds.neuron" in g["core.steering.kinds.random"]  # a module-level import
    assert "core.sae.saes" in g["core.analysis.attribution"]  # one inside a function
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    assert [layer(m) for m in ("core.paths", "core.hashes", "core.sim.libero", "core.models.hooks", "core.sae",
                               "core.analysis.directions", "core.steering.kinds.direction", "core.training.demos",
                               "core.experiments.provenance", "app.server", "core.cli", "core.__main__")] == \
        [0, 0, 1, 2, 3, 4, 5, 6, 6, 7, 8, 8]
    assert upward({"core.analysis.directions": {"core.experiments.provenance", "core.models.hooks"},
                   "core.experiments.provenance": {"core.hashes"}}) == [
        "core.analysis.directions -> core.experiments.provenance"]


def test_no_import_cycle():
    cycle = find_cycle(graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_imports_point_down_the_layers():
    up = upward(graph())
    assert not up, "imports from a lower layer to a higher one (move the shared code down):\n" + "\n".join(up)
