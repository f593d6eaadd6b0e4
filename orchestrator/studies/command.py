"""``robotrack sweep`` and ``robotrack optimize``: the commands of the studies, on the core's sweep.

The work is :mod:`orchestrator.sweep`'s (the design, the runner on Dask, the table, the shaper
optimizer), which the paper's report runs too; here are the commands' checks of their arguments
and what they print.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from pathlib import Path

from .. import checks
from ..errors import UsageError
from ..measure.figures import MM
from ..sweep import default_workers, shaping
from ..sweep.cycles import runs_a_cycle
from ..sweep.design import load_sweep
from ..sweep.optimize import optimize, optimize_cycle
from ..sweep.runner import run_sweep
from ..sweep.table import RELATIVE, factor_units
from ..system.scenario import load_scenario

# --- the sweep command ---------------------------------------------------------------------------------


def check_execution(args) -> str:
    """The message for bad --workers or --timeout values, or '' (raised as a UsageError)."""
    if args.workers is not None and args.workers < 0:
        return f"--workers {args.workers} must be 0 (no Dask) or more"
    if not (args.timeout > 0 and math.isfinite(args.timeout)):
        return f"--timeout {args.timeout!r} must be a positive number of seconds"
    return ""


def describe_value(value, unit: str | None) -> str:
    """A factor's value as the summary prints it: 6 significant digits and its unit."""
    if isinstance(value, float):
        text = f"{value:.6g}"
    else:
        text = str(value)
    if unit == RELATIVE:
        return f"{text} x its base value"
    return text if unit is None else f"{text} {unit}"


def command_sweep(args) -> int:
    problem = check_execution(args)
    if problem:
        raise UsageError(problem)
    spec = load_sweep(args.spec)
    out = Path(args.out) if args.out else Path("results") / f"{Path(args.spec).stem}.csv"
    checks.output_file(out, "--out")
    existed = out.exists()
    started = time.perf_counter()
    computed: list[Mapping] = []
    try:
        rows = run_sweep(
            spec,
            out,
            args.workers,
            args.scheduler,
            args.retry_failed,
            timeout=args.timeout,
            progress=computed.append,
            native=args.native,
        )
    except KeyboardInterrupt as error:  # orchestrator.errors.Interrupted, from Ctrl-C
        error.time = None  # one point's simulated time: not where the sweep stopped
        error.kept = (
            f"{out} keeps the {len(computed)} point(s) finished now (and those it had); run the same "
            "command again to resume"
        )
        raise
    elapsed = time.perf_counter() - started
    failed = [r for r in rows if r["status"] == "error"]
    workers = default_workers() if args.workers is None else args.workers
    where = args.scheduler or (f"{workers} local worker process(es)" if workers else "this process, no Dask")
    if computed:
        work = f"{len(computed)} computed in {elapsed:.1f} s on {where}"
        if len(computed) < len(rows):
            work += f", {len(rows) - len(computed)} read from the table"
    else:
        again = "--retry-failed computes its failed points again; " if failed else ""
        work = (
            f"nothing to compute: every point read from the table ({elapsed:.1f} s); {again}to compute every "
            f"point again, delete {out} or give another --out"
        )
    print(
        f"{len(rows)} points ({spec.design} design over {', '.join(f.name for f in spec.factors)}), "
        f"{len(rows) - len(failed)} ok, {len(failed)} failed; {work}"
    )
    for row in failed[:10]:
        print(f"  point {row['index']} failed: {row['error']}")
    if len(failed) > 10:
        print(f"  ... and {len(failed) - 10} more (see the table's error column)")
    cycles = [r for r in rows if r["status"] == "ok" and r.get("cycle_time") is not None]
    if cycles:
        best = min(cycles, key=lambda r: (r["cycle_time"], r["residual_vibration"] or 0.0))
        values = ", ".join(f"{f.name} = {best[f.name]!r}" for f in spec.factors)
        print(
            f"shortest cycle: {best['cycle_time']:.3f} s ({best['moves_per_hour']:.1f} moves/h) at {values} "
            f"(largest residual vibration of its moves {best['residual_vibration'] * MM:.4f} mm)"
        )
    ok = [r for r in rows if r["status"] == "ok" and r.get("residual_vibration") is not None and not cycles]
    if ok:
        units = factor_units(spec)
        best = min(ok, key=lambda r: (r["residual_vibration"], r["motion_time"]))
        values = ", ".join(f"{f.name} = {describe_value(best[f.name], units[f.name])}" for f in spec.factors)
        print(
            f"least residual vibration: {best['residual_vibration'] * MM:.4f} mm at {values} "
            f"(commanded motion time {best['motion_time']:.3f} s)"
        )
    print(f"table: {out} ({'resumed' if existed else 'new'}; each column's unit in its header)")
    return 1 if failed and len(failed) == len(rows) else 0


