"""System descriptions and scenarios: every validation error, before any FMU is instantiated."""

from dataclasses import replace
from pathlib import Path

import pytest

from orchestrator import Component, Connection, Experiment, ScenarioError, System, default_system, simulate
from orchestrator.system.description import gauss_seidel_order, model_info
from orchestrator.system.scenario import load_scenario


def _check(system, experiment=Experiment(stop_time=0.01)):
    simulate(system, experiment)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda s: replace(s, connections=(*s.connections, Connection("plant.omega", "servo.theta"))),
            "connection plant.omega -> servo.theta: input servo.theta is already driven by plant.theta "
            "(one driver per input)",
        ),
        (
            lambda s: replace(s, connections=(Connection("servo.theta", "plant.torque"),)),
            "connection servo.theta -> plant.torque: servo.theta is an input, the source must be an output",
        ),
        (
            lambda s: replace(s, connections=(Connection("servo.torque", "plant.theta"),)),
            "connection servo.torque -> plant.theta: plant.theta is an output, the target must be an input",
        ),
        (
            lambda s: replace(s, connections=(Connection("robot.torque", "plant.torque"),)),
            "connection robot.torque -> plant.torque: unknown component 'robot'",
        ),
        (
            lambda s: replace(s, connections=(Connection("servo.force", "plant.torque"),)),
            "connection servo.force -> plant.torque: ServoChain (servo) has no variable 'force'",
        ),
        (
            lambda s: replace(s, connections=(Connection("servo", "plant.torque"),)),
            "connection servo -> plant.torque: source 'servo' must read 'instance.variable'",
        ),
        (
            lambda s: replace(s, connections=(Connection("plant.position", "plant.torque"),)),
            "connection plant.position -> plant.torque: unit mismatch, plant.position is in m but "
            "plant.torque is in N.m",
        ),
        (
            lambda s: s.with_parameters({"servo.kq": 3.0}),
            "component servo: parameter kq is not a parameter of ServoChain",
        ),
        (
            lambda s: s.with_parameters({"servo.kp": "high"}),
            "component servo: parameter kp = 'high': kp is a Real, got str",
        ),
        (
            lambda s: s.with_parameters({"servo.dac_bits": 16.5}),
            "component servo: parameter dac_bits = 16.5: dac_bits is an Integer, got float",
        ),
        (
            lambda s: s.with_parameters({"plant.inertia": float("inf")}),
            "component plant: parameter inertia = inf: must be a finite number",
        ),
        (
            lambda s: s.with_component(
                Component("servo", "ServoChain", {"sample_time": 1e-3}, step_multiple=0)
            ),
            "component servo: step_multiple = 0 must be a positive integer or 'auto'",
        ),
        (
            lambda s: s.with_component(Component("plant", "TrackPlant", {}, step_multiple="auto")),
            "component plant: step_multiple = 'auto' needs a sample_time parameter, TrackPlant has none",
        ),
        (
            lambda s: s.with_component(Component("plant", "Robot.fmx")),
            "component plant: fmu = 'Robot.fmx' is neither a built-in model",
        ),
        (
            lambda s: s.with_component(Component("plant", Path("missing.fmu"))),
            "missing.fmu does not exist",
        ),
    ],
)
def test_invalid_systems_are_refused_with_a_message(build_dir, change, message):
    with pytest.raises(ScenarioError) as error:
        _check(change(default_system()))
    assert message in str(error.value)


