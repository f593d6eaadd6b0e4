"""Time per run and agreement of every third-party path on the default scenario, in one run.

    python tests/hosts/timing.py [--stop-time 2.0]

Run by hand from the repository root (not a test). It builds the FMUs into a temporary folder,
then runs the default robot track (the paper's 17.5 in move, original PID, no smoother) over
``--stop-time`` seconds through our master (Gauss-Seidel at T = 1 ms, Jacobi at T/10) and
through each third-party path, one after the other, and prints per path: the communication
step, the time per run (from loading the system to the last value, as each child measures it;
process start-up and imports excluded), and the max |difference| from our sampled-data loop
(Gauss-Seidel at T) in encoder counts and mm, at the instants both have.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from test_third_party import c_host_config, differences  # noqa: E402

from orchestrator import Experiment, default_system, simulate  # noqa: E402
from orchestrator.builder.build import ensure_built  # noqa: E402
from orchestrator.interop.export import write_container, write_osp, write_ssp  # noqa: E402

T = 1e-3


def child(tool: str, source, folder: Path, stop: float, step: float) -> dict:
    output = folder / f"{tool}.json"
    lib = str(Path(sys.prefix) / "lib")  # Ecos: the tbb wheel's libtbb.so.12
    env = dict(
        os.environ, LD_LIBRARY_PATH=os.pathsep.join(filter(None, [lib, os.environ.get("LD_LIBRARY_PATH")]))
    )
    subprocess.run(
        [sys.executable, str(HERE / "run_tool.py"), tool, str(source), str(output),
         "--stop-time", repr(stop), "--step-size", repr(step)],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip
    return json.loads(output.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=2.0)
    stop = parser.parse_args().stop_time
    with tempfile.TemporaryDirectory(prefix="robotrack_timing_") as tmp:
        folder = Path(tmp)
        os.environ["ROBOTRACK_BUILD_DIR"] = str(folder / "fmus")
        ensure_built(folder / "fmus", ["TrackPlant", "ServoChain", "TrajectoryGenerator"])
        system = default_system()
        experiment = Experiment(stop_time=stop)
        rows = []

        def ours(step, algorithm):
            start = time.perf_counter()
            result = simulate(system, Experiment(stop_time=stop, step_size=step, algorithm=algorithm))
            return result, time.perf_counter() - start

        reference, elapsed = ours(T, "gauss-seidel")
        rows.append(("robotrack master, Gauss-Seidel", T, elapsed, 0, 0.0))
        jacobi, elapsed = ours(T / 10, "jacobi")
        as_dict = {"time": jacobi.time[1:].tolist(), **{c: jacobi[c][1:].tolist() for c in jacobi.columns}}
        rows.append(
            ("robotrack master, Jacobi", T / 10, elapsed, *differences(as_dict, reference, T / 10)[:2])
        )

        ssp = write_ssp(system, experiment, folder / "track.ssp")
        osp = write_osp(system, experiment, folder / "osp").parent
        container = write_container(system, experiment, folder / "RobotTrack.fmu")
        for label, tool, source, step in (
            ("libcosim (SSP)", "libcosim-ssp", ssp, T / 10),
            ("libcosim (OSP)", "libcosim-osp", osp, T / 10),
            ("libcosim (from code)", "libcosim-code", "default", T / 10),
            ("fmpy SSP simulator", "fmpy-ssp", ssp, T / 10),
            ("Ecos (SSP)", "ecos-ssp", ssp, T / 10),
            ("FMU container under fmpy", "fmpy-container", container, T),
        ):
            result = child(tool, source, folder, stop, step)
            rows.append((label, step, result["elapsed"], *differences(result, reference, step)[:2]))

        from orchestrator.interop.fmi3 import build_all

        build_all(folder / "fmi3")
        result = child("robotrack-fmi3", folder / "fmi3", folder, stop, T)
        rows.append(("FMI 3.0, our master", T, result["elapsed"], *differences(result, reference, T)[:2]))

        compiler = "cc"
        host = folder / "fmi2_host"
        import fmpy

        subprocess.run([compiler, "-O1", "-I", str(Path(fmpy.__file__).parent / "c-code"),
                        str(HERE / "fmi2_host.c"), "-ldl", "-o", str(host)], check=True)  # fmt: skip
        config = c_host_config(system, Experiment(stop_time=stop, step_size=T), folder)
        start = time.perf_counter()
        subprocess.run([str(host), str(config), str(folder / "c.csv")], check=True,
                       capture_output=True)  # fmt: skip
        elapsed = time.perf_counter() - start  # the whole process: start-up included
        c = np.genfromtxt(folder / "c.csv", delimiter=",", names=True, deletechars="")
        as_dict = {"time": c["time"][1:].tolist(), **{n: c[n][1:].tolist() for n in c.dtype.names}}
        rows.append(("C host (process, incl. start-up)", T, elapsed, *differences(as_dict, reference, T)[:2]))

    print(f"default scenario, {stop:g} s simulated; differences from our Gauss-Seidel master at T = 1 ms")
    print(f"{'path':36s} {'step [s]':>9s} {'time/run [s]':>13s} {'counts':>7s} {'mm':>9s}")
    for label, step, elapsed, counts, mm in rows:
        print(f"{label:36s} {step:9.0e} {elapsed:13.3f} {counts:7d} {mm:9.4f}")


if __name__ == "__main__":
    main()
