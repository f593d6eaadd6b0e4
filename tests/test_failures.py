"""What each importer does with a failing FMU (``tests/hosts/failures.py``), and that our FMUs'
refusals never pass as numbers in any of them.

The script runs every case in a child process of its own (a crash is one of the outcomes);
docs/third-party.md quotes its table.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent / "hosts" / "failures.py"


@pytest.fixture(scope="module")
def cells(build_dir, tmp_path_factory) -> dict:
    output = tmp_path_factory.mktemp("failures") / "cells.json"
    process = subprocess.run([sys.executable, str(SCRIPT), "--json", str(output)], capture_output=True,
                             text=True, timeout=600)  # fmt: skip
    assert output.exists(), f"the script wrote nothing ({process.returncode}):\n{process.stderr[-3000:]}"
    return {(c["importer"], c["case"]): c for c in json.loads(output.read_text())}


@pytest.mark.parametrize("case", ["nan-input", "bad-parameter"])
def test_our_refusals_stop_every_importer_or_show_as_nan(cells, case):
    for importer in ("robotrack", "fmpy-simulate_fmu", "fmpy-ssp", "libcosim-ssp", "ecos-ssp"):
        cell = cells[(importer, case)]
        assert "with numbers" not in cell["cell"] and "no error" not in cell["cell"], (importer, cell["cell"])
    assert cells[("ecos-ssp", case)]["cell"].startswith("carries on to 0.1 s; outputs NaN"), (
        "Ecos: NaN, no crash"
    )


def test_our_master_stops_on_every_failure_with_the_message(cells):
    for case in ("discard", "fatal", "nan-input", "bad-parameter"):
        cell = cells[("robotrack", case)]
        assert cell["outcome"] == "stopped" and cell["told"], cell


def test_why_not_discard_the_measured_importers_that_ignore_it(cells):
    # the reason our FMUs do not refuse with fmi2Discard: fmpy ends early without an error, and
    # Ecos carries on with plausible numbers (the failing FMU's last values)
    assert cells[("fmpy-simulate_fmu", "discard")]["cell"].startswith("ends at t = 0.05 s, no error")
    assert cells[("ecos-ssp", "discard")]["cell"].startswith("carries on to 0.1 s with numbers")