@pytest.mark.parametrize(
    ("experiment", "message"),
    [
        (Experiment(step_size=0.0), "experiment step_size = 0.0 s must be > 0"),
        (Experiment(stop_time=0.0), "experiment stop_time = 0.0 s must be > start_time = 0.0 s"),
        (Experiment(stop_time=0.0105), "is not a whole number of steps of step_size = 0.001 s"),
        (Experiment(output_interval=1.5e-3), "output_interval = 0.0015 s must be a positive whole multiple"),
        (Experiment(algorithm="newton"), "experiment algorithm = 'newton'; allowed: gauss-seidel, jacobi"),
        (
            Experiment(order=("servo", "plant")),
            "experiment order = ['servo', 'plant'] must list each component",
        ),
        (Experiment(stop_time=float("nan")), "experiment stop_time = nan must be a finite number"),
    ],
)
def test_invalid_experiments_are_refused_with_a_message(build_dir, experiment, message):
    with pytest.raises(ScenarioError) as error:
        _check(default_system(), experiment)
    assert message in str(error.value)


def test_set_needs_instance_dot_parameter(build_dir):
    with pytest.raises(
        ScenarioError, match=r"--set robot\.kp=1: expected INSTANCE.PARAMETER with INSTANCE one of"
    ):
        default_system().with_parameters({"robot.kp": 1})


def test_gauss_seidel_order_from_the_declared_dependencies(build_dir, fmu_paths):
    system = default_system()
    models = {c.name: model_info(fmu_paths[c.fmu]) for c in system.components}
    assert gauss_seidel_order(system, models) == ["servo", "plant", "trajectory"]


def test_an_algebraic_loop_is_named(build_dir, fmu_paths):
    system = System(
        (Component("a", "ServoChain"), Component("b", "ServoChain")),
        (Connection("a.torque", "b.position_command"), Connection("b.torque", "a.position_command")),
    )
    models = {c.name: model_info(fmu_paths["ServoChain"]) for c in system.components}
    with pytest.raises(ScenarioError, match="no Gauss-Seidel order for a, b: each one must step before"):
        gauss_seidel_order(system, models)


def test_scenario_file_extends_the_default_system(tmp_path, build_dir):
    scenario = tmp_path / "retuned.toml"
    scenario.write_text(
        """
[experiment]
stop_time = 0.5
output_interval = 0.002

[components.servo.parameters]
kd = 1.92

[components.trajectory.parameters]
smoother_time_constant = 0.05
"""
    )
    system, experiment = load_scenario(scenario)
    assert system.component("servo").parameters["kd"] == 1.92
    assert system.component("servo").parameters["kp"] == 320.0  # kept from the default system
    assert system.component("trajectory").parameters["smoother_time_constant"] == 0.05
    assert system.connections == default_system().connections
    assert (experiment.stop_time, experiment.output_interval) == (0.5, 0.002)
    result = simulate(system, experiment)
    assert len(result.rows) == 251


def test_scenario_file_can_describe_a_whole_system(tmp_path, build_dir, fmu_paths):
    scenario = tmp_path / "plant_only.toml"
    scenario.write_text(
        f"""
extends = "none"
[experiment]
stop_time = 0.1
[components.track]
fmu = "{fmu_paths["TrackPlant"]}"
parameters = {{ omega_start = 10.0 }}
"""
    )
    system, experiment = load_scenario(scenario)
    assert system.names() == ["track"] and system.connections == ()
    result = simulate(system, experiment)
    assert 0 < result["track.theta"][-1] < 1.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[experiment\n", "is not valid TOML"),
        ("speed = 3\n", "unknown top-level key(s) ['speed']"),
        ('extends = "base"\n', "extends = 'base'; allowed: 'default', 'none'"),
        ("[components.servo]\ngains = 3\n", "components.servo has unknown key(s) ['gains']"),
        ("[components.extra]\nparameters = {}\n", "components.extra is new and needs an 'fmu'"),
        ('[[connections]]\nfrom = "a.b"\n', "connections[0] needs exactly the keys 'from' and 'to'"),
        ("[experiment]\nduration = 3\n", "experiment has unknown key(s) ['duration']"),
    ],
)
def test_bad_scenario_files_are_refused_with_a_message(tmp_path, text, message):
    scenario = tmp_path / "bad.toml"
    scenario.write_text(text)
    with pytest.raises(ScenarioError) as error:
        load_scenario(scenario)
    assert message in str(error.value)


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "none.toml")
