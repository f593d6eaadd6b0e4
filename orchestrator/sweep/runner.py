"""Running a sweep on Dask: one point, the table, the execution, a whole sweep (:func:`run_sweep`).

``robotrack sweep SPEC.toml`` runs a design of experiments (a full grid, random points or a
Latin hypercube) over any parameters of the system, one co-simulation per point, and writes
one table row per point: the point's factor values, its status, and the metrics of SPEC
section 5. ``robotrack optimize`` uses the same machinery to choose the shaper of the
trajectory generator (first-order smoother, ZV, ZVD) and its parameters, robustly over an
uncertain plant (:mod:`orchestrator.sweep.shaping` holds the design side: candidates, trade-off,
figure).

Execution. By default the points run on a Dask ``LocalCluster`` of worker *processes*, one
thread each: every pythonfmu FMU in a process shares that process's interpreter, so the
parallelism is across processes. ``--scheduler ADDRESS`` uses a running distributed scheduler
instead (its workers need robotrack installed, and the build folder and any scenario file at
the same paths, e.g. on a shared file system). ``--workers 0`` runs the points one after the
other in this process, without Dask. The FMUs are built (or found current) once, before any
point is submitted, into one build folder that every worker uses; a worker that finds them
missing builds them under a file lock. Each worker (and the serial run) keeps the FMUs loaded
from one point to the next (:func:`orchestrator.engine.simulators.run_kept`: the same rows).

The table (CSV, stdlib ``csv``; its file, columns and units: :mod:`orchestrator.sweep.table`)
is appended to, one flushed line per finished point, in the order the points
finish; when every point is done it is rewritten sorted by the point index. A point is known by
its ``point_id``, a digest of everything that determines its result, and nothing else (not its
index: two points with the same content are one point, computed once): the parameter values,
the base scenario's text, the experiment, the metric settings and the
build identity of every FMU (:func:`orchestrator.builder.build.module_name`: the slave's source, the
build module, the pythonfmu version). Run again after an interruption, a sweep reads
the table, keeps the finished points (a half-written last line is dropped) and computes only the
others; a table written by another sweep, or by other FMU sources, is refused rather than
mixed. A point that fails (a refused parameter, an FMI error, a crashed worker, its time limit)
is recorded with ``status = error`` and its message, and the sweep goes on; ``--retry-failed``
computes the failed points again. The points go to the workers in batches of about half a
second of work (one task per batch: one round trip to the scheduler per batch, not per point), one
batch at a time per worker; a batch whose worker crashes is split and its points run again one per
task, so a point that crashes its worker process takes no other point with it: the nanny restarts
the worker, the point is tried once more and then recorded as failed (``KilledWorker``). A point's
wall-time limit (``--timeout``) is checked every 1000 steps; if no batch at all finishes for
the largest limit times the points of the largest batch in flight, plus 120 s, the sweep stops
with an error (the table is kept: resume it).

Metrics of each point (SPEC section 5; SI: s, m in the rows, mm and % in the file), at the trajectory's own
``completion_tolerance`` (its ``done`` output) and, with the suffix ``_tolN``, at a completion
tolerance of N encoder counts found from the recorded command (the closed loop does not depend
on the tolerance, so one co-simulation gives them all):

- ``motion_time``: commanded motion time, from ``move_start`` to completion;
- ``unshaped_motion_time``: the same for the raw sampled S-curve of that point (``shaper =
  "none"``, computed in-process from the slave class); ``motion_time_increase`` =
  ``motion_time / unshaped_motion_time - 1`` (a fraction, 0.0345 = +3.45 %);
- ``residual_vibration``: peak-to-peak of the measured position (encoder counts x travel per
  count) over the window from completion; ``residual_vibration_plant``: the same of the plant's
  continuous ``position`` (not quantised); ``residual_vibration_end_effector``: of the plant's
  ``end_effector_position`` where it has one (CompliantTrackPlant), else empty;
- ``settling_time`` (band +-0.1 mm after completion), ``final_error``, ``completion_time``.

A base scenario that runs a cycle of moves (a ``[cycle]`` table) is measured on the whole cycle
instead: :mod:`orchestrator.sweep.cycles` (cycle time, moves per hour, the moves' largest
residual vibration...).

The specification and the design: :mod:`orchestrator.sweep.design`.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import logging
import math
import os
import socket
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from fmus import MODELS
from fmus.servo_chain import TRAVEL_PER_COUNT
from fmus.slave_support import check_parameter
from fmus.trajectory_generator import TrajectoryGenerator, scurve_durations, shaper_impulses

from ..builder.catalogue import builder
from ..engine.interrupt import ignore_sigint_here, ignoring_sigint
from ..engine.simulators import close_kept, run_kept
from ..errors import SweepError
from ..measure.metrics import (
    command_completion_time,
    completion_time,
    measured_position,
    residual_vibration,
    result_command_completion,
    result_metrics,
    settling_time,
)
from ..system.description import Experiment, System, default_system
from ..system.scenario import load_scenario
from . import DEFAULT_POINT_TIMEOUT, default_workers
from .cycles import CYCLE_METRICS, evaluate_cycle, runs_a_cycle  # noqa: F401 (CYCLE_METRICS: the table's)
from .design import Point, SweepSpec, base_case, make_points
from .table import (  # noqa: F401 (the table's API, also as runner's)
    _PER_TOLERANCE,
    METRICS,
    RELATIVE,
    _cell,
    _format,
    _parse,
    _read_cells,
    _value,
    _write_cells,
    column_unit,
    factor_units,
    metric_columns,
    read_header,
    read_table,
    table_columns,
    table_header,
    write_table,
)

AUTO_STOP_MARGIN = 0.05  # s after the residual-vibration window, for stop_time = "auto"
_TIME_TOLERANCE = 1e-9  # fraction of a sample time within which two instants are equal
_HORIZON = 120.0  # s from the start: a command that has not completed by then is an error under "auto"


class PointTimeout(RuntimeError):
    """A point exceeded its wall-time limit."""


# --- one point (runs in a worker) ----------------------------------------------------------------

_worker_builds: set[tuple[str, ...]] = set()


def _ensure_worker_build(build_dir: str, names: list[str], native: bool = False) -> None:
    """Build the named FMUs (``native``: their native C twins) into ``build_dir`` if missing or
    stale, once per process, under a lock (workers on one machine may share the folder)."""
    if (build_dir, native, *names) in _worker_builds:
        return
    folder = Path(build_dir)
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / ".robotrack-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            builder(2, native)(folder, names)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    _worker_builds.add((build_dir, native, *names))


def trajectory_parameters(system: System, instance: str = "trajectory") -> dict | None:
    """The parameters that ``system`` sets on its trajectory instance, or None if that instance
    is not the built-in TrajectoryGenerator (whose slave class can then replay the command)."""
    component = next((c for c in system.components if c.name == instance), None)
    if component is None or component.fmu != "TrajectoryGenerator":
        return None
    return dict(component.parameters)


def _command_settles(slave: TrajectoryGenerator) -> float:
    """An instant [s] after which the command of ``slave`` moves only towards its target.

    The raw S-curve has ended and every tap of a ZV/ZVD train has passed it: the command is on
    the target from then on, or (the smoother) its deviation decays by ``e^(-T/tau)`` a sample.
    """
    durations = scurve_durations(slave.distance, slave.max_velocity, slave.max_acceleration, slave.max_jerk)
    delay = 0.0
    if slave.shaper in ("zv", "zvd"):
        delay = shaper_impulses(slave.shaper, slave.shaper_frequency, slave.shaper_damping)[1][-1]
    return slave.move_start + sum(durations) + delay + 2.0 * slave.sample_time


_COMMANDS: dict = {}  # command_completions' answers in this process, by _command_key
_COMMANDS_KEPT = 256


def _command_key(parameters: Mapping) -> tuple:
    """What determines the command of a TrajectoryGenerator with ``parameters``: the parameters
    less those its shaper does not read (the ZV/ZVD design unless the shaper is one of those, and
    a valid smoother time constant under ``"none"``: the slave checks it there, but it acts only
    under ``"smoother"``). In a sweep of a shaper's parameters, every point has one unshaped
    command: it is replayed once per worker, not once per point."""
    values = dict(parameters)
    shaper = values.get("shaper", "smoother")
    if shaper not in ("zv", "zvd"):
        values.pop("shaper_frequency", None)
        values.pop("shaper_damping", None)
    tau = values.get("smoother_time_constant")
    valid = tau is not None and not check_parameter("smoother_time_constant", tau, 0.0, inclusive=True)
    if shaper == "none" and valid:  # the slave's own check passes it
        values["smoother_time_constant"] = 0.0
    return tuple(sorted(values.items()))


def command_completions(
    parameters: Mapping,
    tolerances: Sequence[float | None],
    start_time: float = 0.0,
    horizon: float = _HORIZON,
) -> list[float | None]:
    """Commanded completion times (absolute, s) of the trajectory with ``parameters``.

    The slave class runs in-process, sample by sample, from ``start_time`` for at most
    ``horizon`` seconds. ``None`` in ``tolerances`` means the slave's own ``done`` (its
    ``completion_tolerance``); a number [m] is a tolerance on the position, with the rule of
    :func:`command_completion_time`. A completion is known once the command can no longer leave
    the band (past :func:`_command_settles`); None if that is not so within the horizon.
    The answers are kept in this process (by :func:`_command_key`): asked again, the same.
    """
    key = (_command_key(parameters), tuple(tolerances), float(start_time), float(horizon))
    if key not in _COMMANDS:
        if len(_COMMANDS) >= _COMMANDS_KEPT:
            _COMMANDS.clear()
        _COMMANDS[key] = _replay_completions(parameters, tolerances, start_time, horizon)
    return list(_COMMANDS[key])


def _replay_completions(parameters, tolerances, start_time, horizon) -> list[float | None]:
    slave = TrajectoryGenerator(instance_name="command")
    for name, value in parameters.items():
        setattr(slave, name, value)
    slave.setup_experiment(start_time, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    target = slave.start_position + slave.distance
    T = slave.sample_time
    settled = _command_settles(slave)
    times, positions, done = [], [], []
    k = 0
    while k * T <= horizon * (1 + _TIME_TOLERANCE):
        t = start_time + k * T
        times.append(t)
        positions.append(slave.position)
        done.append(slave.done)
        deviation = abs(slave.position - target)
        if t >= settled and all(slave.done if tol is None else deviation <= tol for tol in tolerances):
            break
        slave.do_step(t, T)
        k += 1
    else:
        return [None] * len(tolerances)
    return [
        completion_time(np.array(times), np.array(done))
        if tolerance is None
        else command_completion_time(times, positions, target, tolerance, slave.move_start, T)
        for tolerance in tolerances
    ]


#: recorded where the plant has them (its own residual vibrations)
POINT_OUTPUTS_IF_PRESENT = ("plant.position", "plant.end_effector_position")


def point_outputs(system: System) -> tuple[str, ...]:
    """What a point records, every step: what its metrics read. With the built-in FMUs only Reals,
    read in calls a step makes anyway (a Boolean and an Integer would take two calls more): the
    command, the completion found from it as the generator's ``done`` is (SPEC section 4), and the
    servo's ``measured_position`` (counts x travel, the same doubles); another FMU as the
    trajectory or the servo is read for its ``done`` or its ``encoder_counts``."""
    fmus = {component.name: component.fmu for component in system.components}
    outputs = ["trajectory.position"]
    if fmus.get("trajectory") != "TrajectoryGenerator":
        outputs.append("trajectory.done")
    outputs.append("servo.measured_position" if fmus.get("servo") == "ServoChain" else "servo.encoder_counts")
    return tuple(outputs)


def point_metrics(result, window: float, extra_tolerances: Sequence[float], unshaped: Sequence) -> dict:
    """The metrics of one point's result (see the module docstring); ``unshaped`` holds the raw
    S-curve's completion times, primary tolerance first, then each extra tolerance."""
    row = {}
    primary = result_metrics(result, trajectory="trajectory", servo="servo", window=window)
    move = result.parameters["trajectory"]
    travel = result.parameters["servo"]["travel_per_count"]
    measured = measured_position(result)
    target = move["start_position"] + move["distance"]
    row["final_error"] = primary.final_error
    cases = [("", primary.completion_time)]
    cases += [(f"_tol{n:g}", result_command_completion(result, n * travel)) for n in extra_tolerances]
    for (suffix, completion), raw in zip(cases, unshaped, strict=True):
        values = dict.fromkeys(_PER_TOLERANCE)
        values["completion_time"] = completion
        if raw is not None:
            values["unshaped_motion_time"] = raw - move["move_start"]
        if completion is not None:
            values["motion_time"] = completion - move["move_start"]
            values["residual_vibration"] = residual_vibration(result.time, measured, completion, window)
            for column, output in (
                ("residual_vibration_plant", "plant.position"),
                ("residual_vibration_end_effector", "plant.end_effector_position"),
            ):
                if output in result.columns:
                    values[column] = residual_vibration(result.time, result[output], completion, window)
            values["settling_time"] = settling_time(result.time, measured, target, completion)
            if values["unshaped_motion_time"]:
                values["motion_time_increase"] = values["motion_time"] / values["unshaped_motion_time"] - 1.0
        row.update({f"{name}{suffix}": value for name, value in values.items()})
    return row


