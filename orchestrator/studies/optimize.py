"""The search for the optimal command shaper: ``robotrack optimize`` (paper: "an interesting
research topic is to find a systematic way for optimal or sub-optimal design").

:func:`optimize` runs candidate shapers (:mod:`orchestrator.studies.shaping`: the smoother, ZV,
ZVD, around the closed loop's dominant mode) on a set of plant variants through the sweep
machinery (:mod:`orchestrator.studies.runner`), refines around the best ones, and returns a
:class:`~orchestrator.studies.shaping.Study`.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import astuple, replace
from pathlib import Path

from .. import checks
from ..errors import SweepError, UsageError
from ..measure.figures import MM
from ..system.identified import COVERAGE, read_identification
from ..system.scenario import load_scenario
from . import DEFAULT_POINT_TIMEOUT, shaping
from .cycles import optimize_cycle, runs_a_cycle
from .design import Factor, SweepSpec, base_case, make_points
from .runner import (
    check_execution,
    dask_client,
    default_workers,
    factor_units,
    read_header,
    read_table,
    run_points,
    table_columns,
)

# --- the optimiser -----------------------------------------------------------------------------------

#: the optimiser's table columns: the candidate's trajectory parameters and the plant variant's
#: multipliers (relative factors on a1, a2 and both friction torques)
OPTIMIZE_FACTORS = (
    Factor("shaper", ("trajectory.shaper",), values=("none", "smoother", "zv", "zvd")),
    Factor("smoother_time_constant", ("trajectory.smoother_time_constant",), values=(0.0,)),
    Factor("shaper_frequency", ("trajectory.shaper_frequency",), values=(0.0,)),
    Factor("shaper_damping", ("trajectory.shaper_damping",), values=(0.0,)),
    Factor("inertia", ("plant.inertia",), values=(1.0,), relative=True),
    Factor("damping", ("plant.damping",), values=(1.0,), relative=True),
    Factor("friction", ("plant.coulomb_friction", "plant.static_friction"), values=(1.0,), relative=True),
)


def optimize(
    table: str | Path,
    scenario: Path | None = None,
    objective: str = "vibration",
    bound: float | None = None,
    uncertainty: float | None = None,
    tolerances: Sequence[float] | None = None,
    quick: bool = False,
    refinements: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    timeout: float = DEFAULT_POINT_TIMEOUT,
    build_dir: Path | None = None,
    client=None,
    rank_by: str = "encoder",
    parameters: Mapping | None = None,
    progress: Callable[[Mapping], None] | None = None,
):
    """Search the shaper and its parameters; return a :class:`orchestrator.studies.shaping.Study`.

    The closed loop's dominant mode (python-control) centres a grid of candidates (no shaping,
    the smoother over tau, ZV and ZVD over frequency and damping ratio); each candidate runs on
    every plant variant (the nominal plant and the corners of +-``uncertainty`` on a1, a2 and
    friction), with ``stop_time = "auto"``. Then ``refinements`` rounds evaluate the
    neighbours, at half the spacing, of each shaper's best candidate within the bound at each
    tolerance. ``objective`` "vibration": least worst-case residual vibration with the motion
    time increase at most ``bound`` (a fraction; default the paper's 3.45 %); "time": least
    increase with the worst-case vibration at most ``bound`` [m]. The vibration ranks as the
    encoder measures it (SPEC section 5), ties broken by the plant's continuous position, or
    (``rank_by = "plant"``) the other way round. Every co-simulation goes to ``table``
    (resumable: a second run computes nothing it has). A candidate that the table already holds
    on every plant variant of this study (an earlier run's, with another bound or ranking) is
    evaluated from it, so the answer is the best of everything computed for this study, not only
    of what this run's search visits.

    The base system is ``scenario`` (a TOML file; default the default system) with
    ``parameters`` (``{"instance.parameter": value}``) set on every point; ``progress`` is called
    with each row as a co-simulation finishes.
    """

    if objective not in ("vibration", "time"):
        raise ValueError(f"objective = {objective!r}; allowed: 'vibration', 'time'")
    if rank_by not in shaping.RANK_BY:
        raise ValueError(f"rank_by = {rank_by!r}; allowed: {', '.join(shaping.RANK_BY)}")
    if bound is None:
        if objective == "time":
            raise ValueError("objective 'time' needs a bound on the residual vibration [m]")
        bound = shaping.DEFAULT_MAX_INCREASE / 100.0
    tolerances = tuple(shaping.DEFAULT_EXTRA_TOLERANCES if tolerances is None else tolerances)
    refinements = (1 if quick else 2) if refinements is None else refinements
    started = time.perf_counter()
    spec = SweepSpec(
        OPTIMIZE_FACTORS,
        scenario=scenario,
        experiment={"stop_time": "auto"},
        parameters=dict(parameters or {}),
        extra_tolerances=tolerances,
    )
    system, _ = base_case(spec)
    uncertainty = plant_uncertainty(uncertainty, scenario, system)
    if runs_a_cycle(system):  # optimised on the cycle's throughput (orchestrator.studies.cycles)
        if objective != "vibration" or bound != shaping.DEFAULT_MAX_INCREASE / 100.0:
            raise SweepError(
                "a cycle is optimised on its throughput: the bound on one move's motion time increase does "
                "not apply (optimize_cycle takes a bound on the residual vibration)"
            )
        return optimize_cycle(table, scenario, None, uncertainty, quick, refinements, workers, scheduler,
                              timeout, build_dir, client, parameters, progress)  # fmt: skip
    try:  # the base system's loop has a mode to shape for, and is stable
        mode = shaping.closed_loop_mode(system)
        continuous = shaping.closed_loop_mode(system, sampled=False)
    except (ValueError, ArithmeticError) as error:
        raise SweepError(f"the base system's closed loop: {error}") from None
    if mode.damping <= 0:
        raise SweepError(
            f"the base system's closed loop is unstable (damping ratio {mode.damping:.3g} at "
            f"{mode.frequency:.4g} rad/s): no shaper makes it settle; change the servo's gains"
        )
    variants = shaping.plant_variants(uncertainty)
    columns = table_columns([f.name for f in OPTIMIZE_FACTORS], tolerances)
    units = factor_units(spec, build_dir)
    suffixes = {"": "by the trajectory's done output (its completion_tolerance, by default 1 encoder count)"}
    suffixes |= {f"_tol{n:g}": f"within {n:g} encoder counts (from the recorded command)" for n in tolerances}
    evaluated: dict = {}  # Candidate -> [(variant, row)]
    computed = [0]  # co-simulations run now (the others were found in the table)
    workers = default_workers() if workers is None else workers
    where = scheduler or (f"{workers} local worker process(es)" if workers else "this process, without Dask")

    def points_of(candidates):
        """The (candidate, variant) pairs and their points: a point the table holds keeps its
        index there, the others are numbered on from the table's largest."""
        pairs = [(c, v) for c in candidates for v in variants]
        values = [
            {**c.values(), "inertia": v.inertia, "damping": v.damping, "friction": v.friction}
            for c, v in pairs
        ]
        known = _readable_table(table, columns)
        indices = {str(r["point_id"]): r["index"] for r in known if isinstance(r.get("index"), int)}
        following = itertools.count(1 + max(indices.values(), default=-1))
        points = []
        for point in make_points(spec, values, build_dir, timeout):
            if point.point_id not in indices:
                indices[point.point_id] = next(following)
            index = indices[point.point_id]
            points.append(replace(point, index=index, task={**point.task, "index": index}))
        return pairs, points, known

    def reuse():
        """Every candidate that the table holds on every plant variant of this study (an earlier
        run's, with other options): evaluated, so that the answer is the best of all of them."""
        known = {str(r["point_id"]): r for r in _readable_table(table, columns)}
        found = {_candidate(r) for r in known.values()} - {None}
        if not found:
            return 0
        pairs, points, _ = points_of(sorted(found, key=astuple))
        complete = set(found)
        for (candidate, _), point in zip(pairs, points, strict=True):
            if point.point_id not in known:
                complete.discard(candidate)
        for (candidate, variant), point in zip(pairs, points, strict=True):
            if candidate in complete:
                evaluated.setdefault(candidate, []).append((variant, known[point.point_id]))
        return len(complete)

    def run(candidates, client):
        new = list(dict.fromkeys(c for c in candidates if c not in evaluated))
        if not new:
            return
        pairs, points, known = points_of(new)
        known = {str(r["point_id"]) for r in known}
        computed[0] += len({p.point_id for p in points} - known)
        rows = run_points(
            points,
            table,
            columns,
            workers,
            scheduler,
            keep_other=True,
            client=client,
            label=f"optimize, {len(new)} candidates",
            progress=progress,
            factor_units=units,
        )
        for (candidate, variant), point in zip(pairs, points, strict=True):
            evaluated.setdefault(candidate, []).append((variant, rows[point.point_id]))

    def flat():
        return [(c, v, r) for c, entries in evaluated.items() for v, r in entries]

    reused = reuse()
    with contextlib.ExitStack() as stack:
        if client is None and (workers or scheduler):
            client = stack.enter_context(dask_client(workers, scheduler))
        run(shaping.candidate_grid(mode, quick), client)
        for round_ in range(1, refinements + 1):
            seeds = []
            for suffix in suffixes:
                summaries = shaping.summarize(flat(), suffix)
                for shaper in ("smoother", "zv", "zvd"):
                    best = shaping.choose(summaries, objective, bound, shaper, rank_by)
                    if best is not None:
                        seeds.append(best.candidate)
            run(
                [
                    n
                    for seed in dict.fromkeys(seeds)
                    for n in shaping.refine_around(seed, mode, round_, quick)
                ],
                client,
            )
    rows = flat()
    failures = [f"{c.label()}, {v.label()}: {r['error']}" for c, v, r in rows if r.get("status") != "ok"]
    return shaping.Study(
        mode,
        continuous,
        variants,
        uncertainty,
        objective,
        bound,
        suffixes,
        {suffix: shaping.summarize(rows, suffix) for suffix in suffixes},
        runs=len(rows),
        computed=computed[0],
        failed=len(failures),
        elapsed=time.perf_counter() - started,
        where=where,
        failures=failures,
        rank_by=rank_by,
        reused=reused,
    )


def plant_uncertainty(
    uncertainty: float | shaping.Uncertainty | None, scenario: Path | None, system
) -> shaping.Uncertainty:
    """The box of plant variants: ``uncertainty`` if given; else, for a scenario with an
    ``[identification]`` table (``robotrack identify --scenario-out``), :data:`COVERAGE` standard
    errors of its a1, a2 and friction relative to the base ``system``'s plant; else the default
    +-20 %."""
    if uncertainty is not None:
        return shaping.as_uncertainty(uncertainty)
    identification = None if scenario is None else read_identification(scenario)
    if identification is None:
        return shaping.Uncertainty.uniform(shaping.DEFAULT_UNCERTAINTY)
    plant = system.component("plant").parameters
    widths = identification.relative_uncertainty(plant, COVERAGE)
    if any(w >= 1.0 for w in widths.values()):
        wide = ", ".join(f"{name} +-{100 * w:.3g} %" for name, w in widths.items() if w >= 1.0)
        raise SweepError(
            f"{Path(scenario).name}: {COVERAGE:g} standard errors of the identification reach zero or below "
            f"({wide}): the plant is not identified well enough to optimise over; log more (or longer, "
            "faster) moves, or give --uncertainty FRACTION"
        )
    return shaping.Uncertainty(
        widths["inertia"],
        widths["damping"],
        widths["coulomb_friction"],
        f"{COVERAGE:g} standard errors of the identification in {Path(scenario).name}",
    )


def _readable_table(table: str | Path, columns: Sequence[str]) -> list[dict]:
    """The rows of ``table`` if it exists with these columns, else none (run_points refuses a
    table with other columns)."""
    table = Path(table)
    if not table.exists() or read_header(table) != list(columns):
        return []
    return read_table(table)


def _candidate(row: Mapping):
    """The optimizer's candidate of a table row, or None if the row names none."""
    from .shaping import Candidate

    names = ("smoother_time_constant", "shaper_frequency", "shaper_damping")
    if row.get("shaper") not in ("none", "smoother", "zv", "zvd"):
        return None
    if not all(isinstance(row.get(n), (int, float)) and not isinstance(row.get(n), bool) for n in names):
        return None
    return Candidate(row["shaper"], *(float(row[n]) for n in names))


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
