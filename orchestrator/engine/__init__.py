"""The engine: the master and everything that calls an FMU.

- :mod:`.master`: the fmpy master (Gauss-Seidel or Jacobi, any step, multi-rate), ``Simulator``
  and ``simulate``;
- :mod:`.instances`: one FMU instance through its version's C API, every call checked;
- :mod:`.exchange`: a macro step's buffers and planned calls; :mod:`.stepper` and ``_steps.c``:
  a run of planned macro steps made in C (in Python where the extension is not built);
- :mod:`.simulators`: the simulators a process keeps for many runs of one system;
- :mod:`.fmilog`: the process's one FMI logger; :mod:`.interrupt`: Ctrl-C between macro steps.

Above the system and the builder (docs/architecture.md): it takes a system and the files the
builder made, and imports nothing of the measures.
"""
