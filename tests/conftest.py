"""Shared fixtures: the FMUs are built once per test session into a temporary build folder.

The test process loads pythonfmu FMUs, whose binary can crash during interpreter finalisation
after every test has run (SPEC section 6). A crash there would turn a green run red, so the
session ends with a hard exit carrying pytest's own exit status, once its report is printed.
"""

import os
import sys
from pathlib import Path

import pytest

from orchestrator.builder.build import ensure_built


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


#: what the documented examples' harness (tests/test_docs.py) did: how -> [(example, command, why)]
DOC_COMMANDS = pytest.StashKey[dict]()


@pytest.fixture(scope="session")
def doc_commands(request) -> dict:
    """Where tests/test_docs.py records each documented command it ran, or did not and why."""
    return request.config.stash.setdefault(DOC_COMMANDS, {})


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The count of documented commands the harness ran, of the output blocks and figures it
    compared with what their commands printed and drew, and of those it did not, with why."""
    done = config.stash.get(DOC_COMMANDS, None)
    if not done:
        return
    count = {how: len(done.get(how, [])) for how in ("ran", "quick", "slow", "skipped")}
    write = terminalreporter.write_line
    terminalreporter.write_sep("-", "documented examples (README.md, docs/*.md)")
    write(
        f"{count['ran'] + count['quick']} commands and Python blocks ran: {count['ran']} as written, "
        f"{count['quick']} with their quick options; {count['slow']} slow ones not run (-m slow runs "
        f"them); {count['skipped']} not run"
    )
    compared = done.get("compared", [])
    write(
        f"{len(compared)} output blocks compared with what their commands printed "
        f"({sum(int(lines) for _, lines, _ in compared)} documented lines); "
        f"{len(done.get('not compared', []))} not compared; {len(done.get('figures', []))} figures in docs/ "
        "compared with what their commands drew"
    )
    for how, title in (("quick", "with quick options"), ("slow", "slow, not run"), ("skipped", "not run")):
        for example, command, why in done.get(how, []):
            write(f"  {title}: {command} ({why}; {example.split()[0]})")
    for example, command, why in done.get("not compared", []):
        write(f"  output not compared: {command} ({why}; {example.split()[0]})")


_EXIT_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _EXIT_STATUS["status"] = int(exitstatus)


def pytest_unconfigure(config):
    # the last hook: the terminal summary is written; skip the interpreter's finalisation
    if "status" in _EXIT_STATUS and os.environ.get("ROBOTRACK_TEST_SOFT_EXIT") != "1":
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT_STATUS["status"])
