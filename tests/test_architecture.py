"""The shape of the code: one-way subpackages, no import cycle, one owner per external library.

The import graph is read statically (every ``import`` statement, module level and inside
functions alike), so a lazy import cannot hide an upward dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1] / "pipeline"

#: Subpackages bottom-up: a module may import its own subpackage and the layers below it.
LAYERS = {
    "core": 0,
    "estimation": 1,
    "stabilizer": 2, "training": 2,
    "silver": 3,
    "evaluation": 4,
    "reporting": 5,
    "defs": 6, "cli": 6,
    "definitions": 7,  # the code location: every domain of defs/
    "batch": 8,  # runs the code location's per-video assets in worker processes
}
#: External libraries that exactly one place may import (the module that owns them).
OWNERS = {
    "threadpoolctl": {"pipeline.core.threads"},
    "pyrender": {"pipeline.silver.render"},
    # the video I/O package: its reader and writer (the package's __init__ only re-exports)
    "av": {"pipeline.core.video_io.reader", "pipeline.core.video_io.writer"},
    "rerun": {"pipeline.reporting.recording"},
    "papermill": {"pipeline.reporting.reports"},
    "embreex": {"pipeline.silver.ground_truth"},
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in ROOT.rglob("*.py")}


def imports_of(name: str, path: Path, known: set[str]) -> tuple[set[str], set[str]]:
    """(pipeline modules, top-level external packages) that ``path`` imports anywhere."""
    ours, external = set(), set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                (ours if alias.name.split(".")[0] == "pipeline" else external).add(
                    alias.name if alias.name.startswith("pipeline") else alias.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("pipeline"):
                external.add(target.split(".")[0])
                continue
            for alias in node.names:  # "from pkg import submodule" depends on the submodule
                sub = f"{target}.{alias.name}"
                ours.add(sub if sub in known else target)
    return {m for m in ours if m in known and m != name}, external


@pytest.fixture(scope="module")
def graph():
    mods = modules()
    known = set(mods)
    edges, external = {}, {}
    for name, path in mods.items():
        edges[name], external[name] = imports_of(name, path, known)
    return edges, external


def layer(module: str) -> tuple[str, int]:
    part = module.split(".")[1] if module.count(".") else ""
    if part not in LAYERS:
        raise AssertionError(f"{module}: subpackage {part!r} has no layer in tests/test_architecture.py")
    return part, LAYERS[part]


def test_every_module_sits_in_a_layer(graph):
    edges, _ = graph
    for module in edges:
        if module != "pipeline":
            layer(module)


def test_imports_point_down(graph):
    edges, _ = graph
    upward = []
    for module, targets in edges.items():
        if module == "pipeline":
            continue
        pkg, level = layer(module)
        for target in targets:
            if target == "pipeline":
                continue
            tpkg, tlevel = layer(target)
            if tpkg != pkg and tlevel >= level:
                upward.append(f"{module} -> {target}")
    assert not upward, "imports that do not point down:\n" + "\n".join(sorted(upward))


def find_cycles(edges: dict[str, set[str]]) -> list[str]:
    """Every back edge of a depth-first search, as ``a -> b -> a`` (empty: no cycle)."""
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node)
    return cycles


def test_no_import_cycle(graph):
    edges, _ = graph
    cycles = find_cycles(edges)
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_cycle_check_finds_cycles():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a -> b -> c -> a"]
    assert find_cycles({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []


def test_dagster_only_in_the_asset_layer(graph):
    _, external = graph
    offenders = [m for m, libs in external.items() if {"dagster", "dagster_dask"} & libs
                 and not (m.startswith("pipeline.defs") or m in ("pipeline.definitions", "pipeline.batch"))]
    assert not offenders, f"pure modules importing Dagster: {offenders}"


def test_domains_share_through_defs_common(graph):
    edges, _ = graph
    sideways = []
    for module, targets in edges.items():
        parts = module.split(".")
        if len(parts) > 3 and parts[1] == "defs" and parts[2] != "common":
            for t in targets:
                tp = t.split(".")
                if len(tp) > 2 and tp[1] == "defs" and tp[2] not in ("common", parts[2]):
                    sideways.append(f"{module} -> {t}")
    assert not sideways, "defs domains importing each other:\n" + "\n".join(sideways)


@pytest.mark.parametrize("library", sorted(OWNERS))
def test_one_owner_per_external_library(graph, library):
    _, external = graph
    importers = {m for m, libs in external.items() if library in libs}
    assert importers <= OWNERS[library], f"{library} imported by {sorted(importers - OWNERS[library])}"



# --------------------------------------------------------------------------- the pictures

MODULE_GRAPH = ROOT.parent / "docs" / "module_graph.svg"


def svg_nodes(path: Path) -> dict[str, list[str]]:
    """Each node of a Graphviz SVG: its title -> the lines of its label (entities decoded)."""
    import html
    import re

    nodes = {}
    for match in re.finditer(r'<g id="[^"]*" class="node">\s*<title>(.*?)</title>(.*?)</g>', path.read_text(), re.S):
        texts = re.findall(r"<text\b[^>]*>(.*?)</text>", match.group(2), re.S)
        nodes[html.unescape(match.group(1))] = [html.unescape(re.sub(r"<[^>]+>", "", t)).strip() for t in texts]
    return nodes


def drawn_modules(unit: str, lines: list[str]) -> set[str]:
    """The module names a subpackage's node lists (scripts/draw_architecture.py's layout: a
    header, a title, then the modules; ``[lib]`` tags and notes in parentheses left out; the
    defs node lists ``common/``'s modules and the domains)."""
    import re

    body = " ".join(line for line in lines[2:] if "(" not in line and ")" not in line or unit == "defs")
    if unit == "defs":
        common, _, rest = body.partition("domains (assets.py each):")
        domains = rest.partition("domains import")[0]
        words = [f"common.{w}" for w in re.split(r"[,\s]+", common.replace("common/:", ""))]
        words += re.split(r"[,\s]+", domains)
        return {w for w in words if w and w != "common."}
    return {w for w in re.split(r"[,\s]+", body) if w and not (w.startswith("[") and w.endswith("]"))}


