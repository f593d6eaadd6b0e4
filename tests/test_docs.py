"""Every shell command and Python example of README.md and docs/*.md runs, as a user runs it.

What counts as an example, in the Markdown:

- each line of a ``sh`` block (a command; a trailing ``# comment`` is the shell's, ``&&`` chains
  run link by link);
- each ``$ ``-prefixed line of a ``text`` block (a command of a transcript; the lines after it are
  its output as it was, not checked here);
- each ``python`` block, as a script.

A ``text`` block without ``$`` lines is output or a synopsis (``robotrack identify LOG.csv
[--plot FIG.png] ...``), never run. Each document's examples run in order, in one copy of the
project (the commands' relative paths are the project's; what they write stays in the copy), in
a child process (the FMUs' binary may crash at a Python process's exit, SPEC section 6), with the
session's build folder. A command needed by a later one (``record`` before ``identify``) runs
first when the later one is selected alone.

How a documented command runs here, by its text (:data:`RULES`): as written; with its quick
options (a long command with a documented quick form); only with ``-m slow`` (a long command
without one, as written: ``python -m pytest -m slow tests/test_docs.py``); or not at all, with the
reason (a command that needs what a test cannot have, and the environment set-up the tests run in).
The session's summary prints how many commands ran, and how (``conftest.pytest_terminal_summary``).
A rule that matches no documented command fails: the table follows the documents.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELLS = ("sh", "bash", "shell", "console")
TIMEOUT = 900  # s per command: a runaway fails instead of hanging the suite


@dataclass(frozen=True)
class Rule:
    """How a documented command runs in the tests: ``how`` is "quick" (``with`` replaces it),
    "slow" (as written, only with -m slow) or "skip"; ``why`` says why."""

    how: str
    why: str
    with_: str = ""


SETUP = "environment set-up: the tests run inside it (.ci/run runs the set-up as written)"
#: by command text (without its comment); the set-up links of a chain are matched by their start
RULES = {
    "python3 -m venv .venv": Rule("skip", SETUP),
    ". .venv/bin/activate": Rule("skip", SETUP),
    "pip install -e .": Rule("skip", SETUP),
    'pip install -q -e ".[test]"': Rule("skip", SETUP),
    "python -m pytest": Rule("skip", "the test suite itself, which is running"),
    "robotrack sweep scenarios/sweeps/sweep_tau.toml --scheduler tcp://10.0.0.1:8786": Rule(
        "skip", "needs a running Dask scheduler at that address"
    ),
    "robotrack reproduce --out results/reproduce": Rule("slow", "about 75 s on 2 cores"),
    "robotrack reproduce --optimizer full": Rule("slow", "about 5 min on 2 cores"),
    "robotrack reproduce --optimizer off": Rule(
        "slow", "about 35 s on 2 cores; the Python example of docs/reproduce.md runs the same code, quick"
    ),
    "python benchmarks/identification_monte_carlo.py --seeds 20": Rule(
        "quick", "about 10 min with 20 seeds", "python benchmarks/identification_monte_carlo.py --seeds 2"
    ),
    "robotrack optimize": Rule("quick", "about 4 min", "robotrack optimize --quick --refinements 0"),
    "robotrack optimize --quick": Rule(
        "quick", "about 1 min; the grid only", "robotrack optimize --quick --refinements 0"
    ),
    "robotrack optimize --max-increase 5": Rule(
        "quick", "about 4 min", "robotrack optimize --max-increase 5 --quick --refinements 0"
    ),
    "robotrack optimize --max-vibration 0.015": Rule(
        "quick", "about 4 min", "robotrack optimize --max-vibration 0.015 --quick --refinements 0"
    ),
    "robotrack optimize --uncertainty 0": Rule(
        "quick", "about 1 min", "robotrack optimize --uncertainty 0 --quick --refinements 0"
    ),
    "robotrack optimize --scenario scenarios/wafer_cycle.toml --quick": Rule(
        "quick",
        "about 14 min on 2 cores (35 candidates x 9 plants of a 20-move cycle); the nominal plant only",
        "robotrack optimize --scenario scenarios/wafer_cycle.toml --quick --refinements 0 --uncertainty 0",
    ),
    "robotrack optimize --scenario results/mytrack.toml --out results/mytrack_optimize": Rule(
        "quick",
        "about 4 min; its grid only",
        "robotrack optimize --scenario results/mytrack.toml --out results/mytrack_optimize --quick "
        "--refinements 0",
    ),
    "robotrack reproduce --scenario results/mytrack.toml --out results/mytrack_report": Rule(
        "slow", "about 70 s on 2 cores; tests/test_your_track.py runs the same report, quick"
    ),
    "LD_LIBRARY_PATH=.venv/lib ./ecos simulate --path track.ssp --stopTime 2 --stepSize 0.001 --parameterSet "
    "parameters": Rule(
        "quick",
        "the copy of the project has no .venv: the harness puts the venv's lib/ on LD_LIBRARY_PATH",
        "./ecos simulate --path track.ssp --stopTime 2 --stepSize 0.001 --parameterSet parameters",
    ),
    "robotrack optimize --rank-by plant": Rule(
        "quick", "about 4 min", "robotrack optimize --rank-by plant --quick --refinements 0"
    ),
}


@dataclass(frozen=True)
class Example:
    document: Path
    line: int
    kind: str  # "shell" or "python"
    text: str

    @property
    def name(self) -> str:
        where = f"{self.document.relative_to(ROOT)}:{self.line}"
        return f"{where} {self.text.splitlines()[0][:60]}" if self.kind == "shell" else f"{where} python"


def examples(document: Path) -> list[Example]:
    """The examples of one Markdown document, in order."""
    found = []
    lines = document.read_text().splitlines()
    i = 0
    while i < len(lines):
        opening = re.match(r"^```(\w*)\s*$", lines[i])
        if not opening:
            i += 1
            continue
        language, start = opening.group(1), i + 1
        end = next(j for j in range(start, len(lines)) if lines[j].startswith("```"))
        body = lines[start:end]
        if language == "python":
            found.append(Example(document, start + 1, "python", "\n".join(body) + "\n"))
        elif language in SHELLS or language == "text":
            pending = ""
            for offset, line in enumerate(body):
                if language == "text":
                    if not line.startswith("$ "):
                        continue
                    line = line[2:]
                if not line.strip() or line.lstrip().startswith("#"):
                    continue
                pending += line.rstrip()
                if pending.endswith("\\"):
                    pending = pending[:-1] + " "
                    continue
                found.append(Example(document, start + offset + 1, "shell", pending.strip()))
                pending = ""
        i = end + 1
    return found


ALL = [example for document in DOCUMENTS for example in examples(document)]


def links(command: str) -> list[str]:
    """The links of an ``&&`` chain, each without the trailing comment, its words normalised."""
    words = shlex.split(command, comments=True)
    chain, link = [], []
    for word in words:
        if word == "&&":
            chain.append(shlex.join(link))
            link = []
        else:
            link.append(word)
    return [*chain, shlex.join(link)] if link else chain


def normal(text: str) -> str:
    return shlex.join(shlex.split(text))


NORMAL_RULES = {normal(text): rule for text, rule in RULES.items()}


def plan(example: Example) -> list[tuple[str, Rule | None]]:
    """The links of a shell example, each with its rule (None: run as written)."""
    return [(link, NORMAL_RULES.get(normal(link))) for link in links(example.text)]


def test_the_documents_have_examples_and_every_rule_matches_one():
    assert len(ALL) > 20, [e.name for e in ALL]
    used = {normal(link) for e in ALL if e.kind == "shell" for link, _ in plan(e)}
    unused = [text for text in RULES if normal(text) not in used]
    assert unused == [], f"rules for commands no document has: {unused}"


def test_synopses_are_not_mistaken_for_commands():
    """A placeholder in a command (DIR, SPEC.toml, [--option]) means a synopsis in a shell block."""
    for example in (e for e in ALL if e.kind == "shell"):
        for link, _ in plan(example):
            assert not re.search(r"\[--|\bSPEC\.toml\b|\bLOG\.csv\b|\bDIR\b|\.\.\.", link), example.name


# --- running them ----------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def copies(tmp_path_factory) -> dict[Path, dict]:
    """One copy of the project per document, and how far its examples have run."""
    state = {}
    ignore = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", "build", "results",
                                    ".pytest_cache", ".ruff_cache")  # fmt: skip
    for document in DOCUMENTS:
        folder = tmp_path_factory.mktemp(document.stem)
        shutil.copytree(ROOT, folder / "project", ignore=ignore)
        state[document] = {"folder": folder / "project", "next": 0}
    return state


def environment() -> dict[str, str]:
    """The child's environment: this interpreter's scripts first on PATH (robotrack, python), the
    session's build folder (inherited), a non-interactive matplotlib."""
    env = dict(os.environ)
    scripts = str(Path(sys.executable).parent)
    env["PATH"] = scripts + os.pathsep + env.get("PATH", "")
    env["MPLBACKEND"] = "Agg"
    env.pop("PYTEST_CURRENT_TEST", None)
    # Ecos's library needs the tbb wheel's libtbb.so.12 (docs/third-party.md)
    lib = str(Path(sys.executable).parent.parent / "lib")
    env["LD_LIBRARY_PATH"] = lib + os.pathsep + env.get("LD_LIBRARY_PATH", "")
    return env


