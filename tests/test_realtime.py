"""Paced runs and tuning during a run (orchestrator.engine.realtime), through the master.

No timing figure is asserted here (the machine's load decides them: benchmarks/bench_realtime.py
prints them); what is asserted is what pacing must not change (the rows, bit for bit, in the C
loop and the Python one, every output interval, FMI 2.0 and 3.0, the pythonfmu FMUs and the
native ones), what a change of a tunable gain does and when, and the refusals.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from orchestrator import Experiment, Simulator, default_system, simulate
from orchestrator.engine import stepper
from orchestrator.engine.realtime import Change, Lateness, Pacer, check_real_time
from orchestrator.errors import ScenarioError

SHORT = Experiment(stop_time=0.3)  # s: the move's start, where the loop works hardest
FACTOR = 20.0  # paced runs of 15 ms of wall time


def _same_rows(paced, unpaced, what: str) -> None:
    assert paced.rows.dtype == unpaced.rows.dtype, what
    assert paced.rows.tobytes() == unpaced.rows.tobytes(), f"{what}: the rows, byte for byte"


@pytest.fixture(scope="module")
def simulator(build_dir):
    with Simulator(default_system(), SHORT) as simulator:
        yield simulator


@pytest.mark.parametrize(
    "experiment",
    [
        SHORT,
        Experiment(stop_time=0.3, output_interval=5e-3),
        pytest.param(
            Experiment(stop_time=0.3, step_size=2e-3),
            marks=pytest.mark.filterwarnings("ignore::orchestrator.system.description.StepSizeWarning"),
        ),
    ],
    ids=["every step recorded", "every 5th recorded", "h = 2T"],
)
@pytest.mark.parametrize("loop", ["C", "Python"])
def test_a_paced_run_has_the_rows_of_the_unpaced_run(simulator, experiment, loop, monkeypatch):
    if loop == "Python":
        monkeypatch.setattr(stepper, "ENABLED", False)
    unpaced = simulator.run(experiment=experiment)
    paced = simulator.run(experiment=experiment, real_time=FACTOR)
    assert simulator._loop == loop
    _same_rows(paced, unpaced, f"{loop} loop")
    assert unpaced.lateness is None and unpaced.changes == () and paced.changes == ()
    lateness = paced.lateness
    assert isinstance(lateness, Lateness)
    assert lateness.factor == FACTOR and lateness.points == experiment.n_steps
    assert lateness.step == experiment.step_size / FACTOR
    assert 0.0 <= lateness.median <= lateness.p99 <= lateness.maximum
    assert 0 <= lateness.late <= lateness.points
    # the run lasted at least its simulated time / FACTOR: it never ran ahead of the clock
    assert lateness.achieved <= FACTOR * (1 + 1e-9)


@pytest.mark.parametrize(("fmi_version", "native"), [(2, True), (3, False), (3, True)],
                         ids=["native", "FMI 3.0", "FMI 3.0 native"])  # fmt: skip
def test_a_paced_run_of_the_other_twins_has_the_pythonfmu_rows(simulator, fmi_version, native):
    reference = simulator.run()
    paced = simulate(default_system(), SHORT, fmi_version=fmi_version, native=native, real_time=FACTOR)
    _same_rows(paced, reference, f"FMI {fmi_version}, native {native}")


def test_a_pacer_waits_for_each_point_and_takes_its_lateness():
    """The pacer alone, on a made clock-free run: 20 points at 1 ms and factor 4 take at least
    20 * 1 ms / 4 of wall time, and each point's lateness is what was measured."""
    pacer = Pacer(4.0, 0.0, 1e-3, 20, tunable={}, apply=None, snapshot=tuple)
    pacer.begin()
    for k in range(1, 21):
        pacer.reached(k)
    summary = pacer.summary()
    assert pacer.last - pacer.wall0 >= 20 * 1e-3 / 4
    assert summary.points == 20 and summary.maximum == pacer.lateness.max() >= 0.0
    np.testing.assert_allclose(summary.median, np.median(pacer.lateness), rtol=0, atol=0)
    lines = summary.lines()
    assert lines[0].startswith("real time: factor 4 asked, ") and "20 communication points" in lines[0]
    assert "never skips a step" in lines[3]


