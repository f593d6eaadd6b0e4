"""The layout: the co-simulation core apart from its tools, arrows one way, no module too big.

    python tests/test_layout.py        # prints the import graph between the parts

The parts: ``fmus`` (the FMU slaves, standard library and pythonfmu only); the core, the modules
directly in ``orchestrator/`` (system, build, build3, catalogue, master, instances, exchange,
fmilog, simulators, results, metrics, vibration, plots, cycles, cycle_plots, loop, track, moves,
errors, checks, interrupt, commands); the command line (``cli``, ``run``), which may import
everything; and the tools, one sub-package each (``paper``, ``studies``, ``identification``,
``interop``, ``tune``). A tool imports the core and its own modules; of another tool only its public modules
(:data:`PUBLIC`). The core imports no tool. Nothing in ``fmus`` imports ``orchestrator``.
"""

from __future__ import annotations

import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOOLS = ("paper", "studies", "identification", "interop", "tune")
COMMAND_LINE = ("orchestrator.cli", "orchestrator.run")
#: the modules of a tool that other tools may use (its API): the optimizer and the shapers' types
PUBLIC = {"orchestrator.studies", "orchestrator.sweep.optimize", "orchestrator.sweep.shaping"}
MAX_LINES = 800


def modules() -> dict[str, Path]:
    found = {}
    for package in ("fmus", "orchestrator"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            found[".".join(parts)] = path
    return found


def imports(name: str, path: Path) -> set[str]:
    """The project modules that ``name`` imports, anywhere in it (also inside functions)."""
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
    known = modules()
    return {m for m in found if m in known and m != name}


def part(name: str) -> str:
    if name.startswith("fmus"):
        return "fmus"
    if name in COMMAND_LINE:
        return "command line"
    pieces = name.split(".")
    if len(pieces) > 1 and pieces[1] in TOOLS:
        return pieces[1]
    return "core"


def graph() -> dict[tuple[str, str], set[str]]:
    edges = defaultdict(set)
    for name, path in modules().items():
        for target in imports(name, path):
            if part(name) != part(target):
                edges[part(name), part(target)].add(f"{name} -> {target}")
    return edges


def test_the_core_imports_no_tool_and_fmus_imports_nothing_of_orchestrator():
    for (source, target), edges in graph().items():
        if source == "core":
            assert target in ("fmus",), sorted(edges)
        if source == "fmus":
            raise AssertionError(f"fmus imports {target}: {sorted(edges)}")


def test_tools_import_the_core_and_only_the_public_modules_of_other_tools():
    for (source, target), edges in graph().items():
        if source in TOOLS and target in TOOLS:
            private = [e for e in edges if e.split(" -> ")[1] not in PUBLIC]
            assert not private, f"{source} reaches into {target}'s internals: {sorted(private)}"


def test_the_tool_packages_that_describe_commands_import_nothing_heavy():
    # what robotrack --help loads: the packages' __init__ and the modules they import
    for tool in TOOLS:
        path = ROOT / "orchestrator" / tool / "__init__.py"
        names = imports(f"orchestrator.{tool}", path)
        assert names <= {
            "orchestrator.commands",
            "orchestrator.sweep",
            "orchestrator.system.track",
            "fmus.servo_chain",
            "fmus.slave_support",
        }, (
            tool,
            names,
        )


def test_no_module_is_over_about_800_lines():
    sizes = {name: len(path.read_text().splitlines()) for name, path in modules().items()}
    assert max(sizes.values()) <= MAX_LINES, sorted(sizes.items(), key=lambda item: -item[1])[:3]


def main() -> None:
    sizes = {name: len(path.read_text().splitlines()) for name, path in modules().items()}
    for (source, target), edges in sorted(graph().items()):
        print(f"{source:>15} -> {target:<15} ({len(edges)} imports)")
    print()
    for name, size in sorted(sizes.items()):
        print(f"{size:6d}  {name}  [{part(name)}]")


if __name__ == "__main__":
    sys.exit(main())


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
