"""Your own track, end to end (docs/your-track.md): a log -> a scenario -> a robust shaper -> the truth.

The end-to-end test records a log on a *hidden-truth* track (a1, a2, m_f and the servo's KD all
different from the paper's defaults) with ``robotrack record``, identifies it with ``robotrack
identify --scenario-out``, optimises the shaper on that scenario with ``robotrack optimize
--quick`` (robust over 2 standard errors of the identification), and runs the chosen shaper on
the true track through the FMUs. The check: the true track's residual vibration is within the
optimiser's prediction, the worst case over its plant variants, on the encoder and on the
plant's continuous position. It can fail: the same shaper on a track outside the identified box
(a1 30 % off, some 200 standard errors) vibrates more than the prediction, and the test shows
that too. The other tests: the scenario file (what it holds, that it loads and runs, its
refusals), the log's header of servo parameters, the identified uncertainty in the optimiser.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib

import numpy as np
import pytest

from orchestrator.engine.master import simulate
from orchestrator.errors import LogError, ScenarioError, SweepError
from orchestrator.identification.logs import log_settings, read_log
from orchestrator.measure.metrics import command_completion_time, residual_vibration, result_metrics
from orchestrator.sweep import shaping
from orchestrator.sweep.optimize import optimize, plant_uncertainty
from orchestrator.system.description import Experiment
from orchestrator.system.identified import COVERAGE, read_identification
from orchestrator.system.scenario import load_scenario

#: the hidden truth: TrackPlant's parameters (SI) and the servo's KD, none of them the default
#: (the paper's a1 3.16e-3 kg.m^2, a2 6.44e-4 N.m.s/rad, m_f 7.46e-2 N.m, KD 0.96 s)
TRUTH = {"inertia": 3.6e-3, "damping": 1.1e-3, "coulomb_friction": 6.5e-2, "static_friction": 6.5e-2}
TRUE_KD = 1.1
WINDOW = 1.0  # s, the residual vibration's window (SPEC section 5), the optimiser's default


def run(argv):
    """robotrack's sub-commands, through the real command line (orchestrator.cli.main)."""
    from orchestrator.cli import main

    return main(argv)


def _record_truth(path, seed=3):
    sets = [f"plant.{name}={value!r}" for name, value in TRUTH.items()]
    sets += ["plant.friction_asymmetry=0", "plant.friction_ripple=0", f"servo.kd={TRUE_KD!r}"]
    argv = ["record", "--out", str(path), "--seed", str(seed)]
    for item in sets:
        argv += ["--set", item]
    assert run(argv) == 0


@pytest.fixture(scope="module")
def identified(tmp_path_factory, build_dir):
    """The hidden-truth log and the scenario identified from it."""
    folder = tmp_path_factory.mktemp("your_track")
    log, scenario = folder / "log.csv", folder / "mytrack.toml"
    _record_truth(log)
    assert run(["identify", str(log), "--no-jackknife", "--scenario-out", str(scenario)]) == 0
    return log, scenario


def _residuals(system, tolerance_counts: float | None = None) -> tuple[float, float]:
    """(encoder, plant position) residual vibration [m] of one co-simulation of ``system``, from
    the trajectory's completion (its done output: one count), or the command's within
    ``tolerance_counts`` encoder counts (the optimizer's extra tolerance)."""
    result = simulate(system, Experiment(stop_time=2.5))
    travel = result.parameters["servo"]["travel_per_count"]
    if tolerance_counts is None:
        completion = result_metrics(result, window=WINDOW).completion_time
    else:
        move = result.parameters["trajectory"]
        target = move["start_position"] + move["distance"]
        completion = command_completion_time(
            result.time, result["trajectory.position"], target, tolerance_counts * travel,
            move["move_start"], move["sample_time"],
        )  # fmt: skip
    assert completion is not None, "the move completes"
    encoder = residual_vibration(result.time, result["servo.encoder_counts"] * travel, completion, WINDOW)
    plant = residual_vibration(result.time, result["plant.position"], completion, WINDOW)
    return encoder, plant


