"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""

import os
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
