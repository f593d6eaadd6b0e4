"""robotrack's orchestration: building the FMUs, describing systems, the fmpy master, results.

>>> from orchestrator import default_system, Experiment, simulate
>>> result = simulate(default_system(), Experiment(stop_time=1.5))  # builds the FMUs if needed

The names below are imported when first used (PEP 562), so that ``import orchestrator`` (and the
command line's ``--help``) does not load numpy and fmpy.

Many runs of one system: a ``Simulator`` loads the FMUs once (see ``orchestrator.engine.master``).
"""

import importlib

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    "Component": "system.description",
    "Connection": "system.description",
    "Experiment": "system.description",
    "System": "system.description",
    "default_system": "system.description",
    "load_scenario": "system.scenario",
    "Result": "engine.master",
    "Simulator": "engine.master",
    "simulate": "engine.master",
    "ScenarioError": "errors",
    "SimulationError": "errors",
    "RobotrackError": "errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
