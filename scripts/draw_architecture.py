"""Draw the architecture pictures of docs/architecture.md with Graphviz ``dot``.

Three pictures, each written as PNG and SVG into ``docs/`` (or ``--out``):

- ``module_graph``: one node per subpackage of ``pipeline/`` (its modules listed inside, the
  external libraries it alone may import in brackets), one edge per pair of subpackages that
  import each other, thicker the more module-to-module imports it stands for. Nodes sit in
  the layers of ``tests/test_architecture.py``, highest layer on top, so every edge points
  down. The Dagster layer ``defs/`` is drawn as its domains (``common`` and the five domains).
- ``module_graph_detailed``: every module and every import between modules, grouped by
  subpackage (large; meant for the SVG, zoomed).
- ``asset_graph``: the Dagster assets of ``pipeline.definitions.defs``, grouped by their
  group name, an edge per dependency (data flows left to right); partitioned assets and
  asset checks are marked.

The import graph is read statically with the same parser, layers and library owners as
``tests/test_architecture.py`` (loaded from that file, so the picture shows what the test
checks). The asset graph is read from the definitions, so the environment that decides
partitions (``SYNTHSTAB_PROFILE``, ``SYNTHSTAB_REAL_VIDEOS``) decides what they say.

Only needed to regenerate the pictures; tests and CI never run it. Needs Graphviz
(``apt-get install -y graphviz``)::

    .venv/bin/python scripts/draw_architecture.py            # -> docs/*.png, docs/*.svg
    .venv/bin/python scripts/draw_architecture.py --dot-only  # write the .dot sources only
"""

from __future__ import annotations

import argparse
import html
import importlib.util
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"

# Fill colour per layer (bottom-up, as the layer numbers of the architecture test).
LAYER_COLOURS = ["#dbe9f6", "#dcefdc", "#fbe7c6", "#f3dcef", "#fde2e1", "#e6e1f5", "#e8e8e8", "#ffffff", "#f6f6dc"]
TOP_MODULES = ("definitions", "batch")  # single modules of pipeline/, each its own unit
GROUP_COLOURS = {"real": "#fde2e1", "synthetic": "#dcefdc", "learning": "#fbe7c6", "evaluation": "#dbe9f6",
                 "reports": "#e6e1f5"}
FONT = "Helvetica"