# --- the optimize command --------------------------------------------------------------------------


def command_optimize(args) -> int:
    problem = check_execution(args)
    if problem:
        raise UsageError(problem)
    if args.refinements is not None and args.refinements < 0:
        raise UsageError(f"--refinements {args.refinements} must be 0 or more")
    if args.max_increase is not None and args.max_vibration is not None:
        raise UsageError("give --max-increase or --max-vibration, not both")
    checks.number(args.max_increase, "--max-increase", minimum=0.0, unit="%")
    checks.number(args.max_vibration, "--max-vibration", positive=True, unit="mm")
    objective = "time" if args.max_vibration is not None else "vibration"
    bound = (
        args.max_vibration / MM
        if objective == "time"
        else ((args.max_increase if args.max_increase is not None else shaping.DEFAULT_MAX_INCREASE) / 100.0)
    )
    if not all(n > 0 and math.isfinite(n) for n in args.tolerance_counts):
        raise UsageError(f"--tolerance-counts {args.tolerance_counts} must be positive")
    if args.uncertainty is not None and not 0 <= args.uncertainty < 1:
        raise UsageError(f"--uncertainty {args.uncertainty!r} must be in [0, 1)")
    out = Path(args.out)
    for suffix in (".csv", ".png"):
        checks.output_file(out.with_suffix(suffix), "--out")
    existed = {suffix: out.with_suffix(suffix).exists() for suffix in (".csv", ".png")}
    scenario = Path(args.scenario).resolve() if args.scenario else None
    try:
        if scenario is not None and runs_a_cycle(load_scenario(scenario)[0]):
            if args.max_increase is not None:
                raise UsageError(
                    f"--max-increase {args.max_increase:g}: {scenario.name} runs a cycle, which is "
                    "optimised on its throughput; bound the worst-case residual vibration with "
                    "--max-vibration MM instead"
                )
            study = optimize_cycle(
                out.with_suffix(".csv"),
                scenario,
                bound=None if args.max_vibration is None else args.max_vibration / MM,
                uncertainty=args.uncertainty,
                quick=args.quick,
                refinements=args.refinements,
                workers=args.workers,
                scheduler=args.scheduler,
                timeout=args.timeout,
                native=args.native,
            )
        else:
            study = optimize(
                scenario=scenario,
                table=out.with_suffix(".csv"),
                objective=objective,
                bound=bound,
                uncertainty=args.uncertainty,
                tolerances=tuple(args.tolerance_counts),
                quick=args.quick,
                refinements=args.refinements,
                workers=args.workers,
                scheduler=args.scheduler,
                timeout=args.timeout,
                rank_by=args.rank_by,
                native=args.native,
            )
    except KeyboardInterrupt as error:  # orchestrator.errors.Interrupted, from Ctrl-C
        error.time = None  # one co-simulation's time: not where the optimisation stopped
        error.kept = (
            f"{out.with_suffix('.csv')} keeps every co-simulation finished; run the same command again to "
            "resume"
        )
        raise
    for line in study.report():
        print(line)
    print(f"figure: {study.plot(out.with_suffix('.png'))} ({'replaced' if existed['.png'] else 'new'})")
    print(
        f"table:  {out.with_suffix('.csv')} ({'resumed' if existed['.csv'] else 'new'}; "
        "each column's unit in its header)"
    )
    return 0