PYTHON_RUNNER = (
    "import os, sys\n"
    "path = sys.argv[1]\n"
    "exec(compile(open(path).read(), sys.argv[2], 'exec'), {'__name__': '__main__'})\n"
    "sys.stdout.flush(); sys.stderr.flush()\n"
    "os._exit(0)  # the FMUs' binary may crash at exit, after every result is out (SPEC section 6)\n"
)


def execute(example: Example, folder: Path, slow: bool) -> list[tuple[str, str, str]]:
    """Run one example in ``folder``; return (how, link, why) for each link (how: ran, quick,
    slow, skipped). Fails the test if a link that runs fails."""
    outcomes = []
    if example.kind == "python":
        script = folder / f".example_{example.line}.py"
        script.write_text(example.text)
        done = subprocess.run(
            [sys.executable, "-c", PYTHON_RUNNER, str(script), example.name],
            cwd=folder, env=environment(), capture_output=True, text=True, timeout=TIMEOUT,
        )  # fmt: skip
        assert done.returncode == 0, f"{example.name}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        assert done.stdout.strip(), f"{example.name}: the example prints what it computed"
        return [("ran", "python block", "")]
    for link, rule in plan(example):
        if rule is not None and rule.how == "skip":
            outcomes.append(("skipped", link, rule.why))
            continue
        if rule is not None and rule.how == "slow" and not slow:
            outcomes.append(("slow", link, rule.why))
            continue
        command = rule.with_ if rule is not None and rule.how == "quick" else link
        done = subprocess.run(["bash", "-c", command], cwd=folder, env=environment(), capture_output=True,
                              text=True, timeout=TIMEOUT)  # fmt: skip
        assert done.returncode == 0, (
            f"{example.name}: {command}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        )
        outcomes.append(("quick" if command != link else "ran", command, rule.why if rule else ""))
    return outcomes


def slow_selected(config) -> bool:
    """True if the run asked for the slow tier (-m with "slow" and not "not slow")."""
    expression = config.getoption("markexpr") or ""
    return "slow" in expression and "not slow" not in expression


def _parameters():
    for index, example in enumerate(ALL):
        slow = example.kind == "shell" and any(r is not None and r.how == "slow" for _, r in plan(example))
        yield pytest.param(index, id=example.name, marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize("index", list(_parameters()))
def test_documented_example_runs(index, copies, doc_commands, request, build_dir):
    example = ALL[index]
    state = copies[example.document]
    position = [e for e in ALL if e.document == example.document].index(example)
    slow = slow_selected(request.config)
    while state["next"] < position:  # the earlier examples of the document, if they did not run yet
        earlier = [e for e in ALL if e.document == example.document][state["next"]]
        execute(earlier, state["folder"], slow)
        state["next"] += 1
    outcomes = execute(example, state["folder"], slow)
    state["next"] = max(state["next"], position + 1)
    for how, link, why in outcomes:
        doc_commands.setdefault(how, []).append((example.name, link, why))
    skipped = [(how, link, why) for how, link, why in outcomes if how in ("skipped", "slow")]
    if skipped and len(skipped) == len(outcomes):
        how, link, why = skipped[0]
        pytest.skip(f"{link}: {'slow, runs with -m slow' if how == 'slow' else 'not run'} ({why})")


def ran(example: Example, copies: dict, slow: bool) -> Path:
    """The copy of the project in which ``example`` and its document's earlier examples have run."""
    state = copies[example.document]
    same = [e for e in ALL if e.document == example.document]
    while state["next"] <= same.index(example):
        execute(same[state["next"]], state["folder"], slow)
        state["next"] += 1
    return state["folder"]


def test_the_documented_fmpy_command_steps_at_its_output_interval(copies, request, build_dir):
    """docs/third-party.md: fmpy 0.3.32 steps a co-simulation FMU at its output interval, and
    ``--step-size`` (its Model Exchange solver's) leaves the step at 2 ms. The documented command's
    rows are its steps; the servo, run alike, says when its step exceeds its sample time."""
    import numpy as np

    document = ROOT / "docs" / "third-party.md"
    (example,) = [e for e in ALL if e.document == document and e.text.startswith("fmpy simulate")]
    folder = ran(example, copies, slow_selected(request.config))
    words = shlex.split(example.text)
    interval = float(words[words.index("--output-interval") + 1])
    assert interval == 1e-3, "the servo's sample time, for the sampled-data loop"

    def times(path: Path) -> np.ndarray:
        return np.loadtxt(path, delimiter=",", skiprows=1, usecols=0, ndmin=1)  # the time column

    time = times(folder / words[words.index("--output-file") + 1])
    # the document's "2001 rows, 1 ms apart": the FMU's 2 s DefaultExperiment
    np.testing.assert_allclose(
        time, np.arange(2001) * interval, rtol=0, atol=1e-12, err_msg="the rows' times"
    )
    servo = str(Path(words[2]).with_name("ServoChain.fmu"))  # built beside the documented FMU
    # the FMU's own word on its step, and what --step-size does instead: the run stays at 2 ms
    said = "communication step 0.002 s > sample_time 0.001 s"
    for options, spacing, warned in (
        (["--output-interval", str(interval)], interval, False),
        (["--step-size", str(interval)], 2e-3, True),
    ):
        output = folder / "servo_step.csv"
        command = ["fmpy", "simulate", servo, *options, "--debug-logging", "--output-file"]
        done = subprocess.run([*command, str(output)], cwd=folder, env=environment(), capture_output=True,
                              text=True, timeout=TIMEOUT)  # fmt: skip
        assert done.returncode == 0, done.stderr[-3000:]
        np.testing.assert_allclose(np.diff(times(output)), spacing, rtol=1e-9, err_msg=" ".join(options))
        assert (said in done.stdout + done.stderr) == warned, (options, done.stdout[-2000:])
