"""The wafer cycle's figures: scenarios/wafer_cycle.toml unshaped, smoothed and ZV-shaped.

    python docs/cycle_figure.py [OUT.png]

Runs the scenario's cycle (ten moves, 2 s dwells, twice, in position) with the original gains and
three commands: unshaped, the paper's smoother (tau = 0.05 s) and the ZV shaper that
``robotrack optimize`` names for the paper's single move (122.4 rad/s, zeta 0.197). Prints, per
case, the cycle time by the command rule (the command alone) and in position (co-simulated), the
throughput, the loss against the unshaped cycle and what the moves wait in the window; draws the
cycle (default results/wafer_cycle_shapers.png; docs/wafer_cycle.png is a copy of it, which the
tests compare with what this script draws).
"""

import sys
from pathlib import Path

from orchestrator import load_scenario, simulate
from orchestrator.measure.cycle_plots import plot_cycle
from orchestrator.measure.metrics import result_cycle_metrics, throughput_loss
from orchestrator.system.cycles import command_schedule

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "wafer_cycle.toml"
CASES = {
    "unshaped": {"trajectory.shaper": "none"},
    "smoother tau = 0.05 s": {"trajectory.shaper": "smoother", "trajectory.smoother_time_constant": 0.05},
    "ZV 122.4 rad/s, zeta 0.197": {
        "trajectory.shaper": "zv",
        "trajectory.shaper_frequency": 122.4,
        "trajectory.shaper_damping": 0.197,
    },
}
MM = 1e3


def main(path: Path) -> None:
    base, experiment = load_scenario(SCENARIO)
    runs, rows = [], []
    for label, values in CASES.items():
        system = base.with_parameters(values)
        schedule = command_schedule(system.component("trajectory").parameters)
        result = simulate(system, experiment)
        metrics = result_cycle_metrics(result)
        runs.append((label, result, metrics))
        last = metrics.of_cycle(metrics.moves[-1].cycle)
        wait = sum(m.in_position_time - m.motion_time for m in last) / len(last)
        vibration = max(m.residual_vibration for m in last)
        command = (schedule.end - schedule.starts[0]) / base.component("trajectory").parameters["cycle_count"]
        rows.append((label, command, metrics, wait, vibration))
    unshaped = rows[0]
    print(
        "| command | cycle, command rule [s] | cycle, in position [s] | moves/h | loss, command rule | "
        "loss in position | mean wait in the window [s] | largest residual vibration [mm] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for label, command, metrics, wait, vibration in rows:
        if label == "unshaped":
            loss_command = loss_position = "-"
        else:
            s, p = throughput_loss(command, unshaped[1])
            loss_command = f"{s:.1f} s/h ({p:.2f} %)"
            s, p = throughput_loss(metrics.cycle_time, unshaped[2].cycle_time)
            loss_position = f"{s:.1f} s/h ({p:.2f} %)"
        print(
            f"| {label} | {command:.3f} | {metrics.cycle_time:.3f} | {metrics.moves_per_hour:.1f} | "
            f"{loss_command} | {loss_position} | {wait:.3f} | {vibration * MM:.4f} |"
        )
    title = "scenarios/wafer_cycle.toml: ten moves, 2 s dwells, in position"
    print(f"figure: {plot_cycle(runs, path, title=title)}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("results") / "wafer_cycle_shapers.png")
