"""The measures and figures: what a run's rows say.

- :mod:`.metrics`: the paper's metrics (SPEC section 5), a move's and a cycle's, the throughput;
- :mod:`.vibration`: what a residual vibration is made of;
- :mod:`.loop`: the servo loop's linear model (python-control): poles, damping, root locus;
- :mod:`.figures`, :mod:`.plots`, :mod:`.cycle_plots`: figures, those of a move and of a cycle.

Above the engine (docs/architecture.md): it reads the engine's results and the system, and
imports no tool.
"""