@pytest.mark.fmu
def test_from_a_log_to_a_tuned_shaper_on_the_true_track(identified, tmp_path, capsys):
    log, scenario = identified
    # the identified plant is near the truth, within 3 of its standard errors
    system, _ = load_scenario(scenario)
    plant = system.component("plant").parameters
    errors = read_identification(scenario).standard_error
    for name in ("inertia", "damping", "coulomb_friction"):
        np.testing.assert_array_less(
            abs(plant[name] - TRUTH[name]),
            3 * errors[name],
            err_msg=f"{name}: {plant[name]} vs {TRUTH[name]}",
        )
    np.testing.assert_equal(
        system.component("servo").parameters["kd"], TRUE_KD, err_msg="the servo from the log"
    )

    # robotrack optimize --quick on the scenario: robust over its identified uncertainty
    out = tmp_path / "optimize"
    argv = ["optimize", "--scenario", str(scenario), "--quick", "--refinements", "0", "--workers", "0"]
    capsys.readouterr()
    assert run([*argv, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"({COVERAGE:g} standard errors of the identification in {scenario.name})" in printed, printed
    # the same study again, from the table it wrote (nothing computed): the optimum and its prediction
    study = optimize(out.with_suffix(".csv"), scenario=scenario, quick=True, refinements=0, workers=0)
    np.testing.assert_equal(study.computed, 0, err_msg="everything read from the optimizer's table")
    widths = {n: COVERAGE * errors[n] / plant[n] for n in ("inertia", "damping", "coulomb_friction")}
    np.testing.assert_allclose(
        study.uncertainty.widths, list(widths.values()), rtol=1e-12, err_msg="2 standard errors, not +-20 %"
    )
    np.testing.assert_equal(len(study.variants), 9, err_msg="the nominal plant and 8 corners")
    optimum = study.optimum()
    assert optimum is not None and optimum.complete, "an optimum within the bound"
    assert optimum.candidate.shaper != "none", optimum.candidate

    # robotrack run on the true track with the chosen shaper: within the predicted worst case
    shaper = {f"trajectory.{k}": v for k, v in optimum.candidate.values().items()}
    true_track = system.with_parameters({**{f"plant.{k}": v for k, v in TRUTH.items()}, **shaper})
    encoder, position = _residuals(true_track)
    np.testing.assert_array_less(
        [encoder, position],
        [optimum.worst_vibration * (1 + 1e-9) + 1e-12, optimum.worst_plant_vibration * (1 + 1e-9) + 1e-12],
        err_msg=f"true track, {optimum.candidate.label()}: residual (encoder, plant) [m] within the worst "
        f"case {optimum.worst_vibration!r}, {optimum.worst_plant_vibration!r}",
    )
    # the same within 10 counts (the optimizer's extra tolerance), where the prediction is not 0
    optimum10 = study.optimum("_tol10")
    shaper10 = {f"trajectory.{k}": v for k, v in optimum10.candidate.values().items()}
    assert optimum10.worst_vibration > 0 and optimum10.worst_plant_vibration > 0, optimum10
    truth10 = system.with_parameters({**{f"plant.{k}": v for k, v in TRUTH.items()}, **shaper10})
    true10 = _residuals(truth10, tolerance_counts=10)
    np.testing.assert_array_less(
        true10,
        [optimum10.worst_vibration * (1 + 1e-9), optimum10.worst_plant_vibration * (1 + 1e-9)],
        err_msg=f"within 10 counts, {optimum10.candidate.label()}: the true track within the worst case",
    )
    unshaped, _ = _residuals(system.with_parameters({f"plant.{k}": v for k, v in TRUTH.items()}))
    np.testing.assert_array_less(encoder, unshaped, err_msg="the shaper reduces the true track's vibration")

    # the check can fail: a track outside the identified box (a1 30 % heavier) breaks the prediction
    heavier = true_track.with_parameters({"plant.inertia": 1.3 * TRUTH["inertia"]})
    outside, outside_position = _residuals(heavier)
    # what docs/your-track.md, section 7, quotes (pytest -s shows it)
    names = ("inertia", "damping", "coulomb_friction")
    found = ", ".join(
        f"{n} {100 * (plant[n] / TRUTH[n] - 1):+.2f} % ({(plant[n] - TRUTH[n]) / errors[n]:+.1f} s.e.)"
        for n in names
    )
    print(f"identified: {found}; box +-{', +-'.join(f'{100 * w:.2g} %' for w in widths.values())}")
    print(
        f"optimum {optimum.candidate.label()}: predicted {optimum.worst_vibration * 1e3:.4f} / "
        f"{optimum.worst_plant_vibration * 1e3:.4f} mm, true {encoder * 1e3:.4f} / {position * 1e3:.4f} mm, "
        f"unshaped {unshaped * 1e3:.4f} mm; within 10 counts {optimum10.candidate.label()}: predicted "
        f"{optimum10.worst_vibration * 1e3:.4f} / {optimum10.worst_plant_vibration * 1e3:.4f} mm, true "
        f"{true10[0] * 1e3:.4f} / {true10[1] * 1e3:.4f} mm; "
        f"outside the box {outside * 1e3:.4f} / {outside_position * 1e3:.4f} mm"
    )
    assert outside > optimum.worst_vibration or outside_position > optimum.worst_plant_vibration, (
        outside,
        outside_position,
        optimum.worst_vibration,
        optimum.worst_plant_vibration,
    )


@pytest.mark.fmu
def test_the_scenario_holds_the_plant_the_servo_and_the_provenance(identified):
    log, scenario = identified
    data = tomllib.loads(scenario.read_text())
    plant = data["components"]["plant"]["parameters"]
    np.testing.assert_equal(
        (plant["static_friction"], plant["friction_asymmetry"], plant["friction_ripple"]),
        (plant["coulomb_friction"], 0.0, 0.0),
        err_msg="eq. (3): one friction torque, Coulomb = static, no direction or place dependence",
    )
    servo = data["components"]["servo"]["parameters"]
    np.testing.assert_equal((servo["kd"], servo["kp"], servo["gain_convention"]), (TRUE_KD, 320.0, "galil"))
    identification = read_identification(scenario)
    (entry,) = identification.logs
    np.testing.assert_equal(entry.sha256, hashlib.sha256(log.read_bytes()).hexdigest(), err_msg="digest")
    np.testing.assert_allclose(entry.rate, 250.0, rtol=1e-9, err_msg="the log's rate [Hz]")
    np.testing.assert_equal(entry.samples, len(read_log(log).time))
    assert 0 < entry.ei < 0.05, entry.ei
    assert identification.tool.startswith("robotrack ") and identification.date.endswith("Z")
    assert (identification.method, identification.friction_model) == ("reconstructed", "coulomb")
    text = scenario.read_text()
    assert "std. error" in text and "KD_reg" in text, "the comments give the estimates and the Galil note"
    # what run, sweep and optimize read: a valid system against the FMUs
    system, _ = load_scenario(scenario)
    np.testing.assert_equal(system.names(), ["trajectory", "servo", "plant"])


@pytest.mark.fmu
def test_the_log_header_gives_the_servo_and_keeps_line_numbers(tmp_path, build_dir):
    log = tmp_path / "log.csv"
    assert (
        run(["record", "--out", str(log), "--set", "servo.kd=1.5", "--move", "0.1:0.5", "--move=-0.1:0.5"])
        == 0
    )
    settings = log_settings(log)
    np.testing.assert_equal((settings["servo.kd"], settings["servo.gain_convention"]), ("1.5", "galil"))
    lines = log.read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    row = header + 5  # a sample's line as an editor numbers it: index + 1
    lines[row] = lines[row].replace(lines[row].split(",")[1], "nan", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogError, match=rf"line {row + 1}, column 'torque': nan"):
        read_log(bad)


@pytest.mark.parametrize(
    "option, message",
    [
        ("results.csv", "--scenario-out 'results.csv': a scenario is a TOML file; name it NAME.toml"),
        (".", "--scenario-out '.': is a folder; give a file name"),
    ],
)
def test_a_bad_scenario_out_is_refused_before_any_work(option, message, tmp_path, capsys):
    missing = tmp_path / "no-such-log.csv"  # never read: the path is refused first
    assert run(["identify", str(missing), "--scenario-out", option]) == 2
    assert message in capsys.readouterr().err


def test_a_bad_identification_table_is_refused(tmp_path):
    path = tmp_path / "s.toml"
    for table, message in [
        ("[identification]\ncolour = 1\n", "identification has unknown key(s) ['colour']"),
        ("[identification.standard_error]\ninertia = -1.0\n", "standard_error.inertia = -1.0: must be >= 0"),
        (
            "[identification.standard_error]\nlead = 1e-3\n",
            "standard_error.lead is not an identified parameter",
        ),
        ("[identification]\nlogs = [{ path = 'a' }]\n", "logs[0] needs exactly the keys path, sha256"),
    ]:
        path.write_text(table)
        with pytest.raises(ScenarioError, match=re.escape(message)):
            load_scenario(path)


def test_the_identified_uncertainty_makes_the_plant_variants(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        "[components.plant]\nparameters = { inertia = 2e-3, damping = 1e-3, coulomb_friction = 0.05 }\n"
        "[identification.standard_error]\ninertia = 1e-5\ndamping = 1e-4\ncoulomb_friction = 1e-3\n"
    )
    system, _ = load_scenario(path)
    box = plant_uncertainty(None, path, system)
    np.testing.assert_allclose(box.widths, (0.01, 0.2, 0.04), rtol=1e-12, err_msg="2 standard errors / value")
    variants = shaping.plant_variants(box)
    np.testing.assert_allclose(
        sorted({round(v.damping, 12) for v in variants}), [0.8, 1.0, 1.2], err_msg="a2's levels"
    )
    np.testing.assert_equal(len(variants), 9)
    np.testing.assert_allclose(
        plant_uncertainty(0.1, path, system).widths, (0.1,) * 3, err_msg="told otherwise"
    )
    np.testing.assert_allclose(
        plant_uncertainty(None, None, system).widths, (0.2,) * 3, err_msg="no identification: +-20 %"
    )
    path.write_text(path.read_text().replace("damping = 1e-4", "damping = 6e-4"))
    with pytest.raises(SweepError, match=r"damping \+-120 %"):
        plant_uncertainty(None, path, load_scenario(path)[0])
    # a parameter held in the identification (no standard error) is not varied
    path.write_text(path.read_text().replace("coulomb_friction = 1e-3\n", ""))
    box = plant_uncertainty(None, path, load_scenario(path)[0].with_parameters({"plant.damping": 1e-2}))
    np.testing.assert_equal((len(shaping.plant_variants(box)), box.friction), (5, 0.0))
    assert math.isclose(box.damping, 2 * 6e-4 / 1e-2)


@pytest.mark.fmu
def test_reproduce_on_your_track_leaves_the_paper_out(identified, tmp_path):
    from dataclasses import replace

    from orchestrator.paper.experiments import QUICK, reproduce
    from orchestrator.paper.own_track import configuration, own_track, parse_measured
    from orchestrator.paper.report import render_markdown, report_blocks

    _, scenario = identified
    track = own_track(scenario, parse_measured(["ORG=0.3", "smoother=0.1"]))
    config = replace(configuration(track, QUICK), optimizer_uncertainty=0.0)  # the optimizer, quick
    np.testing.assert_equal([c.kd for c in config.cases], [TRUE_KD, 2 * TRUE_KD, TRUE_KD], err_msg="your KD")
    data = reproduce(config)
    blocks = report_blocks(data)
    tables = {b[1].title.split(":")[0]: b[1] for b in blocks if b[0] == "table"}
    for title, table in tables.items():
        assert not [c for c in table.columns if "paper" in c and c != "paper units"], (title, table.columns)
    org = next(r for r in tables["Table 4"].rows if r[0] == "ORG")
    columns = tables["Table 4"].columns
    np.testing.assert_equal(org[columns.index("your measurement [mm]")], "0.300", err_msg="your ORG")
    assert "galil, KD 1.1, continuous" in [r[0] for r in tables["Table 2"].rows], tables["Table 2"].rows
    text = render_markdown(blocks)
    assert text.startswith(f"# Your track, {scenario.stem}") and "are left out" in text
    simulated = [r for r in data.runs if r.case == "ORG"]
    np.testing.assert_equal({r.plant for r in simulated}, {"rigid"}, err_msg="your plant alone")
    np.testing.assert_allclose(
        data.plant_parameters["plant"]["inertia"], track.plant.parameters["inertia"], rtol=0, err_msg="a1"
    )


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--measured", "ORG=1"], "--measured: your track's measurements go with --scenario TRACK.toml"),
        (["--scenario", "x.toml", "--measured", "orig=1"], "--measured 'orig=1': expected CASE=MM"),
        (["--scenario", "x.toml", "--measured", "ORG=-1"], "--measured 'ORG=-1': must be a finite"),
        (["--scenario", "no-such.toml"], "scenario file no-such.toml does not exist"),
    ],
)
def test_reproduce_refuses_bad_track_options(argv, message, tmp_path, capsys):
    assert run(["reproduce", "--out", str(tmp_path / "r"), *argv]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists(), "nothing written"


@pytest.mark.fmu
def test_the_tuning_page_starts_from_your_track(identified, tmp_path):
    from orchestrator.tune.command import settings_from_scenario
    from orchestrator.tune.model import Evaluator, scenario_toml, system_of

    _, scenario = identified
    settings = settings_from_scenario(scenario)
    identified_plant = load_scenario(scenario)[0].component("plant").parameters
    np.testing.assert_equal(
        dict(system_of(settings).component("plant").parameters), dict(identified_plant), err_msg="your plant"
    )
    np.testing.assert_equal(settings.kd, TRUE_KD, err_msg="your servo's KD")
    evaluator = Evaluator()
    try:
        evaluation = evaluator.evaluate(settings)
    finally:
        evaluator.close()
    np.testing.assert_allclose(
        evaluation.result.parameters["plant"]["inertia"], identified_plant["inertia"], rtol=0, err_msg="run"
    )
    saved = tmp_path / "page.toml"  # the page's download runs the same track
    saved.write_text(scenario_toml(settings))
    plant = load_scenario(saved)[0].component("plant").parameters
    np.testing.assert_equal(plant["damping"], identified_plant["damping"], err_msg="the page's scenario")


def test_logs_of_two_servos_are_refused_before_any_fitting(tmp_path, capsys):
    header = "# servo.kd = {}\n" + '"time","torque","theta","command"\n0.0,0.0,0.0,0.0\n'
    first, second = tmp_path / "a.csv", tmp_path / "b.csv"
    first.write_text(header.format("0.96"))
    second.write_text(header.format("1.92"))
    assert run(["identify", str(first), str(second)]) == 2
    message = f"logs {first} and {second} disagree on the servo's kd (0.96 and 1.92 in their headers)"
    assert message in capsys.readouterr().err
    capsys.readouterr()
    # --servo decides: then the logs are read (and this one is too short to identify)
    assert run(["identify", str(first), str(second), "--servo", "kd=1.2"]) == 2
    assert "is too short" in capsys.readouterr().err
