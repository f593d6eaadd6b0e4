"""Every shell command and Python example of README.md and docs/*.md runs, as a user runs it, and
prints what the document shows; every figure in docs/ is what its documented command draws.

What counts as an example, in the Markdown:

- each line of a ``sh`` block (a command; a trailing ``# comment`` is the shell's, ``&&`` chains
  run link by link);
- each ``$ ``-prefixed line of a ``text`` block (a command of a *transcript*; a line ending in
  ``\\`` goes on on the next one); the lines after it, up to the next ``$ `` line, are its
  documented output;
- each ``python`` block, as a script.

A ``text`` block without ``$`` lines is a synopsis (``robotrack identify LOG.csv [--plot FIG.png]
...``), a file's text or a drawing, never run. Each document's examples run in order, in one copy
of the project (the commands' relative paths are the project's; what they write stays in the
copy), in a child process (the FMUs' binary may crash at a Python process's exit, SPEC section 6),
with the session's build folder. A command needed by a later one (``record`` before ``identify``)
runs first when the later one is selected alone.

**Documented output.** What a transcript's command prints (its stdout and stderr, as a terminal
shows them) is compared with the lines under it (:func:`compare`), every number and file name
exactly. Two marks stand for what differs from run to run or from machine to machine, and only
for that (:data:`PLACEHOLDERS`):

- a line ``...`` stands for any number of lines the document leaves out (an excerpt);
- ``<time>`` for a wall time (a number: ``in <time> s``), ``<path>`` for a path of the machine
  (the build folder), ``<date>`` for a date and time (``2026-12-18T18:11:48Z``), ``<cpus>`` for a
  count that is the machine's number of processors (``on <cpus> local worker process(es)``).

**Figures.** Every PNG in docs/ is drawn by a documented command (:data:`FIGURES`: the document,
the command, the file it writes in the copy); the test compares the two pixel for pixel (the
versions of matplotlib and of its fonts are pinned), the tuning page's screenshot by the page's
text and the image's size (a browser's anti-aliasing is not pinned). A figure that is not what its
command draws now fails, and says how to draw it again: ``ROBOTRACK_UPDATE_FIGURES=1 python -m
pytest tests/test_docs.py -k figure`` (with ``-m slow`` for a slow command's) writes each
command's figure into docs/ instead.

How a documented command runs here, by its text (:data:`RULES`): as written; with its quick
options (a long command with a documented quick form: its output is compared when it runs as
written, with ``-m slow``, if its rule says so, else not, and the summary says why); only with
``-m slow`` (a long command without one, as written: ``python -m pytest -m slow
tests/test_docs.py``); or not at all, with the reason (a command that needs what a test cannot
have, and the environment set-up the tests run in). The session's summary prints how many commands
ran, how many output blocks and figures were compared, and what was not and why
(``conftest.pytest_terminal_summary``). A rule that matches no documented command fails: the table
follows the documents.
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
    "slow" (as written, only with -m slow) or "skip"; ``why`` says why. ``written``: a quick
    command that runs as written with -m slow (its output then compared). ``slow_tier``: a quick
    command whose quick form still takes tens of seconds, run with -m slow only (the default
    tier stays under ten minutes on 2 cores)."""

    how: str
    why: str
    with_: str = ""
    written: bool = False
    slow_tier: bool = False
    needs_browser: bool = False  # runs only where Chromium and Playwright are (else: not run, and why)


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
        "quick",
        "about 10 min with 20 seeds; 30 s with 2",
        "python benchmarks/identification_monte_carlo.py --seeds 2",
        slow_tier=True,
    ),
    "robotrack optimize": Rule(
        "quick", "about 4 min", "robotrack optimize --quick --refinements 0", written=True
    ),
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
        slow_tier=True,
    ),
    "robotrack run scenarios/wafer_cycle_end_effector.toml": Rule(
        "slow", "about 20 s on 2 cores: two 20-move cycles on the compliant plant, each case"
    ),
    "robotrack optimize --scenario results/mytrack.toml --out results/mytrack_optimize": Rule(
        "quick",
        "about 2 min on 2 cores; its grid only",
        "robotrack optimize --scenario results/mytrack.toml --out results/mytrack_optimize --quick "
        "--refinements 0",
        written=True,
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
    "python docs/tune_figure.py": Rule(
        "slow", "about 11 s: the tuning page's server and a browser", needs_browser=True
    ),
}


