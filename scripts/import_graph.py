#!/usr/bin/env python3
"""The package graph of tfnmpc_ros, read from the imports of its source (every import, also the ones
inside functions), checked against the layers and written as docs/architecture.md's graph.

  python scripts/import_graph.py            print the graph and any violation (exit 1 on one)
  python scripts/import_graph.py --write    also rewrite the graph section of docs/architecture.md

Layers, lowest first: an import may go to the same package or to a lower layer, never up, and no set of
modules may import each other in a circle. core imports no rclpy and no matplotlib.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = "tfnmpc_ros"
LAYERS = ("core.params", "core.terrain", "core.vehicle", "core.guidance", "core.mission",
          "plots", "nodes", "bag", "app")
CORE_FORBIDDEN = ("rclpy", "matplotlib", "rosidl", "std_msgs", "nav_msgs", "geometry_msgs")
BEGIN, END = "<!-- import-graph:begin -->", "<!-- import-graph:end -->"


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT / PKG).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(parts)


def layer_of(module: str) -> str | None:
    for layer in sorted(LAYERS, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


def imports_of(path: Path, module: str) -> list[tuple[str, int]]:
    """(imported tfnmpc_ros module without the prefix, line) for every import in the file."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    here = module.split(".") if module else []
    package = here if is_pkg else here[:-1]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                target = ".".join([*base, *([node.module] if node.module else [])])
                found += [(f"{PKG}.{target}.{a.name}".replace("..", "."), node.lineno) for a in node.names]
                found.append((f"{PKG}.{target}", node.lineno))
            elif node.module:
                found.append((node.module, node.lineno))
                found += [(f"{node.module}.{a.name}", node.lineno) for a in node.names]
    return found


def collect():
    modules = {module_name(p): p for p in sorted((ROOT / PKG).rglob("*.py"))}
    edges: dict[str, set[str]] = {m: set() for m in modules}
    problems = []
    for mod, path in modules.items():
        for name, line in imports_of(path, mod):
            if mod.startswith("core") and name.split(".")[0] in CORE_FORBIDDEN:
                problems.append(f"{path.relative_to(ROOT)}:{line}: core imports {name}")
            if not name.startswith(PKG + ".") and name != PKG:
                continue
            target = name[len(PKG) + 1:]
            while target and target not in modules:  # "from pkg import name" of a non-module
                target = target.rpartition(".")[0]
            if target and target != mod:
                edges[mod].add(target)
    return modules, edges, problems


def check(modules, edges) -> list[str]:
    problems = []
    for mod, targets in edges.items():
        a = layer_of(mod)
        for t in sorted(targets):
            b = layer_of(t)
            if a is None or b is None:
                continue  # the top-level package __init__
            if a != b and LAYERS.index(b) > LAYERS.index(a):
                problems.append(f"upward import: {mod} ({a}) imports {t} ({b})")
    problems += [f"import circle: {' -> '.join(c)}" for c in circles(edges)]
    return problems


def circles(edges) -> list[list[str]]:
    """One cycle per strongly connected component of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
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
                out.append(sorted(comp) + [sorted(comp)[0]])

    sys.setrecursionlimit(10000)
    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def package_graph(edges) -> dict[str, set[str]]:
    graph = {layer: set() for layer in LAYERS}
    for mod, targets in edges.items():
        a = layer_of(mod)
        for t in targets:
            b = layer_of(t)
            if a and b and a != b:
                graph[a].add(b)
    return graph


def render(modules, edges) -> str:
    graph = package_graph(edges)
    lines = [BEGIN, "", "```mermaid", "graph TD"]
    for a in reversed(LAYERS):
        for b in sorted(graph[a], key=LAYERS.index, reverse=True):
            lines.append(f"  {a.replace('.', '_')}[{a}] --> {b.replace('.', '_')}[{b}]")
    lines += ["```", "", "| package | modules | imports from |", "| --- | --- | --- |"]
    for layer in reversed(LAYERS):
        mods = sorted(m.rpartition(".")[2] for m in modules if layer_of(m) == layer and m != layer)
        deps = ", ".join(sorted(graph[layer], key=LAYERS.index, reverse=True)) or "-"
        lines.append(f"| `{layer}` | {', '.join(mods)} | {deps} |")
    lines += ["", "Generated by `python scripts/import_graph.py --write` from the imports.", "", END]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the graph in docs/architecture.md")
    args = ap.parse_args(argv)
    modules, edges, problems = collect()
    problems += check(modules, edges)
    text = render(modules, edges)
    if args.write:
        doc = ROOT / "docs" / "architecture.md"
        old = doc.read_text()
        head, _, rest = old.partition(BEGIN)
        _, _, tail = rest.partition(END)
        doc.write_text(head + text + tail)
    print(text)
    for p in problems:
        print(p, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
