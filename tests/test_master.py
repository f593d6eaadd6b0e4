"""The master: exactness against an independent sampled-data loop, coupling schemes, time grid."""

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from decimal import ROUND_HALF_UP, Decimal
from pathlib import Path

import numpy as np
import pytest

from fmus.track_plant import DEFAULT_DAMPING, DEFAULT_FRICTION, DEFAULT_INERTIA, step_rigid_track
from fmus.trajectory_generator import scurve_durations, scurve_state
from orchestrator import Experiment, ScenarioError, SimulationError, System, default_system, simulate
from orchestrator.builder.build import build_fmu
from orchestrator.system.description import Component, Connection

T = 1e-3
LB_IN = 0.1129848290276167
TRAVEL = 0.57755 * 25.4e-6  # m per encoder count (SPEC section 2)
TORQUE_PER_COUNT = 0.0003 * (10 / 7) * (16.8 / 16 * LB_IN)  # N.m per DAC count (SPEC section 3)
SHORT = {"distance": 0.05, "max_velocity": 0.5, "max_acceleration": 2.5, "max_jerk": 500.0}


def _round(x):
    """Nearest integer, halves away from zero, written independently of fmus.servo_chain.

    Decimal(x) is the double's exact value, so a value just below a half is not taken for one
    (floor(x + 0.5) rounds 0.49999999999999994 to 1: the sum rounds up to 1.0).
    """
    return int(Decimal(x).quantize(Decimal(1), rounding=ROUND_HALF_UP))


def sampled_data_loop(n, move, kp=320.0, kd=0.96, ki=1.5, delay=0):
    """The robot track's sampled-data loop, without FMI: galil PID, 16-bit DAC, rigid plant.

    ``delay`` extra samples between the DAC and the plant (1 = what a Jacobi master adds).
    Returns theta(t_k) and y_k for k = 0..n.
    """
    durations = scurve_durations(
        move["distance"], move["max_velocity"], move["max_acceleration"], move["max_jerk"]
    )
    theta = omega = 0.0
    previous_error = integral = 0.0
    pending = [0.0] * delay  # torques computed but not yet applied
    thetas, counts = [theta], [_round(theta * 636.62)]
    for k in range(n):
        reference = scurve_state(k * T, move["distance"], *durations, move["max_jerk"])[0] / TRAVEL
        y = _round(theta * 636.62)
        e = reference - y
        integral = max(-32767.0, min(32767.0, integral + ki / 2 * e))
        u = 4 * kp * e + 4 * kd / T * (e - previous_error) + integral
        previous_error = e
        torque = _round(max(-32768.0, min(32767.0, u))) * TORQUE_PER_COUNT
        pending.append(torque)
        applied = pending.pop(0)
        theta, omega = step_rigid_track(
            theta, omega, applied, T, DEFAULT_INERTIA, DEFAULT_DAMPING, DEFAULT_FRICTION, DEFAULT_FRICTION
        )
        thetas.append(theta)
        counts.append(_round(theta * 636.62))
    return np.array(thetas), np.array(counts)


@pytest.fixture(scope="module")
def reference():
    return sampled_data_loop(300, SHORT)


def test_gauss_seidel_at_the_sample_time_is_the_sampled_data_loop_exactly(build_dir, reference):
    result = simulate(default_system(**SHORT), Experiment(stop_time=0.3, step_size=T))
    assert result.order == ("servo", "plant", "trajectory")
    thetas, counts = reference
    # the encoder counts are integers: equal sample for sample
    np.testing.assert_array_equal(result["servo.encoder_counts"][1:], counts[:-1], err_msg="y_k")
    np.testing.assert_allclose(result["plant.theta"], thetas, rtol=1e-12, atol=0, err_msg="theta(t_k)")
    assert np.ptp(counts) > 1000, "the move must actually move the track"


def test_jacobi_adds_exactly_one_step_of_delay(build_dir):
    result = simulate(default_system(**SHORT), Experiment(stop_time=0.3, step_size=T, algorithm="jacobi"))
    thetas, _ = sampled_data_loop(300, SHORT, delay=1)
    np.testing.assert_allclose(result["plant.theta"], thetas, rtol=1e-12, atol=0, err_msg="theta with delay")
    undelayed, _ = sampled_data_loop(300, SHORT)
    assert np.max(np.abs(thetas - undelayed)) > 1e-3, "the delay must make a visible difference"


