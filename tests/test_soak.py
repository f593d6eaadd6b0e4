"""Soak: 1,000 one-shot ``simulate()`` calls of a short run in one process.

No crash, every result bitwise identical to the first, and the resident set's growth per run
measured and printed (``python -m pytest -s -m slow tests/test_soak.py``). The goal of < 10 kB
per run belongs to the performance work; a one-shot ``simulate()`` instantiates the pythonfmu
FMUs anew each time, and every instance leaves memory behind (SPEC section 6, PythonFMU issue
229): the figure is reported, and bounded here only so that a new leak of another order fails.
It takes one to two minutes, so it runs only when the slow tier is asked for (``-m slow``), as the
slow documented commands do (tests/test_docs.py). The runs are in a child process that leaves
with ``os._exit`` (the FMUs' binary may crash at a Python process's exit, SPEC section 6).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

RUNS = 1000
CHILD = f"""
import hashlib, json, os, sys, time
from orchestrator import Experiment, default_system, simulate

def rss_kb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1])

system, experiment = default_system(), Experiment(stop_time=0.1)
digests, rss, started = set(), {{}}, time.perf_counter()
for run in range(1, {RUNS} + 1):
    rows = simulate(system, experiment).rows
    digests.add(hashlib.sha256(rows.tobytes()).hexdigest())
    if run in (10, {RUNS}):
        rss[run] = rss_kb()
elapsed = time.perf_counter() - started
print(json.dumps({{"runs": {RUNS}, "rows": len(rows), "distinct": len(digests), "rss_kb": rss,
                  "seconds": elapsed}}))
sys.stdout.flush()
os._exit(0)
"""


@pytest.mark.slow
def test_a_thousand_simulate_calls_in_one_process(build_dir, request):
    expression = request.config.getoption("markexpr") or ""
    if "slow" not in expression or "not slow" in expression:
        pytest.skip("one to two minutes: runs with -m slow")
    done = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr[-3000:]
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["runs"] == RUNS and figures["rows"] == 101
    assert figures["distinct"] == 1, "every run gives the same bits"
    first, last = figures["rss_kb"]["10"], figures["rss_kb"][str(RUNS)]
    per_run = (last - first) / (RUNS - 10)
    print(
        f"\nsoak: {RUNS} simulate() calls of 0.1 s in {figures['seconds']:.1f} s "
        f"({1e3 * figures['seconds'] / RUNS:.1f} ms each), bitwise identical; resident set "
        f"{first / 1024:.1f} MB after 10 runs, {last / 1024:.1f} MB after {RUNS}: {per_run:.1f} kB per run"
    )
    assert per_run < 200, f"{per_run:.1f} kB per run: a leak beyond pythonfmu's known ~80 kB per instance set"
