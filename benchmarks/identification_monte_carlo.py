"""Monte-Carlo of the identifier: bias, spread and honest uncertainty over seeds (docs/identification.md).

For each track of :data:`orchestrator.identification.record.TRACKS` (light and heavy damping by
low and high friction, eq. (3)'s own friction so that the model set contains the truth) and each seed, one
closed-loop run of the default moves on the FMUs (``orchestrator.identification.record.record``:
the seed draws the torque noise, 3 % of the RMS torque, and where within an encoder count the track starts) is
logged three ways (``relog``):

- **1 kHz**: every servo sample;
- **250 Hz one-in-four**: the paper's logger, the servo's torque at the log instant;
- **250 Hz averaged**: the torque averaged over each 4 ms interval.

and identified with the Coulomb model by both methods of ``orchestrator.identification``:

- **output-error** (the old estimator): the logged torque held between samples, with the
  white-residual standard error that the tool reported before;
- **reconstructed**: the servo's torque between log samples rebuilt from its law (the identity at
  1 kHz and for the averaging logger, where the estimates coincide), with the standard error of
  the residual's noise model, without the bootstrap (``replicas=0``);
- **bootstrap** (the default): the same, less the bias that a parametric bootstrap of the closed
  loop measures at the fit (:mod:`orchestrator.identification.bootstrap`, 10 replicas), the bias
  estimate's variance added to the standard error (on the paper's logger only: elsewhere the
  default takes no bootstrap and the row repeats the fit).

Figures, for a1, a2, m_f, over the seeds, in percent of the truth:

- **bias**: the mean error; **spread**: the standard deviation of the error;
- **s.e.**: the mean reported standard error;
- **outside**: how many of the seeds' estimates are more than 2 reported standard errors from the
  truth (a calibrated standard error leaves 4.6 % outside: about 1 in 20 seeds);
- **s per estimate**: the median run time of ``identify`` (reconstruction, fit and standard
  errors; no jackknife).

Run: ``python benchmarks/identification_monte_carlo.py [--seeds N] [--csv ESTIMATES.csv]``
(about 6 minutes for 20 seeds, in one process). It flushes and leaves with ``os._exit`` (SPEC
section 6).
"""

from __future__ import annotations

import argparse
import csv
import datetime
import os
import platform
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from orchestrator.identification.estimate import identify  # noqa: E402
from orchestrator.identification.logs import Log  # noqa: E402
from orchestrator.identification.record import (  # noqa: E402
    DEFAULT_MOVES,
    TRACKS,
    Logger,
    record,
    relog,
    uniform_plant,
)
from orchestrator.system.track import LB_IN  # noqa: E402

PARAMETERS = ("inertia", "damping", "friction")
LOGGERS = ("1 kHz", "250 Hz one-in-four", "250 Hz averaged")
METHODS = ("output-error", "reconstructed", "bootstrap")


def logs_of(track: tuple[float, float, float], seed: int) -> dict[str, Log]:
    """One closed-loop run of ``track``, logged by the three loggers."""
    run = record(DEFAULT_MOVES, Logger(seed=seed), plant=uniform_plant(*track))
    logged = {
        "1 kHz": relog(run, Logger(log_interval=1e-3, seed=seed)),
        "250 Hz one-in-four": run,
        "250 Hz averaged": relog(run, Logger(average_torque=True, seed=seed)),
    }
    return {name: Log(name, r.time, r.torque, r.theta, r.command) for name, r in logged.items()}


def estimates(track: tuple[float, float, float], seed: int) -> list[dict]:
    """Every (logger, method) estimate of one seed: errors and standard errors in % of the truth."""
    truth = dict(zip(PARAMETERS, (v * LB_IN for v in track), strict=True))
    rows = []
    for logger, log in logs_of(track, seed).items():
        sampled = logger == "250 Hz one-in-four"
        logged_torque = "mean" if logger == "250 Hz averaged" else "sample"
        fits = {"output-error": identify([log], jackknife=False, method="output-error")}
        # at 1 kHz and for the averaging logger the reconstruction is the identity (the same fit),
        # and the default takes no bootstrap there
        fits["reconstructed"] = (
            identify([log], jackknife=False, logged_torque=logged_torque, replicas=0)
            if sampled
            else fits["output-error"]
        )
        fits["bootstrap"] = (
            identify([log], jackknife=False, logged_torque=logged_torque) if sampled else fits["output-error"]
        )
        for method, fit in fits.items():
            se = fit.white_standard_error if method == "output-error" else fit.standard_error
            row = {"seed": seed, "logger": logger, "method": method, "seconds": fit.elapsed}
            for p in PARAMETERS:
                row[f"{p}_error"] = 100 * (fit.parameters[p] / truth[p] - 1)
                row[f"{p}_se"] = 100 * se[p] / truth[p]
                row[f"{p}_noise_model_se"] = 100 * fit.standard_error[p] / truth[p]
            rows.append(row)
    return rows


