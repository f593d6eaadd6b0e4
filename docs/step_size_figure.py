"""What the communication step does to the loop: the paper's 17.5 in move at h = T, 2T and 5T.

    python docs/step_size_figure.py [OUT.png]

1. **The torque over a step, chosen by measurement.** At h > T the servo takes several samples
   per step with its inputs held, so every sample after the first sees the same error: the
   derivative term acts in the first only. Which torque should drive the plant over the step?
   The candidates, each run in the independent loop of ``tests/reference_loop.py`` (the PID,
   DAC and encoder written from SPEC section 3, the project's plant and S-curve functions):
   the torque of the step's **last** sample (the servo's output before), the **mean** of what
   the samples applied over the step (their impulse divided by h: the servo's output now), the
   torque of its **first** sample; and, outside the FMU's contract (its inputs are held:
   ``canInterpolateInputs="false"``), the mean with the inputs **extrapolated** from the last two
   communication points. Each is compared with the h = T loop of the same master (Gauss-Seidel
   and Jacobi) at KD 0.96, 1.92 (the paper's retuned) and 5.0: the residual vibration, the final
   error, and the effect of doubling KD on the residual vibration.
2. **The FMUs at h = T, 2T, 5T**: the default system (original PID, no smoother, servo at T =
   1 ms) in robotrack's Gauss-Seidel and Jacobi masters, the paper's metrics of each, and the
   measured track position, the following error and the torque drawn (default
   docs/step_size.png); beside them the **clocked loop at 5 ms**: the native FMI 3.0 FMUs with
   their sample clocks ticked (``clocks=True``, orchestrator/engine/clocked.py), where the
   master stops at every 1 ms tick between its 5 ms communication points.
"""

import sys
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))  # the independent loop

from reference_loop import TRAVEL, reference_loop  # noqa: E402

from orchestrator import Experiment, default_system, simulate  # noqa: E402
from orchestrator.measure.figures import save_figure  # noqa: E402
from orchestrator.measure.metrics import command_completion_time, move_metrics, result_metrics  # noqa: E402

T = 1e-3
STEPS = {"h = T = 1 ms": T, "h = 2T = 2 ms": 2 * T, "h = 5T = 5 ms": 5 * T}
MM, INCH = 1e3, 0.0254
GAINS = (0.96, 1.92, 5.0)  # s: the paper's original and retuned KD, and a stiffer one
CANDIDATES = ("last", "mean", "first", "extrapolated")


def extrapolated_loop(points, move, kd, algorithm):
    """The mean candidate with each sample's inputs extrapolated linearly from the last two
    communication points (not what the FMU may do: its inputs are held)."""
    from reference_loop import TORQUE_PER_COUNT, nint

    from fmus.track_plant import DEFAULT_DAMPING, DEFAULT_FRICTION, DEFAULT_INERTIA, step_rigid_track
    from fmus.trajectory_generator import scurve_durations, scurve_state

    durations = scurve_durations(move["distance"], move["max_velocity"], move["max_acceleration"],
                                 move["max_jerk"])  # fmt: skip

    def command(t):
        return scurve_state(np.floor(t / T + 1e-9) * T, move["distance"], *durations, move["max_jerk"])[0]

    theta = omega = error = integral = 0.0
    counts = dac = k = 0
    output, before = 0.0, None
    measured, commands = [0.0], [command(points[0])]
    for t, end in zip(points[:-1], points[1:], strict=True):
        held, now = output, (command(t), theta)
        impulse, since = 0.0, t
        while k * T < end - 1e-9 * T:
            fraction = 0.0 if before is None else (k * T - t) / (t - before[2])
            r = now[0] + (0.0 if before is None else (now[0] - before[0]) * fraction)
            y = nint((now[1] + (0.0 if before is None else (now[1] - before[1]) * fraction)) * 636.62)
            e = r / TRAVEL - y
            integral = max(-32767.0, min(32767.0, integral + 1.5 / 2 * e))
            u = 4 * 320.0 * e + 4 * kd / T * (e - error) + integral
            impulse += dac * (max(k * T, t) - since)
            since, error, counts = max(k * T, t), e, y
            dac = nint(max(-32768.0, min(32767.0, u)))
            k += 1
        impulse += dac * (end - since)
        before = (*now, t)
        output = impulse / (end - t) * TORQUE_PER_COUNT
        applied = output if algorithm == "gauss-seidel" else held
        theta, omega = step_rigid_track(theta, omega, applied, end - t, DEFAULT_INERTIA, DEFAULT_DAMPING,
                                        DEFAULT_FRICTION, DEFAULT_FRICTION)  # fmt: skip
        measured.append(counts * TRAVEL)
        commands.append(command(end))
    return np.asarray(measured), np.asarray(commands)


def loop_metrics(h: float, algorithm: str, kd: float, candidate: str):
    """The metrics of the independent loop's 2 s move at step h with a torque candidate."""
    move = default_system().component("trajectory").parameters
    points = np.arange(round(2.0 / h) + 1) * h
    if candidate == "extrapolated":
        measured, command = extrapolated_loop(points, move, kd, algorithm)
    else:
        loop = reference_loop(points, move, kd=kd, algorithm=algorithm, torque=candidate)
        measured, command = loop["servo.encoder_counts"] * TRAVEL, loop["trajectory.position"]
    target = move["distance"]
    completion = command_completion_time(points, command, target, TRAVEL, 0.0, T)
    done = points >= (np.inf if completion is None else completion)
    return move_metrics(points, done, measured, target)


