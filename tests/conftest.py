"""Shared fixtures: the FMUs are built once per test session into a temporary folder.

The test process loads pythonfmu FMUs, whose binary can crash during interpreter finalisation
after every test has run (SPEC section 6). A crash there would turn a green run red, so the
session ends with a hard exit carrying pytest's own exit status, once its report is printed.
"""

import os
import sys
from pathlib import Path

import pytest

from fmus import MODELS
from orchestrator.build import build_fmu


@pytest.fixture(scope="session")
def build_dir(tmp_path_factory) -> Path:
    """A folder holding freshly built FMUs of every model; also $ROBOTRACK_BUILD_DIR for the tests."""
    folder = tmp_path_factory.mktemp("fmus")
    for source in MODELS.values():
        if source.exists():
            build_fmu(source, folder)
    previous = os.environ.get("ROBOTRACK_BUILD_DIR")
    os.environ["ROBOTRACK_BUILD_DIR"] = str(folder)
    yield folder
    if previous is None:
        os.environ.pop("ROBOTRACK_BUILD_DIR", None)
    else:
        os.environ["ROBOTRACK_BUILD_DIR"] = previous


@pytest.fixture(scope="session")
def fmu_paths(build_dir) -> dict[str, Path]:
    return {path.stem: path for path in build_dir.glob("*.fmu")}


_EXIT_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["status"] = int(exitstatus)


def pytest_unconfigure(config):
    # the last hook: the terminal summary is written; skip the interpreter's finalisation
    if "status" in _EXIT_STATUS and os.environ.get("ROBOTRACK_TEST_SOFT_EXIT") != "1":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["status"])
