"""The conformance matrix: every importer, at several communication steps, against our master.

    python tests/hosts/conformance.py [--stop-time S] [--json OUT.json]

Runs the default system (the paper's 17.5 in move, original PID, no smoother) for ``S``
simulated seconds (default 0.3 s: through the peak torque) in every importer we can run here,
at the steps T/10, T/3 (off the sample grid), T, 2T, 5T (T = 1 ms, the servo's sample time) and
one variable-step sequence, and compares each run with our master at the same step and with the
same coupling scheme (Gauss-Seidel or Jacobi): the importers that step the components one after
the other against our Gauss-Seidel master, the parallel ones against our Jacobi master. Our
master itself is compared with the independent loop of ``tests/reference_loop.py``, which is
also the reference of the variable-step sequence (our master steps at a fixed step).

Each cell is the largest difference in encoder counts over the run (0: the same loop, sample
for sample), "-" where the importer cannot take that step. The table is printed as Markdown;
``--json`` also writes every cell with the track position difference [m] and the run time.

Third-party importers run in child processes (``run_tool.py``), our master and the reference in
this one, which leaves with ``os._exit`` (SPEC section 6). Needs: libcosimpy, ecospy with tbb
(``LD_LIBRARY_PATH`` is set for its child), fmu-manipulation-toolbox, pythonfmu3, a C compiler
for the C host. Neither the C host nor Ecos's command line gets LD_PRELOAD: the FMUs' loader
finds the Python.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

HOSTS = Path(__file__).resolve().parent
sys.path.insert(0, str(HOSTS.parent))  # tests/: the reference loop

from reference_loop import T, reference_loop  # noqa: E402

STEPS = {"T/10": T / 10, "T/3": T / 3, "T": T, "2T": 2 * T, "5T": 5 * T}
#: a variable-step sequence (ms), repeated: steps below, at and above T, on and off the grid
VARIABLE_MS = (0.4, 1.7, 0.1, 0.8, 2.5, 1.0, 0.25, 3.1, 0.15)
GAUSS_SEIDEL, JACOBI = "gauss-seidel", "jacobi"
COUNT = 0.57755e-3 * 0.0254  # m of track per encoder count


def variable_points(stop_time: float) -> np.ndarray:
    points = [0.0]
    i = 0
    while points[-1] < stop_time - 1e-12:
        points.append(min(stop_time, points[-1] + VARIABLE_MS[i % len(VARIABLE_MS)] * 1e-3))
        i += 1
    return np.array(points)


def ours(step: float, n: int, algorithm: str) -> dict:
    from orchestrator import Experiment, default_system, simulate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the step warnings: what is measured here
        result = simulate(
            default_system(), Experiment(stop_time=n * step, step_size=step, algorithm=algorithm)
        )
    return {column: result[column] for column in result.columns}


def compare(tool: dict, reference: dict) -> dict:
    """Largest differences of a tool's run from a reference with the same points (k = 1..n)."""
    n = len(tool["time"])
    times = np.asarray(tool["time"])
    np.testing.assert_allclose(times, reference["time"][1 : n + 1], rtol=0, atol=1e-9, err_msg="time points")
    counts = np.abs(np.asarray(tool["servo.encoder_counts"]) - reference["servo.encoder_counts"][1 : n + 1])
    position = np.abs(np.asarray(tool["plant.position"]) - reference["plant.position"][1 : n + 1])
    return {"counts": int(counts.max()), "position_m": float(position.max()), "steps": n}


def reference(points: np.ndarray, algorithm: str) -> dict:
    from orchestrator import default_system

    move = default_system().component("trajectory").parameters
    loop = reference_loop(points, move, algorithm=algorithm)
    loop["plant.position"] = loop["plant.theta"] * 636.62 * COUNT  # lead = counts/rad x m/count
    return loop


def run_tool(tool: str, source: str, folder: Path, stop_time: float, steps: list[float]) -> list[dict]:
    output = folder / f"{tool}.json"
    env = dict(os.environ)
    if tool.startswith("ecos"):
        env["LD_LIBRARY_PATH"] = os.pathsep.join(
            filter(None, [str(Path(sys.prefix) / "lib"), env.get("LD_LIBRARY_PATH")])
        )
    arguments = [
        sys.executable,
        str(HOSTS / "run_tool.py"),
        tool,
        source,
        str(output),
        "--stop-time",
        repr(stop_time),
    ]
    for step in steps:
        arguments += ["--step-size", repr(step)]
    process = subprocess.run(arguments, capture_output=True, text=True, timeout=600, env=env)
    if not output.exists():
        raise RuntimeError(f"{tool} wrote no result (exit {process.returncode}):\n{process.stderr[-3000:]}")
    data = json.loads(output.read_text())
    return data["runs"] if "runs" in data else [data]