def select(rows: list[dict], track: str, logger: str, method: str) -> list[dict]:
    return [r for r in rows if (r["track"], r["logger"], r["method"]) == (track, logger, method)]


def summary(rows: list[dict], se_key: str = "se") -> dict:
    """Bias, spread, mean standard error and the count outside 2 standard errors, per parameter."""
    out = {}
    for p in PARAMETERS:
        errors = np.array([r[f"{p}_error"] for r in rows])
        ses = np.array([r[f"{p}_{se_key}"] for r in rows])
        out[p] = (errors.mean(), errors.std(ddof=1), ses.mean(), int(np.sum(np.abs(errors) > 2 * ses)))
    out["seconds"] = statistics.median(r["seconds"] for r in rows)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds per track (default: 20)")
    parser.add_argument("--csv", metavar="ESTIMATES.csv", help="also write every estimate to this CSV file")
    args = parser.parse_args()
    if args.seeds < 2:
        parser.error(f"--seeds {args.seeds}: at least 2 are needed for a spread")
    print(
        f"# identification Monte-Carlo, {datetime.date.today()}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cpu"
    )
    print(f"# python benchmarks/identification_monte_carlo.py --seeds {args.seeds}")
    all_rows = []
    for name, track in TRACKS.items():
        for seed in range(args.seeds):
            for row in estimates(track, seed):
                all_rows.append({"track": name, **row})
        print(f"# {name}: done", file=sys.stderr, flush=True)
    print(
        f"\nmean error +- spread over {args.seeds} seeds [% of the truth]; s.e.: the mean reported standard "
        "error [%]; outside: seeds more than 2 reported standard errors off (a1 / a2 / m_f)\n"
    )
    print("| track | logger | method | a1 | a2 | m_f | s.e. a1 / a2 / m_f | outside | s per estimate |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, track in TRACKS.items():
        label = f"{name} ({track[0]:g}, {track[1]:g}, {track[2]:g})"
        for logger in LOGGERS:
            for method in METHODS:
                s = summary(select(all_rows, name, logger, method))
                cells = [f"{s[p][0]:+.2f} +- {s[p][1]:.2f}" for p in PARAMETERS]
                ses = " / ".join(f"{s[p][2]:.2g}" for p in PARAMETERS)
                outside = " / ".join(str(s[p][3]) for p in PARAMETERS)
                print(
                    f"| {label} | {logger} | {method} | {' | '.join(cells)} | {ses} | {outside} | "
                    f"{s['seconds']:.2f} |"
                )
    print(
        "\nthe noise model's standard error on both methods (the old estimator's error is mostly the "
        "aliased torque; the noise model sees it as input noise): outside 2 s.e. (a1 / a2 / m_f), "
        "mean s.e. [%]\n"
    )
    print("| track | logger | method | outside | s.e. a1 / a2 / m_f |")
    print("|---|---|---|---|---|")
    for name in TRACKS:
        for method in METHODS:
            logger = "250 Hz one-in-four"
            s = summary(select(all_rows, name, logger, method), "noise_model_se")
            outside = " / ".join(str(s[p][3]) for p in PARAMETERS)
            ses = " / ".join(f"{s[p][2]:.2g}" for p in PARAMETERS)
            print(f"| {name} | {logger} | {method} | {outside} | {ses} |")
    total = len(all_rows) // len(METHODS)
    for method in METHODS[1:]:
        new = [r for r in all_rows if r["method"] == method and r["logger"] == "250 Hz one-in-four"]
        outside = sum(abs(r[f"{p}_error"]) > 2 * r[f"{p}_se"] for r in new for p in PARAMETERS)
        count = len(new) * len(PARAMETERS)
        print(
            f"\n{method}, 250 Hz one-in-four, all tracks: {outside} of {count} estimates outside 2 "
            f"standard errors (expected for a calibrated one: {0.0455 * count:.1f}); {total} logs"
        )
    if args.csv:
        with open(args.csv, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(all_rows[0]))
            writer.writeheader()
            writer.writerows(all_rows)
        print(f"estimates: {args.csv}")
    return 0


if __name__ == "__main__":
    status = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