def load_architecture_test():
    """tests/test_architecture.py as a module: its LAYERS, OWNERS, modules() and imports_of()."""
    path = REPO / "tests" / "test_architecture.py"
    spec = importlib.util.spec_from_file_location("_architecture_rules", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# --- the import graph ---------------------------------------------------------------------


def import_graph(arch) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """``(edges, external)``: pipeline module -> pipeline modules / external packages it imports."""
    mods = arch.modules()
    known = set(mods)
    edges, external = {}, {}
    for name, path in mods.items():
        edges[name], external[name] = arch.imports_of(name, path, known)
    return edges, external


def unit_of(module: str) -> str:
    """The subpackage a module belongs to (the single modules of TOP_MODULES are their own)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "pipeline"


def short_name(module: str) -> str:
    """A module's name inside its subpackage (``__init__`` for the package itself)."""
    inner = module.split(".")[2:]
    return ".".join(inner) if inner else "__init__"


def layer_of(arch, unit: str) -> int:
    return arch.LAYERS[unit.split(".")[0]]


def owned_libraries(arch) -> dict[str, list[str]]:
    """module -> the external libraries only it may import (``OWNERS`` of the test)."""
    owned = defaultdict(list)
    for library, owners in arch.OWNERS.items():
        for owner in owners:
            owned[owner].append(library)
    return owned


def wrap(items: list[str], width: int) -> list[str]:
    """Greedy wrap of comma-separated items into lines of at most ~``width`` characters."""
    lines, line = [], ""
    for item in items:
        piece = item if not line else f", {item}"
        if line and len(line) + len(piece) > width:
            lines.append(line + ",")
            line = item
        else:
            line += piece
    if line:
        lines.append(line)
    return lines


def quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


TITLES = {
    "core": "conventions, configuration, video I/O, method catalogue, data layout",
    "estimation": "pair motion: classical and learned estimators",
    "stabilizer": "camera path, smoothing, warp, the one pipelined pass",
    "training": "training the motion networks",
    "silver": "synthetic city, camera, weather, ground truth",
    "evaluation": "metrics, evaluated methods, benchmarks",
    "reporting": "the report notebook, Rerun recordings",
    "defs": "thin Dagster assets, one folder per domain",
    "cli": "the synthstab command line: its commands, the measuring ones, shared checks",
    "definitions": "the Dagster code location",
    "batch": "per-video runs of the code location in worker processes",
}


def defs_lines(members: list[str]) -> list[str]:
    """The defs node's body: ``common/`` with its modules, then the domains."""
    common = [m.split(".")[3] for m in members if m.startswith("pipeline.defs.common.")]
    domains = sorted({m.split(".")[2] for m in members if m.count(".") >= 3} - {"common"})
    return (wrap([f"common/: {', '.join(common[:1])}", *common[1:]], 40)
            + wrap([f"domains (assets.py each): {domains[0]}", *domains[1:]], 40)
            + ["domains import common/, never each other"])


def module_graph_dot(arch, edges, external) -> str:
    """The subpackage graph: one node per subpackage with its modules, one edge per import direction."""
    owned = owned_libraries(arch)
    members: dict[str, list[str]] = defaultdict(list)
    for module in sorted(edges):
        if module != "pipeline":
            members[unit_of(module)].append(module)
    counts: dict[tuple[str, str], int] = defaultdict(int)
    for module, targets in edges.items():
        for target in targets:
            a, b = unit_of(module), unit_of(target)
            if a != b and "pipeline" not in (a, b):
                counts[(a, b)] += 1
    # Every subpackage standing on core is the rule, not news: when it holds, core's
    # incoming edges are left out and said so in its node.
    others = [u for u in members if u != "core"]
    core_implied = all((u, "core") in counts for u in others)

    out = ["digraph modules {",
           f'  graph [rankdir=TB, ranksep=0.5, nodesep=0.4, fontname="{FONT}", fontsize=20, labelloc=t, '
           'label=<<b>pipeline/: subpackages and their imports</b><br/><font point-size="12">'
           'A &#8594; B: some module of A imports a module of B (thicker: more module imports). '
           'Rows are the layers of tests/test_architecture.py, highest on top: every arrow points down.'
           '<br/>[lib]: the one module allowed to import that library. Dagster is imported only in defs/, '
           'definitions.py and batch.py.</font>>];',
           f'  node [shape=plain, fontname="{FONT}"];',
           '  edge [color="#555555", arrowsize=0.7];']

    def node(unit: str) -> str:
        mods = members[unit]
        if unit == "defs":
            lines = defs_lines(mods)
        elif unit in TOP_MODULES:
            lines = [f"{unit}.py"]
        else:
            names = [short_name(m) + (f" [{', '.join(sorted(owned[m]))}]" if m in owned else "") for m in mods]
            lines = wrap([n for n in names if n != "__init__"], 44)
        if unit == "core" and core_implied:
            lines.append("(imported by every other subpackage;")
            lines.append(" those arrows are not drawn)")
        colour = LAYER_COLOURS[layer_of(arch, unit)]
        head = f"pipeline/{unit}" + (".py" if unit in TOP_MODULES else "/")
        rows = [f'<tr><td align="left" bgcolor="{colour}"><b>{html.escape(head)}</b></td></tr>',
                f'<tr><td align="left"><i><font point-size="11">{html.escape(TITLES.get(unit, ""))}</font></i></td></tr>']
        body = "<br align='left'/>".join(html.escape(line) for line in lines)
        rows.append(f'<tr><td align="left"><font point-size="11">{body}<br align="left"/></font></td></tr>')
        return (f'  {quote(unit)} [label=<<table border="1" cellborder="0" cellspacing="0" cellpadding="4" '
                f'color="#666666">{"".join(rows)}</table>>];')

    units = sorted(members, key=lambda u: (-layer_of(arch, u), u))
    by_layer: dict[int, list[str]] = defaultdict(list)
    for unit in units:
        by_layer[layer_of(arch, unit)].append(unit)
    out += [node(unit) for unit in units]
    # One row per layer: a column of row labels on the left, chained invisibly top to bottom.
    levels = sorted(by_layer, reverse=True)
    for level in levels:
        out.append(f'  "layer {level}" [shape=plaintext, fontsize=14, fontcolor="#777777", label="layer {level}"];')
    out.append("  " + " -> ".join(quote(f"layer {lv}") for lv in levels) + " [style=invis];")
    for level in levels:
        out.append("  { rank=same; " + " ".join(quote(u) for u in [f"layer {level}", *by_layer[level]]) + " }")
    for (a, b), n in sorted(counts.items()):
        if b == "core" and core_implied:  # kept invisible, so core still sits under its importers
            out.append(f'  {quote(a)} -> {quote(b)} [style=invis, weight={3 if layer_of(arch, a) == 1 else 0}];')
            continue
        width = 0.8 + min(n, 16) * 0.15
        out.append(f"  {quote(a)} -> {quote(b)} [penwidth={width:.2f}, tooltip={quote(f'{a} -> {b}: {n} module imports')}];")
    out.append("}")
    return "\n".join(out)


def module_graph_detailed_dot(arch, edges, external) -> str:
    """Every module with code, every import between modules, clustered by subpackage.

    Imports of ``core`` from other subpackages are left out (nearly every module has some;
    the subpackage graph says so); imports inside ``core`` are drawn.
    """
    owned = owned_libraries(arch)
    members: dict[str, list[str]] = defaultdict(list)
    for module in sorted(edges):
        if module == "pipeline":
            continue
        path = REPO / (module.replace(".", "/") + ".py")
        package_init = REPO / module.replace(".", "/") / "__init__.py"
        source = path if path.is_file() else package_init
        if source.name == "__init__.py" and len(source.read_text().strip().splitlines()) <= 3:
            continue  # an empty package marker (a docstring at most)
        members[unit_of(module)].append(module)
    drawn = {m for ms in members.values() for m in ms}
    out = ["digraph modules_detailed {",
           f'  graph [rankdir=TB, ranksep=0.35, nodesep=0.15, fontname="{FONT}", fontsize=18, labelloc=t, '
           'label=<<b>pipeline/: every module and its imports of other modules</b><br/><font point-size="11">'
           'blue: inside a subpackage; grey: to a lower subpackage; imports of core/ from outside it are '
           'not drawn (almost every module has one)</font>>];',
           f'  node [shape=box, style="rounded,filled", fontname="{FONT}", fontsize=11, height=0.3, margin="0.08,0.03"];',
           '  edge [color="#00000055", arrowsize=0.5];']
    by_layer: dict[int, list[str]] = defaultdict(list)
    for unit in sorted(members, key=lambda u: (-layer_of(arch, u), u)):
        colour = LAYER_COLOURS[layer_of(arch, unit)]
        by_layer[layer_of(arch, unit)].append(unit)
        out.append(f"  subgraph {quote('cluster_' + unit)} {{")
        out.append(f'    label={quote(f"{unit}/  (layer {layer_of(arch, unit)})")}; style="rounded"; '
                   f'color="#888888"; fontsize=13; fontname="{FONT}";')
        for m in members[unit]:
            libs = owned.get(m)
            name = f"{unit}.py" if unit in TOP_MODULES else short_name(m)
            text = name + (f" [{', '.join(sorted(libs))}]" if libs else "")
            out.append(f"    {quote(m)} [label={quote(text)}, fillcolor={quote(colour)}];")
        out.append("  }")
    for module, targets in sorted(edges.items()):
        for target in sorted(targets):
            if module not in drawn or target not in drawn:
                continue
            a, b = unit_of(module), unit_of(target)
            if b == "core" and a != "core":
                continue
            attrs = ' [color="#1f77b4aa"]' if a == b else ""
            out.append(f"  {quote(module)} -> {quote(target)}{attrs};")
    out.append("}")
    return "\n".join(out)


# --- the asset graph ----------------------------------------------------------------------


def partition_text(partitions_def) -> str:
    """How an asset is partitioned, in words that do not depend on this machine's data."""
    if partitions_def is None:
        return ""
    keys = list(partitions_def.get_partition_keys())
    if keys and all(k.startswith("adverse_test-") for k in keys):
        return "one partition per held-out video"
    if keys and all(k.split("-")[0] in ("vsnc35", "vsac65", "adverse_test") for k in keys):
        return "one partition per synthetic video"
    return "one partition per clip"


def asset_graph_dot() -> str:
    sys.path.insert(0, str(REPO))
    from pipeline.definitions import defs  # noqa: E402  (imports Dagster and every domain)

    graph = defs.resolve_asset_graph()
    checks: dict[str, list[str]] = defaultdict(list)
    for check in graph.asset_check_keys:
        checks[check.asset_key.to_user_string()].append(check.name)
    groups: dict[str, list] = defaultdict(list)
    for key in sorted(graph.get_all_asset_keys(), key=lambda k: k.to_user_string()):
        node = graph.get(key)
        groups[node.group_name or "default"].append(node)

    out = ["digraph assets {",
           f'  graph [rankdir=LR, ranksep=0.6, nodesep=0.18, fontname="{FONT}", fontsize=20, labelloc=t, '
           'label=<<b>Dagster assets of pipeline.definitions</b><br/><font point-size="12">'
           'an arrow A &#8594; B: B reads what A wrote; boxes are asset groups; '
           'double border: partitioned; &#10003;: asset checks</font>>, newrank=true];',
           f'  node [shape=box, style="rounded,filled", fontname="{FONT}", fontsize=12, fillcolor="#ffffff"];',
           '  edge [color="#555555", arrowsize=0.7];']
    order = ["real", "synthetic", "learning", "evaluation", "reports"]
    for group in sorted(groups, key=lambda g: (order.index(g) if g in order else len(order), g)):
        colour = GROUP_COLOURS.get(group, "#eeeeee")
        out.append(f"  subgraph {quote('cluster_' + group)} {{")
        out.append(f'    label=<<b>group {html.escape(group)}</b>>; style="rounded,filled"; fillcolor={quote(colour)}; '
                   f'color="#888888"; fontsize=14; fontname="{FONT}";')
        for node in groups[group]:
            name = node.key.to_user_string()
            lines = [f"<b>{html.escape(name)}</b>"]
            part = partition_text(node.partitions_def)
            if part:
                lines.append(f'<font point-size="10">{html.escape(part)}</font>')
            for check in sorted(checks.get(name, [])):
                lines.append(f'<font point-size="10">&#10003; {html.escape(check)}</font>')
            periph = ", peripheries=2" if part else ""
            out.append(f"    {quote(name)} [label=<{'<br/>'.join(lines)}>{periph}];")
        out.append("  }")
    for key in sorted(graph.get_all_asset_keys(), key=lambda k: k.to_user_string()):
        for parent in sorted(graph.get(key).parent_keys, key=lambda k: k.to_user_string()):
            out.append(f"  {quote(parent.to_user_string())} -> {quote(key.to_user_string())};")
    out.append("}")
    return "\n".join(out)


# --- rendering ----------------------------------------------------------------------------


def render(source: str, stem: Path, formats: tuple[str, ...], *, dpi: int) -> list[Path]:
    dot = shutil.which("dot")
    if dot is None:
        raise SystemExit("Graphviz 'dot' not found: apt-get install -y graphviz (or pass --dot-only)")
    written = []
    for fmt in formats:
        path = stem.with_suffix(f".{fmt}")
        args = [dot, f"-T{fmt}", "-o", str(path)] + ([f"-Gdpi={dpi}"] if fmt == "png" else [])
        subprocess.run(args, input=source.encode(), check=True)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DOCS, help="folder for the pictures (default: docs/)")
    parser.add_argument("--formats", default="png,svg", help="comma-separated Graphviz output formats")
    parser.add_argument("--dpi", type=int, default=110, help="resolution of the PNGs")
    parser.add_argument("--dot-only", action="store_true", help="write the .dot sources instead of rendering")
    parser.add_argument("--no-assets", action="store_true", help="skip the asset graph (no Dagster import)")
    parser.add_argument("--no-detailed", action="store_true", help="skip the per-module graph")
    args = parser.parse_args(argv)

    arch = load_architecture_test()
    edges, external = import_graph(arch)
    pictures = {"module_graph": module_graph_dot(arch, edges, external)}
    if not args.no_detailed:
        pictures["module_graph_detailed"] = module_graph_detailed_dot(arch, edges, external)
    if not args.no_assets:
        pictures["asset_graph"] = asset_graph_dot()

    args.out.mkdir(parents=True, exist_ok=True)
    formats = tuple(f.strip() for f in args.formats.split(",") if f.strip())
    for name, source in pictures.items():
        stem = args.out / name
        if args.dot_only:
            stem.with_suffix(".dot").write_text(source + "\n")
            print(stem.with_suffix(".dot"))
            continue
        for path in render(source, stem, formats, dpi=args.dpi if name != "module_graph_detailed" else 96):
            print(path.relative_to(REPO) if path.is_relative_to(REPO) else path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