def c_host(folder: Path) -> Path | None:
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None
    import fmpy

    executable = folder / "fmi2_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    source = str(HOSTS / "fmi2_host.c")
    subprocess.run([compiler, "-O1", "-I", str(headers), source, "-ldl", "-o", str(executable)],
                   check=True, capture_output=True, text=True)  # fmt: skip
    return executable


def run_c_host(executable: Path, folder: Path, points: np.ndarray, native: bool = False) -> dict:
    from fmpy import extract

    from orchestrator import default_system
    from orchestrator.builder.catalogue import resolve_fmus
    from orchestrator.system.description import gauss_seidel_order, model_info

    system = default_system()
    paths = resolve_fmus(system, native=native)
    folder = folder / ("native" if native else "python")
    models = {name: model_info(path) for name, path in paths.items()}
    lines = []
    for component in system.components:
        info = models[component.name]
        unzipped = extract(str(paths[component.name]), unzipdir=str(folder / f"c_{component.name}"))
        lines.append(f"fmu {component.name} {unzipped} {info.model_identifier} {info.guid}")
        for name, value in component.parameters.items():
            port = info.ports[name]
            lines.append(f"{port.type.lower()} {component.name} {port.value_reference} {value!r}")
    for connection in system.connections:
        (a, _, x), (b, _, y) = connection.source.partition("."), connection.target.partition(".")
        out, in_ = models[a].ports[x], models[b].ports[y]
        lines.append(f"connect {out.type.lower()} {a} {out.value_reference} {b} {in_.value_reference}")
    for column in ("servo.encoder_counts", "plant.position"):
        name, _, variable = column.partition(".")
        port = models[name].ports[variable]
        lines.append(f"record {port.type.lower()} {name} {port.value_reference} {column}")
    lines.append("order " + " ".join(gauss_seidel_order(system, models)))
    (folder / "points.txt").write_text("\n".join(repr(float(t)) for t in points) + "\n")
    lines.append(f"points {folder / 'points.txt'}")
    config = folder / "c_host.cfg"
    config.write_text("\n".join(lines) + "\n")
    output = folder / "c_host.csv"
    # nothing preloaded: the FMUs' loader finds the Python (fmus/loader.c)
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "ROBOTRACK_LIBPYTHON")}
    start = time.perf_counter()
    process = subprocess.run([str(executable), str(config), str(output)], capture_output=True, text=True,
                             timeout=600, env=env)  # fmt: skip
    if process.returncode != 0 or not output.exists():
        raise RuntimeError(f"the C host failed ({process.returncode}): {process.stderr[-2000:]}")
    rows = np.genfromtxt(output, delimiter=",", names=True, deletechars="")
    return {
        "time": rows["time"][1:].tolist(),
        "servo.encoder_counts": rows["servo.encoder_counts"][1:].tolist(),
        "plant.position": rows["plant.position"][1:].tolist(),
        "elapsed": time.perf_counter() - start,
    }


#: (row label, tool, coupling scheme, what the tool loads)
IMPORTERS = [
    ("fmpy simulate_fmu, each FMU alone", "fmpy-fmu", GAUSS_SEIDEL, "default"),
    ("fmpy SSP simulator", "fmpy-ssp", JACOBI, "ssp"),
    ("libcosim from the SSP", "libcosim-ssp", JACOBI, "ssp"),
    ("libcosim from code", "libcosim-code", JACOBI, "default"),
    ("Ecos from the SSP", "ecos-ssp", JACOBI, "ssp"),
    ("Ecos command line (C++ host, no LD_PRELOAD)", "ecos-cli", JACOBI, "ssp"),
    ("FMU container under fmpy", "fmpy-container", GAUSS_SEIDEL, "container"),
    ("FMI 3.0 FMUs, our master", "robotrack-fmi3", GAUSS_SEIDEL, "fmi3"),
    # the native C twins (orchestrator.builder.native), against our master on the pythonfmu FMUs
    ("native FMUs: our master", "robotrack-native", GAUSS_SEIDEL, "default"),
    ("native FMUs: fmpy SSP simulator", "fmpy-ssp", JACOBI, "ssp-native"),
    ("native FMUs: libcosim from the SSP", "libcosim-ssp", JACOBI, "ssp-native"),
    ("native FMUs: Ecos from the SSP", "ecos-ssp", JACOBI, "ssp-native"),
    ("native FMUs: Ecos command line", "ecos-cli", JACOBI, "ssp-native"),
    ("native FMUs: FMU container under fmpy", "fmpy-container", GAUSS_SEIDEL, "container-native"),
    ("native FMI 3.0 FMUs, our master", "robotrack-fmi3", GAUSS_SEIDEL, "fmi3-native"),
]