def test_finer_steps_converge_to_the_sampled_data_loop(build_dir, reference):
    thetas, _ = reference
    every = Experiment(stop_time=0.3, step_size=T / 10, output_interval=T)
    gauss_seidel = simulate(default_system(**SHORT), every)
    jacobi_fine = simulate(default_system(**SHORT), replace(every, algorithm="jacobi"))
    jacobi_coarse = simulate(
        default_system(**SHORT), Experiment(stop_time=0.3, step_size=T, algorithm="jacobi")
    )
    # Gauss-Seidel: the servo holds its sample, the plant is exact: h = T/10 gives the same loop
    # up to the rounding of splitting the plant's exact step in ten (1e-12 relative)
    np.testing.assert_allclose(gauss_seidel["plant.theta"], thetas, rtol=1e-9, atol=1e-12)
    # Jacobi: the delay shrinks from T to T/10, and so does the error
    fine = np.max(np.abs(jacobi_fine["plant.theta"] - thetas))
    coarse = np.max(np.abs(jacobi_coarse["plant.theta"] - thetas))
    assert fine < 0.5 * coarse, f"Jacobi error at T/10 = {fine:.3g} rad, at T = {coarse:.3g} rad"


def test_time_grid_is_exact_and_row_count_right(build_dir):
    experiment = Experiment(start_time=0.25, stop_time=20.25, step_size=T, output_interval=0.01)
    result = simulate(default_system(**SHORT), experiment)
    assert len(result.rows) == 2001
    # time from an integer counter: start + k*h, no accumulated drift over 20000 steps
    np.testing.assert_array_equal(result.time, 0.25 + np.arange(2001) * 10 * T)
    assert result.time[-1] == 20.25


def test_result_columns_units_and_parameters(build_dir):
    result = simulate(default_system(**SHORT), Experiment(stop_time=0.01))
    assert result.columns[0] == "time"
    assert "plant.theta" in result.columns and "servo.dac_counts" in result.columns
    assert result.rows.dtype["servo.dac_counts"] == np.int32
    assert result.rows.dtype["trajectory.done"] == np.bool_
    assert result.units["plant.position"] == "m" and result.units["servo.torque"] == "N.m"
    assert result.parameters["servo"]["kp"] == 320.0
    assert result.parameters["plant"]["inertia"] == DEFAULT_INERTIA


def test_multi_rate_servo_and_trajectory_give_the_same_loop(build_dir, reference):
    system = default_system(**SHORT)
    for name in ("servo", "trajectory"):
        system = system.with_component(replace(system.component(name), step_multiple="auto"))
    result = simulate(system, Experiment(stop_time=0.3, step_size=T / 5, output_interval=T))
    np.testing.assert_allclose(result["plant.theta"], reference[0], rtol=1e-9, atol=1e-12)


def test_explicit_order_is_used(build_dir):
    result = simulate(
        default_system(**SHORT), Experiment(stop_time=0.05, order=("trajectory", "servo", "plant"))
    )
    assert result.order == ("trajectory", "servo", "plant")


def test_a_second_instance_of_the_same_fmu_runs_alongside(build_dir):
    system = default_system(**SHORT).with_component(Component("spare", "TrackPlant", {"theta_start": 1.0}))
    result = simulate(system, Experiment(stop_time=0.05))
    np.testing.assert_array_equal(result["spare.theta"], 1.0)  # no torque: it stays where it started
    assert result["plant.theta"][-1] > 0.0


# --- the master's defects found by reading (issue: correctness) -----------------------------------

SLAVES = Path(__file__).parent / "slaves"


