"""robotrack's errors and warnings, in one hierarchy, importable without numpy or fmpy.

Every error the project raises on purpose is a :class:`RobotrackError`; the command line maps
them to exit codes in one place (:func:`exit_code`): 2 for input that cannot run (nothing was
done), 1 for a failure during the work, 130 for Ctrl-C (:class:`Interrupted`, the shell's
128 + SIGINT). docs/errors.md lists what a user sees for each kind of bad input.
"""

from __future__ import annotations


class RobotrackError(Exception):
    """Base of every error robotrack raises on purpose; the message says what and where."""

    #: the command line's exit status for this error
    exit_status = 1


class ScenarioError(RobotrackError, ValueError):
    """A system, experiment or scenario file that cannot run; the message says what and where."""

    exit_status = 2


class BuildError(RobotrackError, RuntimeError):
    """An FMU could not be built from its source."""

    exit_status = 2


class SimulationError(RobotrackError, RuntimeError):
    """An FMI call returned a status other than OK (or the master could not go on).

    ``result`` holds the rows computed before the failure (an ``orchestrator.engine.master.Result``).
    ``time`` is None for a failure before any FMI call (an FMU's library that cannot be loaded):
    the message alone says what failed.
    """

    def __init__(self, message: str, component: str, call: str, time: float | None, status: str, log=()):
        details = "".join(f"\n  {component} logged: {line}" for line in log)
        where = "" if time is None else f"{call} at t = {time!r} s returned {status}: "
        super().__init__(f"{component}: {where}{message}{details}")
        self.component, self.call, self.time, self.status = component, call, time, status
        self.log = list(log)
        self.result = None


class UsageError(RobotrackError, ValueError):
    """A command-line option that cannot be used (a number out of range, an output path that
    cannot be written); the command refuses it before any work."""

    exit_status = 2


class LogError(RobotrackError, ValueError):
    """A log that cannot identify the model, or a bad option; the message names what and where."""

    exit_status = 2


class SweepError(RobotrackError, RuntimeError):
    """A sweep or an optimisation that cannot run or resume; the message says why."""

    exit_status = 2


class Interrupted(KeyboardInterrupt):
    """Ctrl-C stopped the work at a clean point (:mod:`orchestrator.engine.interrupt`).

    A KeyboardInterrupt, so that ``except Exception`` (a sweep's "a failing point is recorded")
    never takes it for a failure. ``time`` is the simulated time of the last row computed (None
    outside a run), ``result`` the rows computed until then (an ``orchestrator.engine.master.Result``),
    ``kept`` what the command kept, for its last line ("the 1234 rows in run.csv").
    """

    exit_status = 130

    def __init__(self, message: str = "interrupted (Ctrl-C)", time: float | None = None):
        super().__init__(message)
        self.time = time
        self.result = None
        self.kept = ""


class StepSizeWarning(UserWarning):
    """The communication step is not a whole fraction of a sampled component's sample time."""


class FMUWarning(UserWarning):
    """An FMU returned fmi2Warning (fmi3Warning): the call was done and the run went on, as FMI
    allows (FMI 2.0, 2.1.3); the FMU's log messages say what was not quite right."""


class InitializationWarning(UserWarning):
    """The initial values could not be exchanged in dependency order (an algebraic loop)."""


def exit_code(error: BaseException) -> int:
    """The command line's exit status for ``error``: its class's; 130 for any KeyboardInterrupt,
    1 for anything else."""
    return getattr(error, "exit_status", 130 if isinstance(error, KeyboardInterrupt) else 1)