def evaluate(task: Mapping) -> dict:
    """Run one point and return its table row; never raises for a failing point.

    This is what a Dask worker runs. ``task`` is :attr:`Point.task`.
    """
    started = time.perf_counter()
    row = {"index": task["index"], "point_id": task["point_id"], **task["values"]}
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    extra = list(task["extra_tolerances"])
    try:
        if task["scenario"] is None:
            system = default_system()
        else:
            system, _ = load_scenario(task["scenario"])
        system = system.with_parameters(task["overrides"])
        native = bool(task.get("native", False))
        builtin = sorted({c.fmu for c in system.components if c.fmu in MODELS})
        _ensure_worker_build(task["build_dir"], builtin, native)
        settings = dict(task["experiment"])
        if "order" in settings and settings["order"] is not None:
            settings["order"] = tuple(settings["order"])
        move = trajectory_parameters(system)
        if runs_a_cycle(system):  # the whole cycle's metrics (orchestrator.sweep.cycles)
            deadline = started + float(task["timeout"])

            def cycle_watchdog(done: int, total: int):
                if time.perf_counter() > deadline:
                    raise PointTimeout(f"the point exceeded its time limit of {task['timeout']:g} s")

            row.update(evaluate_cycle(system, settings, task, cycle_watchdog), status="ok", error="")
            row["wall_time"] = time.perf_counter() - started
            return row
        unshaped = [None] * (1 + len(extra))
        if move is not None:
            travel = float(system.component("servo").parameters.get("travel_per_count", TRAVEL_PER_COUNT))
            tolerances = [None] + [n * travel for n in extra]
            start = float(settings["start_time"])
            unshaped = command_completions({**move, "shaper": "none"}, tolerances, start)
            if settings["stop_time"] == "auto":
                shaped = command_completions(move, tolerances, start)
                if any(t is None for t in shaped):
                    raise SweepError(
                        f"stop_time = 'auto': the command does not complete within {_HORIZON:g} s"
                    )
                stop = max(shaped) + task["window"] + AUTO_STOP_MARGIN
                step = float(settings["step_size"])
                settings["stop_time"] = start + math.ceil((stop - start) / step - 1e-9) * step
        elif settings["stop_time"] == "auto":
            raise SweepError("stop_time = 'auto' needs the built-in TrajectoryGenerator as 'trajectory'")
        experiment = Experiment(**settings)
        row["stop_time"] = experiment.stop_time
        deadline = started + float(task["timeout"])

        def watchdog(done: int, total: int):
            if time.perf_counter() > deadline:
                raise PointTimeout(
                    f"the point exceeded its time limit of {task['timeout']:g} s at step {done} of {total}"
                )

        result = run_kept(
            system,
            experiment,
            build_dir=Path(task["build_dir"]),
            progress=watchdog,
            output=point_outputs(system),
            output_if_present=POINT_OUTPUTS_IF_PRESENT,
            native=native,
        )
        row.update(point_metrics(result, task["window"], extra, unshaped))
        row.update(status="ok", error="")
    except Exception as error:  # a failing point is recorded, never fatal
        row.update(status="error", error=_one_line(error))
    row["wall_time"] = time.perf_counter() - started
    return row