@pytest.fixture(scope="module")
def test_fmus(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("test_fmus")
    return {name: build_fmu(SLAVES / f"{name}_slave.py", folder) for name in ("clock", "gain", "text")}


def test_a_slow_component_never_steps_past_the_stop_time(build_dir, test_fmus):
    # 10 steps of 1 ms, a component stepped every 3: its fourth step is cut to 1 ms
    system = default_system(**SHORT).with_component(Component("clock", test_fmus["clock"], step_multiple=3))
    result = simulate(system, Experiment(stop_time=0.01, step_size=T))
    np.testing.assert_allclose(
        result["clock.reached"][[3, 6, 9, 10]], [0.003, 0.006, 0.009, 0.01], rtol=1e-12
    )
    assert not result["clock.overran"].any(), "a step ended after the stop time given to fmi2SetupExperiment"


def test_initial_values_are_exchanged_in_dependency_order(build_dir, test_fmus):
    # a feedthrough FMU stepped first: its input must still be the command's initial value
    system = default_system(**SHORT, start_position=0.1).with_component(Component("gain", test_fmus["gain"]))
    system = replace(system, connections=(*system.connections, Connection("trajectory.position", "gain.u")))
    result = simulate(system, Experiment(stop_time=0.005, order=("gain", "servo", "plant", "trajectory")))
    np.testing.assert_allclose(result["trajectory.position"][0], 0.1, rtol=1e-15)
    np.testing.assert_allclose(result["gain.y"][0], 0.2, rtol=1e-15, err_msg="y = 2 u at the start time")


def test_a_string_connection_is_refused_before_anything_runs(test_fmus):
    system = System(
        (Component("a", test_fmus["text"]), Component("b", test_fmus["text"])),
        (Connection("a.label", "b.note"),),
    )
    with pytest.raises(ScenarioError, match="connection a.label -> b.note: a String connection; the master "
                       "connects Real, Integer, Boolean variables"):  # fmt: skip
        simulate(system, Experiment(stop_time=0.01))


def test_concurrent_runs_on_threads_are_each_exact_and_keep_their_own_messages(build_dir):
    gains = [0.96, 1.92, 0.5, 1.2]
    cases = [default_system(**SHORT).with_parameters({"servo.kd": kd}) for kd in gains]
    bad = default_system(**SHORT).with_parameters({"plant.inertia": -1.0})
    experiment = Experiment(stop_time=0.2)
    alone = [simulate(case, experiment).rows for case in cases]

    def run(system):
        try:
            return simulate(system, experiment).rows
        except SimulationError as error:
            return error

    cwd = os.getcwd()
    with ThreadPoolExecutor(max_workers=5) as pool:
        together = list(pool.map(run, [*cases, bad, *cases]))
    assert os.getcwd() == cwd, "fmpy changes the working directory while it loads a library"
    for i, rows in enumerate(together[:4] + together[5:]):
        np.testing.assert_array_equal(rows, alone[i % 4], err_msg=f"run {i} on a thread")
    error = together[4]
    assert isinstance(error, SimulationError) and error.component == "plant", error
    assert [line for line in error.log if "inertia = -1.0" in line], error.log
    assert not [line for line in error.log if "kd" in line or "servo" in line], error.log


def test_the_reference_rounds_halves_away_from_zero_and_only_halves():
    values = (0.49999999999999994, 0.5, 2.5, -2.5, -0.49999999999999994)
    assert [_round(x) for x in values] == [0, 1, 3, -3, 0]


def test_metrics_and_plots_find_the_move_by_its_outputs_not_by_its_instance_names(build_dir, tmp_path):
    from orchestrator.measure.metrics import move_instances, result_metrics
    from orchestrator.measure.plots import plot_moves

    names = {"trajectory": "command", "servo": "controller", "plant": "track"}
    base = default_system(**SHORT)

    def rename(endpoint):
        instance, _, variable = endpoint.partition(".")
        return f"{names[instance]}.{variable}"

    system = System(
        tuple(replace(c, name=names[c.name]) for c in base.components),
        tuple(Connection(rename(c.source), rename(c.target)) for c in base.connections),
    )
    renamed, default = (simulate(s, Experiment(stop_time=0.3)) for s in (system, base))
    assert move_instances(renamed) == ("command", "controller")
    assert result_metrics(renamed) == result_metrics(default)
    assert (
        plot_moves([("renamed", renamed, result_metrics(renamed))], tmp_path / "m.png").stat().st_size > 1000
    )


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_kd_changes_the_loop_at_every_communication_step(build_dir, algorithm):
    """The derivative term acts at every step the master chooses: at h = 2T and 5T the rows of
    KD 0.96, 1.92 (the paper's) and 5.0 all differ, as at T/3 and T (before the servo's torque
    was the mean over a step, the three were byte-identical at 2 ms: the loop had turned PI)."""
    import warnings

    from orchestrator.system.description import StepSizeWarning

    for h in (T / 3, T, 2 * T, 5 * T):
        rows = {}
        for kd in (0.96, 1.92, 5.0):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", StepSizeWarning)
                result = simulate(default_system().with_parameters({"servo.kd": kd}),
                                  Experiment(stop_time=0.6, step_size=h, algorithm=algorithm))  # fmt: skip
            rows[kd] = result["plant.position"].tobytes(), result["servo.torque"].tobytes()
        assert len(set(rows.values())) == 3, f"h = {h}: KD changes nothing"


def test_a_run_from_a_large_start_time_is_the_run_from_zero(build_dir):
    """The samples are counted, not compared with an absolute tolerance: from one day and from
    1e6 s (the move starting with the run), every value of every row is the run from 0's."""
    base = simulate(default_system(), Experiment(stop_time=2.0))
    for start in (86400.0, 1e6):
        system = default_system().with_parameters({"trajectory.move_start": start})
        late = simulate(system, Experiment(start_time=start, stop_time=start + 2.0))
        np.testing.assert_array_equal(late.time, start + np.arange(2001) * T, err_msg="the time grid")
        for column in base.columns:
            if column != "time":
                np.testing.assert_array_equal(late[column], base[column], err_msg=f"from {start} s: {column}")
