"""Property-based fuzzing of what reads user input: any input works, or is a RobotrackError.

The scenario reader (and the checks a run makes before any FMU is instantiated), the sweep
specification reader, the log reader and the ``--set`` parser get documents built from their
own vocabulary with values of every TOML type (so that most of them parse and reach the
checks), mutated text and plain garbage bytes. Each must either work or raise the project's own
error type with a message; any other exception is a bug. Deterministic: hypothesis derandomized,
no example database.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orchestrator.builder.catalogue import resolve_fmus
from orchestrator.errors import RobotrackError
from orchestrator.identification.logs import read_log
from orchestrator.sweep.design import load_sweep, make_points
from orchestrator.system.description import (
    check_experiment,
    default_system,
    gauss_seidel_order,
    model_info,
    parse_assignments,
    validate,
)
from orchestrator.system.scenario import load_scenario

FUZZ = settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

# --- a small TOML writer (tomllib only reads) -------------------------------------------------------------


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return (
            "nan"
            if math.isnan(value)
            else ("inf" if value > 0 else "-inf")
            if math.isinf(value)
            else repr(value)
        )
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_value(v)}" for k, v in value.items()) + "}"


def to_toml(document: dict) -> str:
    """TOML text of a document: its scalars and lists first, then one table per dict (dotted)."""
    lines, tables = [], []

    def emit(prefix: tuple[str, ...], table: dict) -> None:
        body = [f"{json.dumps(k)} = {_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
        if prefix:
            tables.append("[" + ".".join(json.dumps(p) for p in prefix) + "]")
            tables.extend(body)
        else:
            lines.extend(body)
        for key, value in table.items():
            if isinstance(value, dict):
                emit((*prefix, key), value)

    emit((), document)
    return "\n".join(lines + tables) + "\n"


# --- strategies ---------------------------------------------------------------------------------------------

#: text for a document's keys and strings: any character TOML can hold (raw garbage comes below)
words = st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=12)
scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 0.0, 1e-3, 2.5, 1e300, 1e-300]),
    words,
    st.sampled_from(["auto", "none", "default", "grid", "lhs", "random", "jacobi", "gauss-seidel", "zv"]),
)
values = st.one_of(scalars, st.lists(scalars, max_size=4), st.dictionaries(words, scalars, max_size=3))


def keyed(known: list[str]):
    """Keys: mostly the reader's own, sometimes anything."""
    return st.one_of(st.sampled_from(known), words)


PARAMETERS = [
    "kd",
    "kp",
    "ki",
    "sample_time",
    "distance",
    "inertia",
    "damping",
    "shaper",
    "smoother_time_constant",
]
ENDPOINTS = ["servo.torque", "plant.torque", "plant.theta", "servo.theta", "trajectory.position",
             "servo.position_command", "plant", "x.y", ""]  # fmt: skip

experiment = st.dictionaries(
    keyed(["start_time", "stop_time", "step_size", "output_interval", "algorithm", "order"]),
    values,
    max_size=5,
)
component = st.dictionaries(
    keyed(["fmu", "parameters", "step_multiple"]),
    st.one_of(
        values,
        st.dictionaries(keyed(PARAMETERS), values, max_size=3),
        st.sampled_from(["TrackPlant", "CompliantTrackPlant", "ServoChain", "missing.fmu", "auto"]),
    ),
    max_size=3,
)
connection = st.dictionaries(
    keyed(["from", "to"]), st.one_of(st.sampled_from(ENDPOINTS), scalars), max_size=3
)
scenario = st.fixed_dictionaries(
    {},
    optional={
        "extends": st.one_of(st.sampled_from(["default", "none"]), scalars),
        "experiment": st.one_of(experiment, scalars),
        "components": st.one_of(
            st.dictionaries(
                keyed(["trajectory", "servo", "plant", "extra"]), st.one_of(component, scalars), max_size=3
            ),
            scalars,
        ),
        "connections": st.one_of(st.lists(st.one_of(connection, scalars), max_size=4), scalars),
        "other": scalars,
    },
)
factor = st.dictionaries(
    keyed(["values", "min", "max", "count", "scale", "set", "relative"]),
    st.one_of(
        values,
        st.integers(min_value=0, max_value=4),
        st.lists(st.sampled_from(["servo.kd", "plant.damping"])),
    ),
    max_size=4,
)
sweep_spec = st.fixed_dictionaries(
    {
        "factors": st.dictionaries(
            keyed(["servo.kd", "trajectory.smoother_time_constant", "friction", "servo"]),
            st.one_of(
                factor,
                st.fixed_dictionaries({"values": st.lists(scalars, min_size=1, max_size=3)}),
                st.fixed_dictionaries({"min": scalars, "max": scalars, "count": st.integers(-1, 4)}),
            ),
            min_size=1,
            max_size=2,
        )
    },
    optional={
        "sweep": st.one_of(
            st.fixed_dictionaries({"design": st.sampled_from(["grid", "random", "lhs"])}),
            st.dictionaries(keyed(["design", "points", "seed", "scenario"]), values, max_size=3),
        ),
        "experiment": st.one_of(experiment, scalars),
        "metrics": st.dictionaries(keyed(["window", "extra_tolerances"]), values, max_size=2),
        "parameters": st.dictionaries(
            keyed(["servo.kd", "trajectory.shaper", "plant.x"]), values, max_size=2
        ),
    },
)