def matrix(stop_time: float, folder: Path) -> list[dict]:
    from orchestrator import Experiment, default_system
    from orchestrator.interop.export import write_container, write_ssp
    from orchestrator.interop.fmi3 import build_all

    cells = []

    def cell(label, algorithm, column, result):
        cells.append({"importer": label, "algorithm": algorithm, "step": column, **result})

    for column, step in STEPS.items():  # for scale: what the coupling scheme alone makes
        n = round(stop_time / step)
        jacobi = {name: values[1:] for name, values in ours(step, n, JACOBI).items()}
        cell("for scale: robotrack Jacobi", JACOBI, column, compare(jacobi, ours(step, n, GAUSS_SEIDEL)))
    for algorithm in (GAUSS_SEIDEL, JACOBI):
        label = f"robotrack master ({algorithm})"
        for column, step in STEPS.items():
            n = round(stop_time / step)
            run = {name: values[1:] for name, values in ours(step, n, algorithm).items()}
            cell(label, algorithm, column, compare(run, reference(np.arange(n + 1) * step, algorithm)))
        cell(label, algorithm, "variable", {"counts": None})
    sources = {"default": "default"}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sources["ssp"] = str(
            write_ssp(default_system(), Experiment(stop_time=stop_time), folder / "track.ssp")
        )
        sources["ssp-native"] = str(
            write_ssp(default_system(), Experiment(stop_time=stop_time), folder / "native.ssp", native=True)
        )
        for step in STEPS.values():
            for kind, native in (("container", False), ("container-native", True)):
                target = folder / f"{kind}_{step!r}.fmu"
                write_container(default_system(), Experiment(stop_time=stop_time), target, step_size=step,
                                native=native)  # fmt: skip
    sources["container"] = str(folder / "container_{step}.fmu")
    sources["container-native"] = str(folder / "container-native_{step}.fmu")
    build_all(folder / "fmi3")
    sources["fmi3"] = str(folder / "fmi3")
    from orchestrator.builder.native import build_native_fmu

    for model in ("TrajectoryGenerator", "ServoChain", "TrackPlant"):
        build_native_fmu(model, folder / "fmi3-native", 3)
    sources["fmi3-native"] = str(folder / "fmi3-native")
    for label, tool, algorithm, source in IMPORTERS:
        runs = run_tool(tool, sources[source], folder, stop_time, list(STEPS.values()))
        for (column, _), run in zip(STEPS.items(), runs, strict=True):
            step, n = run["step"], len(run["time"])
            result = compare(run, {**ours(step, n, algorithm), "time": np.arange(n + 1) * step})
            cell(label, algorithm, column, {**result, "elapsed": run["elapsed"]})
        cell(label, algorithm, "variable", {"counts": None})
    host = c_host(folder)
    for native in (False, True) if host is not None else ():
        label = "native FMUs: C host" if native else "C host (FMI C API), no LD_PRELOAD"
        for column, step in STEPS.items():
            n = round(stop_time / step)
            run = run_c_host(host, folder, np.arange(n + 1) * step, native)
            result = compare(run, {**ours(step, n, GAUSS_SEIDEL), "time": np.arange(n + 1) * step})
            cell(label, GAUSS_SEIDEL, column, {**result, "elapsed": run["elapsed"]})
        points = variable_points(stop_time)
        run = run_c_host(host, folder, points, native)
        cell(
            label,
            GAUSS_SEIDEL,
            "variable",
            {**compare(run, reference(points, GAUSS_SEIDEL)), "elapsed": run["elapsed"]},
        )
    return cells


def table(cells: list[dict]) -> str:
    columns = [*STEPS, "variable"]
    rows = {}
    for c in cells:
        rows.setdefault((c["importer"], c["algorithm"]), {})[c["step"]] = c
    lines = [
        "| importer | scheme | compared with | " + " | ".join(columns) + " |",
        "|---|---|---|" + "---|" * len(columns),
    ]
    for (importer, algorithm), by_step in rows.items():
        against = "independent loop" if importer.startswith("robotrack") else f"robotrack {algorithm}"
        if importer.startswith("for scale"):
            against = "robotrack gauss-seidel"
        values = []
        for column in columns:
            c = by_step.get(column, {"counts": None})
            values.append("-" if c["counts"] is None else str(c["counts"]))
        if importer.startswith(("C host", "native FMUs: C host")):
            against += " (variable: independent loop)"
        lines.append(f"| {importer} | {algorithm} | {against} | " + " | ".join(values) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=0.3)
    parser.add_argument("--json", help="write every cell here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="robotrack_conformance_") as tmp:
        folder = Path(tmp)
        os.environ.setdefault("ROBOTRACK_BUILD_DIR", str(folder / "fmus"))
        start = time.perf_counter()
        cells = matrix(args.stop_time, folder)
        elapsed = time.perf_counter() - start
    print(f"Max |difference| in encoder counts over {args.stop_time:g} s of the default move "
          f"(T = 1 ms; '-': the importer takes no such step); {elapsed:.0f} s in all\n")  # fmt: skip
    print(table(cells))
    if args.json:
        Path(args.json).write_text(json.dumps({"stop_time": args.stop_time, "cells": cells}, indent=1))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