def expected_modules(unit: str, names: list[str]) -> set[str]:
    """What the node of ``unit`` should list, from the modules of the tree."""
    if unit in ("definitions", "batch"):
        return {f"{unit}.py"}
    inner = [n.split(".")[2:] for n in names]
    if unit == "defs":
        return {f"common.{p[1]}" for p in inner if len(p) == 2 and p[0] == "common"} | {p[0] for p in inner
                                                                                          if p and p[0] != "common"}
    return {".".join(p) for p in inner if p}


def test_module_graph_names_every_module():
    """docs/module_graph.svg lists every module of pipeline/, in its subpackage's box, and no
    module that is gone (scripts/draw_architecture.py redraws it: run it after adding, moving
    or removing a module)."""
    nodes = svg_nodes(MODULE_GRAPH)
    units: dict[str, list[str]] = {}
    for name in modules():
        if name != "pipeline":
            units.setdefault(name.split(".")[1], []).append(name)
    wrong = []
    for unit, names in sorted(units.items()):
        want = expected_modules(unit, names)
        drawn = drawn_modules(unit, nodes.get(unit, []))
        if want != drawn:
            wrong.append(f"{unit}: missing {sorted(want - drawn)}, gone {sorted(drawn - want)}")
    assert not wrong, "docs/module_graph.svg is stale (run scripts/draw_architecture.py):\n" + "\n".join(wrong)


def test_the_picture_check_reads_a_picture(tmp_path):
    svg = tmp_path / "g.svg"
    svg.write_text('<svg><g id="node1" class="node"><title>core</title><text>pipeline/core/</text>'
                   '<text>conventions</text><text>atomic, video_io [av],</text><text>x</text>'
                   '<text>(imported by every other subpackage;</text><text>those arrows are not drawn)</text></g>'
                   '<g id="node2" class="node"><title>defs</title><text>pipeline/defs/</text><text>t</text>'
                   '<text>common/: checks,</text><text>weights</text><text>domains (assets.py each): real,</text>'
                   '<text>reports</text><text>domains import common/, never each other</text></g></svg>')
    nodes = svg_nodes(svg)
    assert drawn_modules("core", nodes["core"]) == {"atomic", "video_io", "x"}
    assert drawn_modules("defs", nodes["defs"]) == {"common.checks", "common.weights", "real", "reports"}
    assert expected_modules("defs", ["pipeline.defs", "pipeline.defs.common", "pipeline.defs.common.checks",
                                     "pipeline.defs.real", "pipeline.defs.real.assets"]) == {"common.checks", "real"}