@dataclass(frozen=True)
class Example:
    document: Path
    line: int
    kind: str  # "shell" or "python"
    text: str
    output: tuple[str, ...] = ()  # a transcript's documented output, its lines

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
        elif language in SHELLS:
            pending = ""
            for offset, line in enumerate(body):
                if not line.strip() or line.lstrip().startswith("#"):
                    continue
                pending += line.rstrip()
                if pending.endswith("\\"):
                    pending = pending[:-1] + " "
                    continue
                found.append(Example(document, start + offset + 1, "shell", pending.strip()))
                pending = ""
        elif language == "text" and any(line.startswith("$ ") for line in body):
            found += transcript(document, start, body)
        i = end + 1
    return found


def transcript(document: Path, start: int, body: list[str]) -> list[Example]:
    """The commands of a transcript (a ``text`` block with ``$ `` lines), each with its output."""
    assert body[0].startswith("$ "), f"{document.name}:{start + 1}: a transcript starts with its command"
    found, j = [], 0
    while j < len(body):
        line, command = j, body[j][2:].rstrip()
        while command.endswith("\\"):  # the command goes on on the next line
            j += 1
            command = command[:-1] + " " + body[j].strip()
        j += 1
        output = []
        while j < len(body) and not body[j].startswith("$ "):
            output.append(body[j].rstrip())
            j += 1
        while output and not output[-1]:
            output.pop()
        found.append(Example(document, start + line + 1, "shell", command.strip(), tuple(output)))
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


def bare(text: str) -> str:
    """A command's words without its trailing comment, normalised (how FIGURES names a command)."""
    return shlex.join(shlex.split(text, comments=True))


NORMAL_RULES = {normal(text): rule for text, rule in RULES.items()}


def plan(example: Example) -> list[tuple[str, Rule | None]]:
    """The links of a shell example, each with its rule (None: run as written)."""
    return [(link, NORMAL_RULES.get(normal(link))) for link in links(example.text)]


# --- documented output --------------------------------------------------------------------------------

ELISION = "..."
#: the marks of a documented output line for what differs from run to run or machine to machine
PLACEHOLDERS = {
    "<time>": r"\d+(?:\.\d+)?",  # a wall time, a number
    "<path>": r"\S+",  # a path of this machine
    "<date>": r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ",  # a date and time, UTC
    "<cpus>": r"\d+",  # the machine's number of processors (a default number of workers)
}
_MARK = re.compile("(" + "|".join(re.escape(mark) for mark in PLACEHOLDERS) + ")")


def line_pattern(line: str) -> re.Pattern:
    """A documented output line as a pattern: its text exactly, each placeholder its own pattern."""
    parts = _MARK.split(line)
    return re.compile(
        "".join(PLACEHOLDERS[part] if part in PLACEHOLDERS else re.escape(part) for part in parts)
    )