def test_a_scheduled_gain_acts_from_the_next_step_and_is_in_the_result(simulator):
    untuned = simulator.run()
    tuned = simulator.run(tuning=[(0.1, "servo.kd", 1.92), (0.2, "servo.kp", 200.0)])
    assert tuned.changes == (
        Change(0.1, "servo.kd", 1.92, 0.96, "schedule"),
        Change(0.2, "servo.kp", 200.0, 320.0, "schedule"),
    )
    k = int(np.searchsorted(tuned.time, 0.1))  # the row at 0.1 s: before the step the change acts in
    assert tuned.rows[: k + 1].tobytes() == untuned.rows[: k + 1].tobytes()
    assert tuned["servo.dac_counts"][k + 1] != untuned["servo.dac_counts"][k + 1], "kd acts at once"
    # a change at the start is the same run as the parameter given at the start
    _same_rows(simulator.run(tuning=[(0.0, "servo.kd", 1.92)]), simulator.run({"servo.kd": 1.92}), "at 0")


@pytest.mark.parametrize(("fmi_version", "native"), [(2, True), (3, False), (3, True)],
                         ids=["native", "FMI 3.0", "FMI 3.0 native"])  # fmt: skip
def test_a_gain_set_mid_run_acts_the_same_in_every_twin(simulator, fmi_version, native):
    tuning = [(0.05, "servo.kd", 1.92), (0.1505, "servo.ki", 0.0), (0.2, "servo.kp", 100.0)]
    reference = simulator.run(tuning=tuning)
    twin = simulate(default_system(), SHORT, fmi_version=fmi_version, native=native, tuning=tuning)
    _same_rows(twin, reference, f"FMI {fmi_version}, native {native}, tuned")
    assert twin.changes == reference.changes and twin.changes[1].time == 0.151  # the next point


@pytest.mark.parametrize("value", [0, -1, -0.0, math.nan, math.inf, True, "10", [1]])
def test_a_bad_pacing_factor_is_refused_before_the_run(simulator, value):
    with pytest.raises(ScenarioError) as refused:
        simulator.run(real_time=value)
    assert str(refused.value) == (
        f"real_time = {value!r}: the pacing factor must be a finite number > 0 (simulated seconds per second "
        "of wall time: 1 is real time, 10 ten times faster), or None for an unpaced run"
    )
    assert check_real_time(None) is None and check_real_time(10) == 10.0


@pytest.mark.parametrize(
    ("tuning", "expected"),
    [
        (
            [(0.1, "servo.sample_time", 2e-3)],
            "servo.sample_time is not a tunable parameter of this run; tunable: servo.kd, servo.ki, servo.kp",
        ),
        ([(0.1, "servo.kd", -0.5)], "servo.kd = -0.5 is out of range: it must be >= 0.0"),
        ([(0.1, "servo.kd", math.nan)], "servo.kd = nan is not a finite number"),
        ([(0.3, "servo.kd", 1.0)], "its time 0.3 s is not within the run, [0.0, 0.3) s"),
        ([(-1.0, "servo.kd", 1.0)], "its time -1.0 s is not within the run, [0.0, 0.3) s"),
    ],
    ids=["fixed parameter", "below min", "nan", "at the stop time", "before the start"],
)
def test_a_bad_tuning_entry_is_refused_before_the_run(simulator, tuning, expected):
    with pytest.raises(ScenarioError) as refused:
        simulator.run(tuning=tuning)
    assert str(refused.value) == f"tuning: {tuning[0]!r}: {expected}"


def test_a_malformed_tuning_entry_and_a_live_link_without_pacing_are_refused(simulator):
    with pytest.raises(ScenarioError) as refused:
        simulator.run(tuning=[("servo.kd", 1.92)])
    assert str(refused.value) == "tuning: ('servo.kd', 1.92) is not (time, 'instance.parameter', value)"
    with pytest.raises(ScenarioError) as refused:
        simulator.run(live=object())
    assert str(refused.value) == "live: a live link needs a paced run (real_time=FACTOR, e.g. 1)"
