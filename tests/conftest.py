"""Shared fixtures: the FMUs are built once per test session into a temporary build folder.

The test process loads pythonfmu FMUs, whose binary can crash during interpreter finalisation
after every test has run (SPEC section 6). A crash there would turn a green run red, so the
session ends with a hard exit carrying pytest's own exit status, once its report is printed.
"""

import os
import sys
from pathlib import Path

import pytest

from orchestrator.build import ensure_built


@pytest.fixture(scope="session", autouse=True)
def build_dir(tmp_path_factory) -> Path:
    """A build folder holding freshly built FMUs of every model, $ROBOTRACK_BUILD_DIR for the
    whole session (and the processes the tests start), so that no test builds into the user's
    cache; $XDG_CACHE_HOME points into the session's temporary folder too."""
    folder = tmp_path_factory.mktemp("fmus")
    saved = {name: os.environ.get(name) for name in ("ROBOTRACK_BUILD_DIR", "XDG_CACHE_HOME")}
    os.environ["ROBOTRACK_BUILD_DIR"] = str(folder)
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    ensure_built(folder)
    yield folder
    for name, value in saved.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


@pytest.fixture(scope="session")
def fmu_paths(build_dir) -> dict[str, Path]:
    """Model name -> its FMU in the session's build folder."""
    return ensure_built(build_dir)


_EXIT_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["status"] = int(exitstatus)


def pytest_unconfigure(config):
    # the last hook: the terminal summary is written; skip the interpreter's finalisation
    if "status" in _EXIT_STATUS and os.environ.get("ROBOTRACK_TEST_SOFT_EXIT") != "1":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["status"])
