"""The conformance matrix (``tests/hosts/conformance.py``): every importer, every step, exact.

The script runs the default move in each importer at T/10, T/3, T, 2T, 5T and one variable-step
sequence (T = 1 ms, the servo's sample time), each compared with our master at the same step and
coupling scheme; docs/third-party.md quotes its table. It runs in a child process (third-party
hosts and PythonFMU can crash at exit, SPEC section 6): this test checks its numbers.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent / "hosts" / "conformance.py"
COUNT = 0.57755e-3 * 0.0254  # m per encoder count


@pytest.fixture(scope="module")
def cells(build_dir, tmp_path_factory) -> list[dict]:
    output = tmp_path_factory.mktemp("conformance") / "cells.json"
    command = [sys.executable, str(SCRIPT), "--json", str(output)]
    process = subprocess.run(command, capture_output=True, text=True, timeout=900)
    assert output.exists(), (
        f"the conformance script wrote nothing ({process.returncode}):\n{process.stderr[-3000:]}"
    )
    print(process.stdout)
    return json.loads(output.read_text())["cells"]


def test_every_importer_at_every_step_is_our_loop_sample_for_sample(cells):
    checked = [c for c in cells if c["counts"] is not None and not c["importer"].startswith("for scale")]
    importers = {c["importer"] for c in checked}
    assert len(importers) == 19, sorted(importers)
    assert {c["step"] for c in checked} == {"T/10", "T/3", "T", "2T", "5T", "variable"}
    for c in checked:
        assert c["counts"] == 0, f"{c['importer']} at {c['step']}: {c['counts']} counts from robotrack"
        # Ecos's command line prints six decimals (of metres): half a micrometre is its resolution
        printed = 0.5e-6 if "Ecos command line" in c["importer"] else 1e-6 * COUNT
        assert c["position_m"] <= printed, f"{c['importer']} at {c['step']}: {c['position_m']} m"


def test_the_matrix_can_tell_two_loops_apart(cells):
    # the same comparison between our own Jacobi and Gauss-Seidel runs: the coupling delay shows
    scale = {c["step"]: c["counts"] for c in cells if c["importer"].startswith("for scale")}
    # measured: 3, 35 and 359 counts over 0.3 s at T, 2T and 5T
    assert scale["T"] >= 1 and scale["2T"] > 10 and scale["5T"] > 50, scale