def compare(documented: tuple[str, ...], printed: str) -> str | None:
    """None if ``printed`` is what the document shows (:data:`PLACEHOLDERS`, ``...`` lines), else
    what differs: the first documented line with no match, and a diff of the two."""
    lines = [line.rstrip() for line in printed.splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    patterns = [None if line == ELISION else line_pattern(line) for line in documented]
    failed = {}  # (i, j) -> False: documented[i:] cannot match lines[j:]
    furthest = [0]

    def matches(i: int, j: int) -> bool:
        if (i, j) in failed:
            return False
        furthest[0] = max(furthest[0], i)
        if i == len(patterns):
            ok = j == len(lines)
        elif patterns[i] is None:  # an elision: as few lines as will do
            ok = any(matches(i + 1, k) for k in range(j, len(lines) + 1))
        else:
            ok = j < len(lines) and patterns[i].fullmatch(lines[j]) is not None and matches(i + 1, j + 1)
        if not ok:
            failed[(i, j)] = False
        return ok

    if matches(0, 0):
        return None
    import difflib

    where = furthest[0]
    first = (
        documented[where] if where < len(documented) else "(the end of the block: the command printed more)"
    )
    diff = "\n".join(difflib.unified_diff(list(documented), lines, "documented", "printed", lineterm="", n=1))
    return f"documented line {where + 1} has no match: {first!r}\n{diff[:6000]}"


def test_the_comparison_of_documented_output():
    """compare() on made outputs: exact text, the placeholders, excerpts, and what it refuses."""
    printed = "FMUs: up to date in /home/a/.cache/x\nrun 1\nrun 2\nrun 3\ntook 2.46 s on 2 workers\n"
    assert compare(("FMUs: up to date in <path>", "...", "took <time> s on <cpus> workers"), printed) is None
    assert compare(("FMUs: up to date in <path>", "run 1", "...", "run 3", "..."), printed) is None
    assert compare(("FMUs: up to date in <path>", "...", "took <time> s on 3 workers"), printed) is not None
    assert "documented line 2 has no match: 'run 2'" in compare(
        ("FMUs: up to date in <path>", "run 2"), printed
    )
    assert "the command printed more" in compare(("FMUs: up to date in <path>", "run 1"), printed)
    assert compare(("took <time> s",), "took 2.x s") is not None, "a time is a number"
    assert compare(("a <other> b",), "a <other> b") is None, "any other <word> is text"
    assert compare(("a <other> b",), "a x b") is not None
    assert compare(("0.0015494812895115529",), "0.0015366326033653924") is not None, "issue 33's stale row"


def test_the_documents_have_examples_and_every_rule_matches_one():
    assert len(ALL) > 20, [e.name for e in ALL]
    used = {normal(link) for e in ALL if e.kind == "shell" for link, _ in plan(e)}
    unused = [text for text in RULES if normal(text) not in used]
    assert unused == [], f"rules for commands no document has: {unused}"
    assert sum(1 for e in ALL if e.output) >= 15, "the documents show what their commands print"


def test_synopses_are_not_mistaken_for_commands():
    """A placeholder in a command (DIR, SPEC.toml, [--option]) means a synopsis in a shell block."""
    for example in (e for e in ALL if e.kind == "shell"):
        for link, _ in plan(example):
            assert not re.search(r"\[--|\bSPEC\.toml\b|\bLOG\.csv\b|\bDIR\b|\.\.\.", link), example.name


def test_walk_throughs_write_into_results_never_into_docs():
    """Issue 33, item 3: a user who follows a document must not overwrite the project's figures."""
    for example in (e for e in ALL if e.kind == "shell"):
        for link, _ in plan(example):
            words = shlex.split(link)
            written = [w for w in words[1:] if re.match(r"(\./)?docs/.*\.(png|csv|toml|md)$", w)]
            assert written == [] or words[:2] == ["python", written[0]], f"{example.name}: writes {written}"


# --- running them ----------------------------------------------------------------------------------------


@pytest.fixture(scope="session")
def copies(tmp_path_factory) -> dict[Path, dict]:
    """One copy of the project per document, and how far its examples have run."""
    state = {}
    ignore = shutil.ignore_patterns(".git", ".venv", "__pycache__", "*.egg-info", "build", "results",
                                    ".pytest_cache", ".ruff_cache", ".buildcache")  # fmt: skip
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
    env["PYTHONUNBUFFERED"] = "1"  # stdout and stderr in the order a terminal shows them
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


@dataclass
class Outcome:
    """What running one example did: each link (how: ran, quick, slow, skipped; the command; why)
    and what its output block's comparison said (None: not compared, with ``why_not``)."""

    links: list[tuple[str, str, str]]
    compared: str | None = None  # "" if the output is as documented, else what differs
    why_not: str = ""


def as_written(rule: Rule | None, slow: bool) -> bool:
    """True if a link with ``rule`` runs as written in this session."""
    return rule is None or (rule.how == "slow" and slow) or (rule.how == "quick" and rule.written and slow)


def execute(example: Example, folder: Path, slow: bool) -> Outcome:
    """Run one example in ``folder``. Fails the test if a link that runs fails; compares a
    transcript's output when every link of it ran as written."""
    if example.kind == "python":
        script = folder / f".example_{example.line}.py"
        script.write_text(example.text)
        done = subprocess.run(
            [sys.executable, "-c", PYTHON_RUNNER, str(script), example.name],
            cwd=folder, env=environment(), capture_output=True, text=True, timeout=TIMEOUT,
        )  # fmt: skip
        assert done.returncode == 0, f"{example.name}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        assert done.stdout.strip(), f"{example.name}: the example prints what it computed"
        return Outcome([("ran", "python block", "")])
    outcome, printed = Outcome([]), []
    for link, rule in plan(example):
        if rule is not None and rule.how == "skip":
            outcome.links.append(("skipped", link, rule.why))
            continue
        if rule is not None and rule.needs_browser and not browser_here():
            outcome.links.append(("skipped", link, "no Chromium or no Playwright on this machine"))
            continue
        if rule is not None and (rule.how == "slow" or rule.slow_tier) and not slow:
            outcome.links.append(("slow", link, rule.why))
            continue
        written = as_written(rule, slow)
        command = link if written else rule.with_
        # stdout and stderr as one stream, in the order a terminal shows them
        done = subprocess.run(["bash", "-c", command], cwd=folder, env=environment(), stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True, timeout=TIMEOUT)  # fmt: skip
        assert done.returncode == 0, f"{example.name}: {command}\n{done.stdout[-6000:]}"
        outcome.links.append(("ran" if written else "quick", command, rule.why if rule else ""))
        printed.append(done.stdout)
    for name, figure in FIGURES.items():  # kept as this command drew it (a later one may draw over it)
        if ROOT / figure.document == example.document and bare(figure.command) == bare(example.text):
            drawn = folder / figure.path
            if drawn.is_file() and all(how == "ran" for how, _, _ in outcome.links):
                (folder / ".figures").mkdir(exist_ok=True)
                shutil.copyfile(drawn, folder / ".figures" / Path(name).name)
    if example.output:
        if all(how == "ran" for how, _, _ in outcome.links):
            outcome.compared = compare(example.output, "".join(printed)) or ""
        else:
            how, command, why = next(link for link in outcome.links if link[0] != "ran")
            outcome.why_not = {
                "quick": f"ran with its quick options ({why})",
                "slow": f"slow, runs with -m slow ({why})",
                "skipped": f"not run ({why})",
            }[how]
    return outcome


def browser_here() -> bool:
    """True if Chromium and Playwright are on this machine (the tuning page's figure needs both)."""
    import importlib.util

    from browser import CHROMIUM

    return CHROMIUM is not None and importlib.util.find_spec("playwright") is not None


def slow_selected(config) -> bool:
    """True if the run asked for the slow tier (-m with "slow" and not "not slow")."""
    expression = config.getoption("markexpr") or ""
    return "slow" in expression and "not slow" not in expression


def _parameters():
    for index, example in enumerate(ALL):
        rules = [r for _, r in plan(example)] if example.kind == "shell" else []
        slow = any(r is not None and (r.how == "slow" or r.slow_tier) for r in rules)
        yield pytest.param(index, id=example.name, marks=[pytest.mark.slow] if slow else [])
        if any(r is not None and r.how == "quick" and r.written for r in rules):  # and as written
            yield pytest.param(index, id=f"{example.name} [as written]", marks=[pytest.mark.slow])


def _record(doc_commands: dict, example: Example, outcome: Outcome) -> None:
    for how, link, why in outcome.links:
        doc_commands.setdefault(how, []).append((example.name, link, why))
    if outcome.compared is not None:
        doc_commands.setdefault("compared", []).append((example.name, str(len(example.output)), ""))
    elif example.output:
        doc_commands.setdefault("not compared", []).append((example.name, example.text, outcome.why_not))


@pytest.mark.parametrize("index", list(_parameters()))
def test_documented_example_runs(index, copies, doc_commands, request, build_dir):
    example = ALL[index]
    slow = slow_selected(request.config)
    same = [e for e in ALL if e.document == example.document]
    position, state = same.index(example), copies[example.document]
    while state["next"] < position:  # the earlier examples of the document, if they did not run yet
        earlier = same[state["next"]]
        state["next"] += 1
        _check(earlier, execute(earlier, state["folder"], slow))
    state["next"] = max(state["next"], position + 1)
    outcome = execute(example, state["folder"], slow)
    _record(doc_commands, example, outcome)
    _check(example, outcome)
    skipped = [(how, link, why) for how, link, why in outcome.links if how in ("skipped", "slow")]
    if skipped and len(skipped) == len(outcome.links):
        how, link, why = skipped[0]
        pytest.skip(f"{link}: {'slow, runs with -m slow' if how == 'slow' else 'not run'} ({why})")


def _check(example: Example, outcome: Outcome) -> None:
    if outcome.compared:  # "" when it is as documented
        pytest.fail(
            f"{example.name}: the output the document shows is not what `{example.text}` prints:\n"
            f"{outcome.compared}",
            pytrace=False,
        )


def ran(example: Example, copies: dict, slow: bool) -> Path:
    """The copy of the project in which ``example`` and its document's earlier examples have run."""
    state = copies[example.document]
    same = [e for e in ALL if e.document == example.document]
    while state["next"] <= same.index(example):
        earlier = same[state["next"]]
        state["next"] += 1
        _check(earlier, execute(earlier, state["folder"], slow))
    return state["folder"]


# --- figures ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Figure:
    """A figure of docs/: the document and the command (its text there) that draw it, the file that
    command writes in the project's copy; ``slow``: only with -m slow (the command is)."""

    document: str
    command: str
    path: str
    slow: bool = False
    page: bool = False  # a screenshot of the tuning page: compared by its text and size


TRUE_TRACK = (
    "robotrack run results/mytrack.toml --set plant.inertia=0.003 --set plant.damping=9e-4 --set "
    "plant.coulomb_friction=0.06 --set plant.static_friction=0.06 --set trajectory.shaper=zv --set "
    "trajectory.shaper_frequency=125.0 --set trajectory.shaper_damping=0.145 --output-file "
    "results/true_track.csv"
)
#: every figure of docs/, by the command that draws it
FIGURES = {
    "docs/comparison.png": Figure("docs/run.md", "robotrack run", "results/comparison.png"),
    "docs/compliant.png": Figure(
        "docs/run.md", "robotrack run scenarios/compliant_original.toml", "results/compliant_original.png"
    ),
    "docs/identification.png": Figure(
        "docs/identification.md",
        "robotrack identify results/log.csv --validate results/twelve_inch.csv results/random.csv --plot "
        "results/identification.png",
        "results/identification.png",
    ),
    "docs/step_size.png": Figure(
        "docs/third-party.md",
        "python docs/step_size_figure.py results/step_size.png",
        "results/step_size.png",
    ),
    "docs/tune.png": Figure(
        "docs/tune.md", "python docs/tune_figure.py", "results/tune.png", slow=True, page=True
    ),
    "docs/wafer_cycle.png": Figure(
        "docs/cycles.md", "python docs/cycle_figure.py", "results/wafer_cycle_shapers.png"
    ),
    "docs/your_track_fit.png": Figure(
        "docs/your-track.md",
        "robotrack identify results/mytrack_log.csv --scenario-out results/mytrack.toml --plot "
        "results/mytrack_fit.png",
        "results/mytrack_fit.png",
    ),
    "docs/your_track_optimize.png": Figure(
        "docs/your-track.md",
        "robotrack optimize --scenario results/mytrack.toml --out results/mytrack_optimize",
        "results/mytrack_optimize.png",
        slow=True,
    ),
    "docs/your_track_residual.png": Figure(
        "docs/your-track.md",
        "robotrack reproduce --scenario results/mytrack.toml --out results/mytrack_report",
        "results/mytrack_report/figures/residual_vibration.png",
        slow=True,
    ),
    "docs/your_track_true.png": Figure("docs/your-track.md", TRUE_TRACK, "results/true_track.png"),
}


def _figure_parameters():
    for name, figure in FIGURES.items():
        yield pytest.param(name, id=name, marks=[pytest.mark.slow] if figure.slow else [])


def test_every_figure_in_docs_has_the_command_that_draws_it():
    pngs = sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.png"))
    assert pngs == sorted(FIGURES), "a figure in docs/ without its command in FIGURES, or one gone"
    shown = set()
    for document in DOCUMENTS:
        for target in re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", document.read_text()):
            shown.add((document.parent / target).resolve().relative_to(ROOT).as_posix())
    assert shown == set(FIGURES), "every figure is shown in a document, and every figure shown exists"
    for name, figure in FIGURES.items():
        commands = [bare(e.text) for e in ALL if e.document == ROOT / figure.document and e.kind == "shell"]
        assert bare(figure.command) in commands, (
            f"{name}: {figure.command!r} is not a command of {figure.document}"
        )


def _pixels(path: Path):
    import numpy as np
    from PIL import Image

    with Image.open(path) as image:
        return np.asarray(image.convert("RGBA")), dict(image.info)


@pytest.mark.parametrize("name", list(_figure_parameters()))
def test_documented_figure_is_what_its_command_draws(name, copies, doc_commands, request, build_dir):
    figure = FIGURES[name]
    if figure.page:
        from browser import require_browser

        require_browser()
    (example,) = [
        e
        for e in ALL
        if e.document == ROOT / figure.document and e.kind == "shell" and bare(e.text) == bare(figure.command)
    ]
    slow = slow_selected(request.config)
    rules = [rule for _, rule in plan(example)]
    assert all(as_written(rule, slow) for rule in rules), (
        f"{name}: {figure.command!r} does not run as written"
    )
    drawn = ran(example, copies, slow) / ".figures" / Path(name).name
    assert drawn.is_file(), f"{figure.command!r} did not write {figure.path}"
    committed = ROOT / name
    if os.environ.get("ROBOTRACK_UPDATE_FIGURES") == "1":
        shutil.copyfile(drawn, committed)
    new, new_info = _pixels(drawn)
    old, old_info = _pixels(committed)
    again = (f"draw it again: ROBOTRACK_UPDATE_FIGURES=1 python -m pytest tests/test_docs.py -k '{name}'"
             + (" -m slow" if figure.slow else ""))  # fmt: skip
    if figure.page:
        assert new.shape == old.shape, (
            f"{name}: the page's screenshot is {new.shape}, docs/ has {old.shape}; {again}"
        )
        assert new_info.get("robotrack:page") == old_info.get("robotrack:page"), (
            f"{name}: the page shows other text than the figure in docs/; {again}"
        )
    else:
        assert new.shape == old.shape, (
            f"{name}: {figure.command!r} draws {new.shape}, docs/ has {old.shape}; {again}"
        )
        differ = int((new != old).any(axis=-1).sum())
        assert differ == 0, (
            f"{name}: {differ} of {new.shape[0] * new.shape[1]} pixels differ from what {figure.command!r} "
            f"draws; {again}"
        )
    doc_commands.setdefault("figures", []).append((name, figure.command, ""))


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