def garbled(documents):
    """The document's text, as it is or cut short, or raw garbage."""
    return st.one_of(
        documents.map(to_toml),
        st.tuples(documents.map(to_toml), st.integers(min_value=0, max_value=200)).map(
            lambda t: t[0][: t[1]]
        ),
        st.text(max_size=200),
    )


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _write(path: Path, content: str | bytes) -> Path:
    path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8", "surrogatepass"))
    return path


# --- the properties -----------------------------------------------------------------------------------------


@FUZZ
@given(content=st.one_of(garbled(scenario), st.binary(max_size=200)))
def test_a_scenario_file_runs_or_is_a_robotrack_error(folder, content):
    path = _write(folder / "scenario.toml", content)
    try:
        system, experiment = load_scenario(path)
        check_experiment(experiment)
        models = {name: model_info(p) for name, p in resolve_fmus(system).items()}
        validate(system, experiment, models)
        if experiment.algorithm == "gauss-seidel" and not experiment.order:
            gauss_seidel_order(system, models)
    except RobotrackError as error:
        assert str(error), "the error says what is wrong"


@FUZZ
@given(content=st.one_of(garbled(sweep_spec), st.binary(max_size=200)))
def test_a_sweep_specification_runs_or_is_a_robotrack_error(folder, content):
    path = _write(folder / "spec.toml", content)
    try:
        spec = load_sweep(path)
        if math.prod(len(f.levels()) if f.values or f.count else 1 for f in spec.factors) <= 50:
            make_points(spec)
    except RobotrackError as error:
        assert str(error)


cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-10, max_value=10**6).map(str),
    st.sampled_from(["", " ", "nan", "1e999", "-0", "0x10", "1,5"]),
    st.text(max_size=6),
)
header = st.lists(
    st.sampled_from(["time", "torque", "theta", "command", "x", "time"]), min_size=0, max_size=5
)
rows = st.lists(st.lists(cells, max_size=5), max_size=40)
log_text = st.builds(
    lambda names, body: "\n".join([",".join(names)] + [",".join(row) for row in body]), header, rows
)


def _moving_log(steps: list[int]) -> str:
    """A log that moves (so the reader reaches its last checks): the angle's steps in counts."""
    theta, lines = 0.0, ["time,torque,theta,command"]
    for k, step in enumerate(steps):
        theta += step / 636.62
        lines.append(f"{k * 0.004!r},{0.1 * step!r},{theta!r},{theta!r}")
    return "\n".join(lines) + "\n"


@FUZZ
@given(
    content=st.one_of(
        log_text,
        st.lists(st.integers(min_value=-50, max_value=50), min_size=90, max_size=300).map(_moving_log),
        st.text(max_size=300),
        st.binary(max_size=300),
    ),
    counts_per_rad=st.one_of(st.just(636.62), st.floats()),
)
def test_a_log_reads_or_is_a_robotrack_error(folder, content, counts_per_rad):
    path = _write(folder / "log.csv", content)
    try:
        log = read_log(
            path, angle_unit="count" if counts_per_rad != 636.62 else "rad", counts_per_rad=counts_per_rad
        )
        assert len(log.time) >= 2
    except RobotrackError as error:
        assert str(error)


@FUZZ
@given(
    items=st.lists(
        st.one_of(
            st.text(max_size=20),
            st.tuples(
                st.sampled_from(["servo", "plant", "trajectory", "x", ""]),
                st.sampled_from([*PARAMETERS, ""]),
                st.one_of(st.text(max_size=8), scalars.map(str)),
            ).map(lambda t: f"{t[0]}.{t[1]}={t[2]}"),
        ),
        max_size=4,
    )
)
def test_a_set_option_parses_or_is_a_robotrack_error(items):
    try:
        values = parse_assignments(items)
        default_system().with_parameters(values)
    except RobotrackError as error:
        assert str(error)