def _one_line(error: BaseException) -> str:
    text = f"{type(error).__name__}: {error}"
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


def failed_row(task: Mapping, error: BaseException | str) -> dict:
    """The row of a point whose task did not return (a crashed worker, a lost connection)."""
    message = error if isinstance(error, str) else _one_line(error)
    return {
        "index": task["index"],
        "point_id": task["point_id"],
        **task["values"],
        "status": "error",
        "error": message,
    }


# --- execution -----------------------------------------------------------------------------------------


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None = None, timeout: float = 60.0) -> Iterator:
    """A Dask client on a ``LocalCluster`` of ``workers`` processes (one thread each), or
    connected to the distributed scheduler at ``scheduler``. Closed, with its workers, on exit."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler, timeout=timeout) as client:
            client.wait_for_workers(1, timeout=timeout)
            yield client
        return
    # One task (a batch of points) per worker at a time; a task that has crashed two workers fails
    # with KilledWorker and _run_dask runs its points one per task: a point that crashes its worker
    # takes no neighbour with it, and one that has crashed two workers is recorded as failed.
    # The workers' statistical profiler (a stack sample every 10 ms, for the dashboard) is off.
    settings = {
        "distributed.scheduler.worker-saturation": 1.0,
        "distributed.scheduler.allowed-failures": 1,
        "distributed.worker.profile.enabled": False,
    }
    with dask.config.set(settings):
        with ignoring_sigint():  # the worker processes it starts: the cluster stops them on Ctrl-C
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # no dashboard; its HTTP server would still try port 8787 and warn if taken
                scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                # CRITICAL: a worker busy in an FMU call (it holds the GIL) can miss its heartbeat while
                # the cluster closes after Ctrl-C, and would log that with a traceback at ERROR; a
                # failing point reaches the table through its future either way
                silence_logs=logging.CRITICAL,
                timeout=timeout,
            )
        with cluster, Client(cluster, timeout=timeout) as client:
            # and every worker the cluster starts later (a nanny restarts a worker that died): the
            # processes started above inherited SIG_IGN, a restarted one would not
            client.register_plugin(_sigint_ignored_plugin(), name="robotrack-ignore-sigint")
            yield client


def _sigint_ignored_plugin():
    from distributed import WorkerPlugin

    class IgnoreSigint(WorkerPlugin):
        """A local worker ignores SIGINT, from its start on (also after a restart)."""

        def setup(self, worker) -> None:
            ignore_sigint_here()

    return IgnoreSigint()


def _run_serial(tasks: Iterable[Mapping]) -> Iterator[dict]:
    try:
        for task in tasks:
            yield evaluate(task)
    finally:
        close_kept()  # this process's simulators: the FMUs of the points just run


#: a batch of points per Dask task holds about this much work [s] (from the points' wall times so far)
BATCH_SECONDS = 0.5
MAX_BATCH = 64  # points per task at most


def evaluate_batch(tasks: Sequence[Mapping]) -> list[dict]:
    """Run the points of ``tasks`` one after the other in this worker; their rows, in order.

    What a Dask worker runs: a task of many short points costs one round trip to the scheduler
    instead of one per point (which cost about as much as a 2 s point itself).
    """
    return [evaluate(task) for task in tasks]


def _batch_size(wall_times: Sequence[float], remaining: int, threads: int) -> int:
    """Points for the next task: about :data:`BATCH_SECONDS` of work at the mean wall time of the
    points finished so far, no more than an even share of what is left (so that no worker is left
    alone with a long last batch), 1 until a point has finished."""
    if not wall_times:
        return 1
    recent = wall_times[-20:]  # (the first points of a worker also load its FMUs)
    mean = max(sum(recent) / len(recent), 1e-6)
    share = math.ceil(remaining / (2 * threads))
    return max(1, min(MAX_BATCH, share, round(BATCH_SECONDS / mean)))


def _run_dask(tasks: Sequence[Mapping], client, stall_timeout: float) -> Iterator[dict]:
    """Submit the tasks in batches, with two batches in flight per worker thread; yield rows as
    batches finish.

    A batch that does not return (its worker crashed, or the connection was lost) is split: its
    points are submitted again one per task, so that a point that crashes its worker takes no
    other point with it; a single point that does not return is recorded as failed.
    """
    from distributed import wait

    threads = max(1, sum(client.nthreads().values()))
    point_limit = max((float(t["timeout"]) for t in tasks), default=0.0)
    queue = list(tasks)
    queue.reverse()  # popped from the end: the design's order
    alone: list[Mapping] = []  # points of a failed batch, each to run in a task of its own
    pending: dict = {}
    wall_times: list[float] = []

    def submit() -> bool:
        if alone:
            batch = [alone.pop()]
        elif queue:
            size = _batch_size(wall_times, len(queue), threads)
            batch = [queue.pop() for _ in range(min(size, len(queue)))]
        else:
            return False
        key = f"robotrack-points-{batch[0]['point_id']}-{len(batch)}"
        pending[client.submit(evaluate_batch, batch, key=key, pure=False)] = batch
        return True

    while len(pending) < 2 * threads and submit():
        pass
    while pending:
        longest = max(len(batch) for batch in pending.values())
        limit = stall_timeout + (longest - 1) * point_limit  # a batch's points each have their limit
        try:
            finished, _ = wait(list(pending), timeout=limit, return_when="FIRST_COMPLETED")
        except TimeoutError:
            raise SweepError(
                f"no point finished within {limit:g} s; the cluster may be stuck. "
                "The table holds every finished point: run the sweep again to resume."
            ) from None
        for future in finished:
            batch = pending.pop(future)
            try:
                rows = future.result()
            except Exception as error:  # KilledWorker and the like: the worker, not the point
                if len(batch) > 1:
                    alone.extend(reversed(batch))
                    rows = []
                else:
                    rows = [failed_row(batch[0], error)]
            future.release()
            for row in rows:
                if row.get("wall_time") is not None:
                    wall_times.append(float(row["wall_time"]))
                yield row
            while len(pending) < 2 * threads and submit():  # (a split batch's points, then the queue)
                pass


def run_points(
    points: Sequence[Point],
    table: str | Path,
    columns: Sequence[str],
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    keep_other: bool = False,
    label: str = "sweep",
    client=None,
    stall_timeout: float | None = None,
    progress: Callable[[Mapping], None] | None = None,
    factor_units: Mapping[str, str | None] | None = None,
) -> dict[str, dict]:
    """Run the points that the table does not hold yet; return every point's row by point_id
    (values in SI: s, m, fractions).

    Parameters
    ----------
    points
        From :func:`make_points`.
    table
        The CSV table: created, or resumed (its finished points are not computed again).
    columns
        The table's columns (:func:`table_columns`); a table with other columns is refused.
    workers, scheduler
        A local cluster of ``workers`` processes (default: one per CPU), or the distributed
        scheduler at ``scheduler``; ``workers = 0`` runs the points in this process without
        Dask. ``client``: an existing Dask client to use instead.
    retry_failed
        Compute the points recorded as failed again.
    keep_other
        Keep rows of points that are not in ``points`` (the optimiser's later stages share one
        table); else such rows mean another sweep wrote the table, and it is refused.
    stall_timeout
        With Dask: give up if no point finishes for this long (default: the largest point
        time limit plus 120 s).
    progress
        Called with each row as it is written (a point just computed).
    factor_units
        The factors' units (:func:`factor_units`), for the header. The table's header carries
        each column's unit (``"residual_vibration [mm]"``; metrics in the units the terminal
        prints: mm, s, %), quoted as fmpy quotes its CSV header. A table whose columns are in
        other units (an earlier version's, all in SI without units) is read by its own header
        and rewritten in these.
    """
    from tqdm import tqdm

    table = Path(table)
    columns = list(columns)
    units = [column_unit(c, factor_units) for c in columns]
    wanted: dict[str, Point] = {}
    for point in points:  # a point listed twice (the same content) is one point: its first index
        wanted.setdefault(point.point_id, point)
    # each row twice: its cells as the table holds them (rewritten as they are: no value drifts
    # through a conversion and back), and its values in SI
    cells: dict[str, list[str]] = {}
    rows: dict[str, dict] = {}

    def keep(row_cells: list[str]) -> None:
        values = {c: _value(text, c, u) for c, text, u in zip(columns, row_cells, units, strict=True)}
        cells[str(values["point_id"])] = row_cells
        rows[str(values["point_id"])] = values

    if table.exists():
        names, file_units, file_rows = _read_cells(table)
        if names and names != columns:
            raise SweepError(
                f"{table} holds a table with other columns (another sweep, or other factors or "
                "metrics): give another --out or remove it"
            )
        for row_cells in file_rows:
            texts = dict(zip(names, row_cells, strict=False))
            # a column in another unit (a table of an earlier version, in SI without units): converted once
            keep([
                texts.get(c, "") if written == unit else _cell(_value(texts.get(c, ""), c, written), unit)
                for c, written, unit in zip(columns, file_units, units, strict=True)
            ])  # fmt: skip
        foreign = [key for key in rows if key not in wanted]
        if foreign and not keep_other:
            raise SweepError(
                f"{table} holds {len(foreign)} point(s) that are not points of this sweep (the "
                "specification, the base scenario or the FMU sources changed since it was written): "
                "give another --out or remove it"
            )
        if retry_failed:
            for key in [key for key, row in rows.items() if row.get("status") == "error"]:
                del rows[key], cells[key]
    header = table_header(columns, factor_units)

    def rewrite() -> None:
        order = sorted(rows, key=lambda k: (rows[k].get("index") is None, rows[k].get("index") or 0))
        _write_cells(table, header, [cells[key] for key in order])

    rewrite()  # drops a half-written line and any failed rows to retry, keeps the order
    todo = [p.task for p in wanted.values() if p.point_id not in rows]
    workers = default_workers() if workers is None else workers
    if stall_timeout is None:
        stall_timeout = max([float(t["timeout"]) for t in todo], default=0.0) + 120.0
    bar = tqdm(total=len(wanted), initial=len(wanted) - len(todo), desc=label, unit="point", disable=None)
    try:
        with table.open("a", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            with contextlib.ExitStack() as stack:
                if not todo:
                    results: Iterator[dict] = iter(())
                elif client is not None:
                    results = _run_dask(todo, client, stall_timeout)
                elif workers == 0 and scheduler is None:
                    results = _run_serial(todo)
                else:
                    dask = stack.enter_context(dask_client(min(workers, len(todo)), scheduler))
                    results = _run_dask(todo, dask, stall_timeout)
                for row in results:
                    row_cells = [_cell(row.get(c), u) for c, u in zip(columns, units, strict=True)]
                    writer.writerow(row_cells)
                    handle.flush()
                    keep(row_cells)
                    bar.update(1)
                    if progress is not None:
                        progress(rows[row["point_id"]])
    finally:
        bar.close()
    rewrite()
    return {key: rows[key] for key in wanted}


# --- a whole sweep (robotrack sweep's) -----------------------------------------------------------------


def run_sweep(
    spec: SweepSpec,
    table: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    build_dir: Path | None = None,
    timeout: float = DEFAULT_POINT_TIMEOUT,
    progress: Callable[[Mapping], None] | None = None,
    native: bool = False,
) -> list[dict]:
    """Run a whole sweep (resuming ``table``); the rows in the design's order. ``progress`` is
    called with each row computed now (not with those found in the table); ``native`` runs the
    built-in models' native C twins (the same rows)."""
    cycle = runs_a_cycle(base_case(spec)[0])
    if cycle and spec.extra_tolerances:
        raise SweepError(
            f"metrics.extra_tolerances = {list(spec.extra_tolerances)}: the extra completion tolerances are "
            "a single move's; a cycle's moves complete by the trajectory's completion_rule (remove them)"
        )
    points = make_points(spec, build_dir=build_dir, timeout=timeout, native=native)
    columns = table_columns([f.name for f in spec.factors], spec.extra_tolerances, cycle)
    units = factor_units(spec, build_dir)
    rows = run_points(
        points, table, columns, workers, scheduler, retry_failed, progress=progress, factor_units=units
    )
    return [rows[p.point_id] for p in points]
