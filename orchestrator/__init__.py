"""robotrack's orchestration: building the FMUs, describing systems, the fmpy master, results.

>>> from orchestrator import default_system, Experiment, simulate
>>> result = simulate(default_system(), Experiment(stop_time=1.5))  # builds the FMUs if needed

Many runs of one system: a ``Simulator`` loads the FMUs once (see ``orchestrator.master``).
"""

__version__ = "0.1.0"

from .master import Result, SimulationError, Simulator, simulate  # noqa: E402
from .system import (  # noqa: E402
    Component,
    Connection,
    Experiment,
    ScenarioError,
    System,
    default_system,
    load_scenario,
)

__all__ = [
    "Component",
    "Connection",
    "Experiment",
    "Result",
    "ScenarioError",
    "SimulationError",
    "Simulator",
    "System",
    "default_system",
    "load_scenario",
    "simulate",
]
