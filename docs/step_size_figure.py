"""What the communication step does to the loop: the paper's 17.5 in move at h = T, 2T and 5T.

    python docs/step_size_figure.py [OUT.png]

Runs the default system (original PID, no smoother, servo at T = 1 ms) in robotrack's
Gauss-Seidel and Jacobi masters at h = T, 2T, 5T, prints the paper's metrics for each, and
draws the measured track position, the following error and the torque (default
docs/step_size.png). At h > T the servo takes all the samples of a step with the inputs of its
start: the feedback is sampled every h, the loop's delay grows and it rings.
"""

import sys
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from orchestrator import Experiment, default_system, simulate  # noqa: E402
from orchestrator.metrics import result_metrics  # noqa: E402
from orchestrator.results import save_figure  # noqa: E402

T = 1e-3
STEPS = {"h = T = 1 ms": T, "h = 2T = 2 ms": 2 * T, "h = 5T = 5 ms": 5 * T}
MM, INCH = 1e3, 0.0254


def main(path: Path) -> None:
    runs = {}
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
            metrics = result_metrics(result)
            target = default_system().component("trajectory").parameters["distance"]
            overshoot = (np.max(result["plant.position"]) - target) * MM
            settling = "-" if metrics.settling_time is None else f"{metrics.settling_time:.3f}"
            print(f"| {label} | {algorithm} | {metrics.residual_vibration * MM:.3f} | {settling} | "
                  f"{overshoot:.3f} | {metrics.final_error * MM:+.4f} |")  # fmt: skip
            runs[label, algorithm] = result
    figure, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for (label, algorithm), result in runs.items():
        if algorithm != "gauss-seidel":
            continue
        t = result.time
        axes[0].plot(t, result["plant.position"] / INCH, label=label, drawstyle="steps-post")
        error = (result["trajectory.position"] - result["plant.position"]) * MM
        axes[1].plot(t, error, label=label, drawstyle="steps-post")
        axes[2].plot(t, result["servo.torque"], label=label, drawstyle="steps-post", linewidth=0.8)
    reference = runs["h = T = 1 ms", "gauss-seidel"]
    axes[0].plot(reference.time, reference["trajectory.position"] / INCH, "k:", label="command")
    axes[0].set_ylabel("track position [in]")
    axes[1].set_ylabel("command - measured [mm]")
    axes[2].set_ylabel("motor torque [N.m]\n(+-1.66: the DAC's limit)")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title("17.5 in move, original PID, servo at T = 1 ms: Gauss-Seidel master at h = T, 2T, 5T")
    inset = axes[0].inset_axes([0.55, 0.12, 0.42, 0.45])
    for (_, algorithm), result in runs.items():
        if algorithm == "gauss-seidel":
            inset.plot(result.time, result["plant.position"] / INCH, drawstyle="steps-post")
    inset.axhline(17.5, color="k", linestyle=":", linewidth=0.8)
    inset.set_xlim(0.8, 2.0)
    inset.set_ylim(16.9, 18.1)
    inset.set_title("after the move [in]", fontsize=8)
    inset.tick_params(labelsize=7)
    for axis in axes:
        axis.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)  # the same colours below
    print(f"\nfigure: {save_figure(figure, path)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("step_size.png"))