def candidates_table() -> None:
    print("1. the torque over a step: each candidate against the h = T loop (the independent loop)")
    print()
    header = "| master | h | torque | " + " | ".join(f"residual [mm], KD {kd}" for kd in GAINS)
    print(header + " | final error [mm], KD 0.96 / 1.92 / 5.0 | KD x2 on the residual |")
    print("|---|---|---|" + "---|" * len(GAINS) + "---|---|")

    def row(algorithm, label, candidate, h):
        rule = "mean" if h == T else candidate  # at h = T all candidates are one
        metrics = [loop_metrics(h, algorithm, kd, rule) for kd in GAINS]
        residual = [m.residual_vibration for m in metrics]
        cells = ["-" if r is None else f"{r * MM:.3f}" for r in residual]
        errors = " / ".join(f"{m.final_error * MM:+.4f}" for m in metrics)
        effect = "-" if None in residual[:2] else f"{100 * (residual[1] / residual[0] - 1):+.0f} %"
        print(f"| {algorithm} | {label} | {candidate} | " + " | ".join(cells) + f" | {errors} | {effect} |")

    for algorithm in ("gauss-seidel", "jacobi"):
        row(algorithm, "T", "(any: one sample a step)", T)
        for label, h in (("2T", 2 * T), ("5T", 5 * T)):
            for candidate in CANDIDATES:
                row(algorithm, label, candidate, h)
    print()


def _print_row(label: str, algorithm: str, result) -> None:
    """One row of the step sizes' table: the run's metrics and its overshoot, in mm."""
    metrics = result_metrics(result)
    target = default_system().component("trajectory").parameters["distance"]
    overshoot = (np.max(result["plant.position"]) - target) * MM
    settling = "-" if metrics.settling_time is None else f"{metrics.settling_time:.3f}"
    print(f"| {label} | {algorithm} | {metrics.residual_vibration * MM:.3f} | {settling} | "
          f"{overshoot:.3f} | {metrics.final_error * MM:+.4f} |")  # fmt: skip


def main(path: Path) -> None:
    candidates_table()
    runs = {}
    print("2. the FMUs (the servo's torque output: the mean over the step)")
    print()
    print(
        "| step | master | residual vibration [mm] | settling [s] | peak overshoot [mm] | final error [mm] |"
    )
    print("|---|---|---|---|---|---|")
    for algorithm in ("gauss-seidel", "jacobi"):
        for label, h in STEPS.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the step warning: what this figure shows
                result = simulate(
                    default_system(), Experiment(stop_time=2.0, step_size=h, algorithm=algorithm)
                )
            _print_row(label, algorithm, result)
            runs[label, algorithm] = result
    clocked = simulate(
        default_system(), Experiment(stop_time=2.0, step_size=5 * T), fmi_version=3, native=True, clocks=True
    )
    _print_row("h = 5T = 5 ms, FMI 3.0 clocks ticked", "gauss-seidel", clocked)
    reference = runs["h = T = 1 ms", "gauss-seidel"]
    same = all(np.array_equal(clocked[c], reference[c][::5]) for c in reference.columns)
    print(f"\nthe clocked run at 5 ms is the 1 ms run at every fifth instant, bit for bit: {same}")
    figure, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for (label, algorithm), result in runs.items():
        if algorithm != "gauss-seidel":
            continue
        t = result.time
        axes[0].plot(t, result["plant.position"] / INCH, label=label, drawstyle="steps-post")
        error = (result["trajectory.position"] - result["plant.position"]) * MM
        axes[1].plot(t, error, label=label, drawstyle="steps-post")
        axes[2].plot(t, result["servo.torque"], label=label, drawstyle="steps-post", linewidth=0.8)
    clocked_label = "h = 5T, FMI 3.0 clocks ticked every 1 ms"
    style = {"color": "tab:red", "linestyle": "none", "marker": ".", "markersize": 2, "label": clocked_label}
    axes[0].plot(clocked.time, clocked["plant.position"] / INCH, **style)
    axes[1].plot(clocked.time, (clocked["trajectory.position"] - clocked["plant.position"]) * MM, **style)
    axes[2].plot(clocked.time, clocked["servo.torque"], **style)
    axes[0].plot(reference.time, reference["trajectory.position"] / INCH, "k:", label="command")
    axes[0].set_ylabel("track position [in]")
    axes[1].set_ylabel("command - measured [mm]")
    axes[2].set_ylabel("motor torque [N.m]\n(mean over each step)")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title(
        "17.5 in move, original PID, servo at T = 1 ms: Gauss-Seidel master at h = T, 2T, 5T,\n"
        "and at 5T with the servo's FMI 3.0 clock ticked (the master stops at every 1 ms tick)",
        fontsize=10,
    )
    inset = axes[0].inset_axes([0.55, 0.12, 0.42, 0.45])
    target = default_system().component("trajectory").parameters["distance"]
    late = []
    for (_, algorithm), result in runs.items():
        if algorithm == "gauss-seidel":
            deviation = (result["plant.position"] - target) * MM
            inset.plot(result.time, deviation, drawstyle="steps-post")
            late.append(deviation[result.time >= 0.8])
    inset.plot(clocked.time, (clocked["plant.position"] - target) * MM, ".", color="tab:red", markersize=2)
    inset.axhline(0.0, color="k", linestyle=":", linewidth=0.8)
    inset.set_xlim(0.8, 2.0)
    low, high = min(d.min() for d in late), max(d.max() for d in late)
    inset.set_ylim(low - 0.1 * (high - low), high + 0.1 * (high - low))
    inset.set_title("after the move: position - target [mm]", fontsize=8)
    inset.tick_params(labelsize=7)
    for axis in axes:
        axis.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)  # the same colours below
    print(f"\nfigure: {save_figure(figure, path)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("step_size.png"))
