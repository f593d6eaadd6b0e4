"""The layout: the co-simulation core in rooms of one order, the tools on it, no import circle.

    python tests/test_layout.py        # prints the imports between the parts, and each module's size

The parts, top to bottom; each imports its own modules and the parts that its row allows
(:data:`MAY_IMPORT`), never a part above it:

    command line   orchestrator.cli, .run           everything (a tool when its command runs)
    tools          orchestrator.paper, .studies,    the core; no other tool
                   .identification, .interop, .tune,
                   .live
    -- the core ------------------------------------------------------------------------------
    sweep          orchestrator.sweep               measure, engine, builder, system, base, fmus
    measure        orchestrator.measure             engine, builder, system, base, fmus
    engine         orchestrator.engine              builder, system, base, fmus
    builder        orchestrator.builder             system, base, fmus
    system         orchestrator.system              base, fmus
    base           orchestrator (the API), .errors, nothing of ours
                   .checks, .files, .commands
    fmus           the FMU slaves                   nothing of orchestrator

The rooms: the system as data (components, connections, scenarios, cycles, the paper's
numbers), the builder (the FMUs, the build folder, a component's FMU file), the engine (the master
and everything that calls an FMU), the measures and figures (metrics, the residual vibration,
the loop's linear model), the sweep (many runs of one system, the shaper optimizer: what the
paper's report and the studies' commands share). The package's API (``orchestrator/__init__.py``)
imports the system and the engine by name when a name is first used (importlib, not an import
statement), so ``import orchestrator`` loads nothing. docs/architecture.md draws the same order.

An import is any ``import`` or ``from ... import`` of a module of ``fmus`` or ``orchestrator``,
at module level or inside a function. Checked here: no import against the order, no circle of
imports anywhere (the modules of one part included), every module in a part, at most
:data:`MAX_TOP_LEVEL` modules directly in ``orchestrator/``, none over ~800 lines, and a parser
that loads nothing heavy.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: the core's rooms, bottom to top: each may import the rooms before it
ROOMS = ("system", "builder", "engine", "measure", "sweep")
TOOLS = ("paper", "studies", "identification", "interop", "tune", "live")
#: the modules below every room: the package's API, the errors, the checks, files written whole,
#: what every command line shares
BASE = (
    "orchestrator",
    "orchestrator.errors",
    "orchestrator.checks",
    "orchestrator.files",
    "orchestrator.commands",
)
COMMAND_LINE = ("orchestrator.cli", "orchestrator.run")
#: part -> the other parts it may import
MAY_IMPORT = {
    "fmus": set(),
    "base": set(),
    **{room: {"fmus", "base", *ROOMS[:i]} for i, room in enumerate(ROOMS)},
    **{tool: {"fmus", "base", *ROOMS} for tool in TOOLS},
    "command line": {"fmus", "base", *ROOMS, *TOOLS},
}
MAX_LINES = 800
MAX_TOP_LEVEL = 8  # modules directly in orchestrator/: the API, errors, checks, files, the command line


def modules(root: Path = ROOT) -> dict[str, Path]:
    """Every module of ``fmus`` and ``orchestrator`` under ``root``: dotted name -> file."""
    found = {}
    for package in ("fmus", "orchestrator"):
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def imports(name: str, path: Path, known: Mapping[str, Path]) -> set[str]:
    """The modules of ``known`` that module ``name`` imports, anywhere in it (also inside functions)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return {m for m in found if m in known and m != name}


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the modules it imports, for every module under ``root``."""
    known = modules(root)
    return {name: imports(name, path, known) for name, path in known.items()}


def part(name: str) -> str:
    """The part that module ``name`` belongs to ("unplaced" if none)."""
    if name == "fmus" or name.startswith("fmus."):
        return "fmus"
    if name in BASE:
        return "base"
    if name in COMMAND_LINE:
        return "command line"
    pieces = name.split(".")
    if pieces[0] == "orchestrator" and len(pieces) > 1 and pieces[1] in (*ROOMS, *TOOLS):
        return pieces[1]
    return "unplaced"


def against_the_order(graph: Mapping[str, set[str]]) -> list[str]:
    """Every import that :data:`MAY_IMPORT` forbids, as ``"a -> b (part a may not import part b)"``."""
    found = []
    for source, targets in sorted(graph.items()):
        for target in sorted(targets):
            mine, theirs = part(source), part(target)
            if mine != theirs and theirs not in MAY_IMPORT.get(mine, set()):
                found.append(f"{source} -> {target} ({mine} may not import {theirs})")
    return found


def circles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The import circles of ``graph``: each set of modules that import one another, directly or
    through others (a strongly connected component of two or more, Tarjan's algorithm), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for target in sorted(graph.get(module, ())):
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while True:
                member = stack.pop()
                component.append(member)
                if member == module:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return sorted(found)


def graph_between_parts(graph: Mapping[str, set[str]]) -> dict[tuple[str, str], set[str]]:
    edges = defaultdict(set)
    for source, targets in graph.items():
        for target in targets:
            if part(source) != part(target):
                edges[part(source), part(target)].add(f"{source} -> {target}")
    return edges


# --- the tree ------------------------------------------------------------------------------------------


def test_every_module_is_in_a_part_and_few_are_directly_in_orchestrator():
    names = modules()
    unplaced = sorted(name for name in names if part(name) == "unplaced")
    assert not unplaced, f"modules in no part (a room, a tool, the base or the command line): {unplaced}"
    top = sorted(name for name, path in names.items() if path.parent == ROOT / "orchestrator")
    assert len(top) <= MAX_TOP_LEVEL, top
    for room in ROOMS:
        assert (ROOT / "orchestrator" / room / "__init__.py").is_file(), room


def test_every_import_follows_the_order_of_the_rooms():
    """The core imports no tool, a tool no other tool, fmus nothing of orchestrator, a room only the
    rooms below it."""
    found = against_the_order(import_graph())
    assert not found, "\n".join(found)


def test_no_import_circle_in_fmus_and_orchestrator():
    found = circles(import_graph())
    assert not found, f"import circles: {found}"


def test_the_tool_packages_that_describe_commands_import_nothing_heavy():
    # what robotrack --help loads: the packages' __init__ and the modules they import
    known = modules()
    for tool in TOOLS:
        path = ROOT / "orchestrator" / tool / "__init__.py"
        names = imports(f"orchestrator.{tool}", path, known)
        assert names <= {
            "orchestrator.commands",
            "orchestrator.sweep",
            "orchestrator.system.track",
            "fmus.servo_chain",
            "fmus.slave_support",
        }, (tool, names)
    light = imports("orchestrator.sweep", ROOT / "orchestrator" / "sweep" / "__init__.py", known)
    assert light <= {"orchestrator.system.track"}, light


def test_no_module_is_over_about_800_lines():
    sizes = {name: len(path.read_text().splitlines()) for name, path in modules().items()}
    assert max(sizes.values()) <= MAX_LINES, sorted(sizes.items(), key=lambda item: -item[1])[:3]


def test_the_command_line_parser_loads_no_heavy_library():
    """``robotrack --help`` (measured: 0.13 s, was 1.6 s) builds the whole parser; it must not
    import numpy, scipy, python-control, Dask, fmpy or matplotlib (a child process: a clean slate)."""
    import subprocess

    code = (
        "import sys; from orchestrator.cli import build_parser; build_parser(); "
        "print(sorted({m.split('.')[0] for m in sys.modules} & "
        "{'numpy', 'scipy', 'control', 'dask', 'distributed', 'fmpy', 'matplotlib'}))"
    )
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert child.returncode == 0, child.stderr
    assert child.stdout.strip() == "[]", child.stdout


# --- the checker, on trees made for it --------------------------------------------------------------


def _tree(root: Path, files: Mapping[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_checker_finds_a_circle_through_an_import_inside_a_function(tmp_path):
    root = _tree(
        tmp_path,
        {
            "fmus/__init__.py": "",
            "orchestrator/__init__.py": "",
            "orchestrator/system/__init__.py": "",
            "orchestrator/system/a.py": "from . import b\n",
            "orchestrator/system/b.py": "def f():\n    from .c import value\n    return value\n",
            "orchestrator/system/c.py": "import orchestrator.system.a\n\nvalue = 1\n",
            "orchestrator/system/d.py": "from .a import b\n",  # into the circle, not on it
            "orchestrator/engine/__init__.py": "",
            "orchestrator/engine/e.py": "from ..system import d\n",
        },
    )
    graph = import_graph(root)
    assert graph["orchestrator.system.b"] == {"orchestrator.system.c"}  # the import inside f
    assert circles(graph) == [["orchestrator.system.a", "orchestrator.system.b", "orchestrator.system.c"]]
    assert against_the_order(graph) == []


def test_the_checker_finds_a_circle_of_two_and_one_between_packages():
    graph = {
        "orchestrator.measure.plots": {"orchestrator.files"},
        "orchestrator.files": {"orchestrator.measure.plots"},
        "orchestrator.measure.metrics": set(),
    }
    assert circles(graph) == [["orchestrator.files", "orchestrator.measure.plots"]]
    assert circles({"orchestrator.measure.metrics": set()}) == []


def test_the_checker_reports_each_import_against_the_order():
    graph = {
        "orchestrator.system.cycles": {"orchestrator.engine.master", "orchestrator.system.description"},
        "orchestrator.engine.master": {"orchestrator.builder.catalogue", "orchestrator.files"},
        "orchestrator.builder.catalogue": {"orchestrator.system.description"},
        "orchestrator.paper.experiments": {"orchestrator.studies.shaping", "orchestrator.sweep.optimize"},
        "orchestrator.studies.shaping": set(),
        "orchestrator.sweep.optimize": {"orchestrator.cli"},
        "fmus.track_plant": {"orchestrator.system.track"},
        "orchestrator.cli": {"orchestrator.paper.experiments"},
        "orchestrator.system.description": set(),
        "orchestrator.system.track": set(),
        "orchestrator.files": set(),
    }
    assert against_the_order(graph) == [
        "fmus.track_plant -> orchestrator.system.track (fmus may not import system)",
        "orchestrator.paper.experiments -> orchestrator.studies.shaping (paper may not import studies)",
        "orchestrator.sweep.optimize -> orchestrator.cli (sweep may not import command line)",
        "orchestrator.system.cycles -> orchestrator.engine.master (system may not import engine)",
    ]


def main() -> None:
    graph = import_graph()
    sizes = {name: len(path.read_text().splitlines()) for name, path in modules().items()}
    for (source, target), edges in sorted(graph_between_parts(graph).items()):
        print(f"{source:>15} -> {target:<15} ({len(edges)} imports)")
    print()
    for name, size in sorted(sizes.items()):
        print(f"{size:6d}  {name}  [{part(name)}]")
    for problem in against_the_order(graph) + [f"circle: {c}" for c in circles(graph)]:
        print(problem)


if __name__ == "__main__":
    sys.exit(main())
