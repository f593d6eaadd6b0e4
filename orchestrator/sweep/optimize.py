"""The search for the optimal command shaper: what ``robotrack optimize`` runs (paper: "an
interesting research topic is to find a systematic way for optimal or sub-optimal design").

:func:`optimize` runs candidate shapers (:mod:`orchestrator.sweep.shaping`: the smoother, ZV,
ZVD, around the closed loop's dominant mode) on a set of plant variants through the sweep
machinery (:mod:`orchestrator.sweep.runner`), refines around the best ones, and returns a
:class:`~orchestrator.sweep.shaping.Study`; :func:`optimize_cycle` does it on a cycle of moves
(:mod:`orchestrator.sweep.cycles`). The command itself: :mod:`orchestrator.studies.command`.
"""

from __future__ import annotations

import contextlib
import itertools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import astuple, replace
from pathlib import Path

from ..errors import SweepError
from ..measure.metrics import DEFAULT_WINDOW
from ..system.cycles import cycle_of
from ..system.identified import COVERAGE, read_identification
from . import DEFAULT_POINT_TIMEOUT, shaping
from .cycles import CycleStudy, choose_cycle, runs_a_cycle, summarize_cycles
from .design import Factor, SweepSpec, base_case, make_points
from .runner import (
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
    native: bool = False,
):
    """Search the shaper and its parameters; return a :class:`orchestrator.sweep.shaping.Study`
    (``native``: every co-simulation on the built-in models' native C twins, the same rows).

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
    if runs_a_cycle(system):  # optimised on the cycle's throughput (orchestrator.sweep.cycles)
        if objective != "vibration" or bound != shaping.DEFAULT_MAX_INCREASE / 100.0:
            raise SweepError(
                "a cycle is optimised on its throughput: the bound on one move's motion time increase does "
                "not apply (optimize_cycle takes a bound on the residual vibration)"
            )
        return optimize_cycle(table, scenario, None, uncertainty, quick, refinements, workers, scheduler,
                              timeout, build_dir, client, parameters, progress, native=native)  # fmt: skip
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
        for point in make_points(spec, values, build_dir, timeout, native=native):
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
        searched.update(candidates)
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

    def flat(among=None):
        chosen = evaluated if among is None else {c: e for c, e in evaluated.items() if c in among}
        return [(c, v, r) for c, entries in chosen.items() for v, r in entries]

    searched: set = set()  # the candidates this run's search asked for: they alone seed its refinements,
    # so that a second run with the same options computes nothing and answers the same (an earlier
    # run's candidates, reused, take part in the answer but do not move the search)
    reused = reuse()
    with contextlib.ExitStack() as stack:
        if client is None and (workers or scheduler):
            client = stack.enter_context(dask_client(workers, scheduler))
        run(shaping.candidate_grid(mode, quick), client)
        for round_ in range(1, refinements + 1):
            seeds = []
            for suffix in suffixes:
                summaries = shaping.summarize(flat(searched), suffix)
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


# --- the optimal shaper on a cycle -------------------------------------------------------------------


def optimize_cycle(
    table: str | Path,
    scenario: Path,
    bound: float | None = None,
    uncertainty: float | shaping.Uncertainty | None = None,
    quick: bool = False,
    refinements: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    timeout: float = DEFAULT_POINT_TIMEOUT,
    build_dir: Path | None = None,
    client=None,
    parameters: Mapping | None = None,
    progress: Callable[[Mapping], None] | None = None,
    window: float = DEFAULT_WINDOW,
    native: bool = False,
) -> CycleStudy:
    """``robotrack optimize`` on the cycle of ``scenario``: see :mod:`orchestrator.sweep.cycles`.

    The candidates and plant variants are :mod:`.shaping`'s (the grid around the closed loop's
    mode, ``quick`` a coarser one, then ``refinements`` rounds around each shaper's best); every
    co-simulation goes to ``table`` (resumable); ``bound`` [m] on the worst-case residual vibration,
    measured over ``window`` [s] from each command's completion.
    """

    refinements = (1 if quick else 2) if refinements is None else refinements
    started = time.perf_counter()
    spec = SweepSpec(
        OPTIMIZE_FACTORS,
        scenario=scenario,
        experiment={"stop_time": "auto"},
        parameters=dict(parameters or {}),
        window=window,
    )
    system, _ = base_case(spec)
    if not runs_a_cycle(system):
        raise SweepError(f"{scenario}: the scenario runs no cycle of moves (a [cycle] table)")
    uncertainty = plant_uncertainty(uncertainty, scenario, system)
    mode = shaping.closed_loop_mode(system)
    variants = shaping.plant_variants(uncertainty)
    columns = table_columns([f.name for f in OPTIMIZE_FACTORS], (), cycle=True)
    units = factor_units(spec, build_dir)
    evaluated: dict = {}
    computed = [0]
    workers = default_workers() if workers is None else workers
    where = scheduler or (f"{workers} local worker process(es)" if workers else "this process, without Dask")

    def run(candidates, client):
        new = list(dict.fromkeys(c for c in candidates if c not in evaluated))
        if not new:
            return
        pairs = [(c, v) for c in new for v in variants]
        values = [
            {**c.values(), "inertia": v.inertia, "damping": v.damping, "friction": v.friction}
            for c, v in pairs
        ]
        # a point the table holds keeps its index there, the others are numbered on from its largest
        known = {str(r["point_id"]): r["index"] for r in _readable_table(table, columns)}
        designed = make_points(spec, values, build_dir, timeout, native=native)
        computed[0] += len({p.point_id for p in designed} - set(known))
        following = itertools.count(1 + max((i for i in known.values() if isinstance(i, int)), default=-1))
        points = []
        for point in designed:
            if point.point_id not in known:
                known[point.point_id] = next(following)
            index = known[point.point_id]
            points.append(replace(point, index=index, task={**point.task, "index": index}))
        rows = run_points(points, table, columns, workers, scheduler, keep_other=True, client=client,
                          label=f"optimize the cycle, {len(new)} candidates", progress=progress,
                          factor_units=units)  # fmt: skip
        for (candidate, variant), point in zip(pairs, points, strict=True):
            evaluated.setdefault(candidate, []).append((variant, rows[point.point_id]))

    def flat():
        return [(c, v, r) for c, entries in evaluated.items() for v, r in entries]

    with contextlib.ExitStack() as stack:
        if client is None and (workers or scheduler):
            client = stack.enter_context(dask_client(workers, scheduler))
        run(shaping.candidate_grid(mode, quick), client)
        for round_ in range(1, refinements + 1):
            summaries = summarize_cycles(flat())
            seeds = [choose_cycle(summaries, bound, shaper) for shaper in ("smoother", "zv", "zvd")]
            run(
                [
                    n
                    for s in seeds
                    if s is not None
                    for n in shaping.refine_around(s.candidate, mode, round_, quick)
                ],
                client,
            )
    rows = flat()
    failures = [f"{c.label()}, {v.label()}: {r['error']}" for c, v, r in rows if r.get("status") != "ok"]
    cycle = cycle_of({"move_count": 0, **system.component("trajectory").parameters})
    return CycleStudy(
        mode,
        variants,
        uncertainty,
        bound,
        summarize_cycles(rows),
        cycle.label(),
        len(cycle.moves),
        runs=len(rows),
        computed=computed[0],
        failed=len(failures),
        elapsed=time.perf_counter() - started,
        where=where,
        failures=failures,
    )
