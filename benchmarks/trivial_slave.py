"""TrivialSlave: the FMI call floor, a pythonfmu slave that does no work.

One Real input ``u`` and one Real output ``y``; each step copies the input to the output::

    y(t + h) = u(t)

``y`` changes only in ``doStep`` (setting ``u`` does not change ``y`` at the same instant), so
the output has no direct dependency on the input and three of these connected in a ring are not
an algebraic loop. The benchmarks time it beside the robot track's FMUs: whatever it costs per
step is what an FMI call through fmpy and pythonfmu costs before any physics. Its get and set
read and write the one attribute directly, as the robot track's slaves do
(``fmus.slave_support``), so that the floor is pythonfmu's own cost, not its Python-side
variable lookup.

Units: dimensionless ("1"). Runtime: standard library only, like the slaves of ``fmus/``.
"""

from pythonfmu import DefaultExperiment, Fmi2Causality, Fmi2Slave, Real


class TrivialSlave(Fmi2Slave):
    """Copies its input to its output at every step: the cost of the FMI calls alone."""

    author = "robotrack"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=2.0, step_size=1e-3)
    description = "Benchmark FMU that copies its input to its output at each step (no physics)"

    # Read by the build (orchestrator.builder.build) to write modelDescription.xml.
    units = {"u": ("1", None), "y": ("1", None)}
    # y is set in do_step only: it depends on the state, not on u at the same instant.
    output_dependencies = {"y": []}
    initial_dependencies = {"y": []}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="Input, copied to y"))
        self.register_variable(
            Real("y", causality=Fmi2Causality.output, description="Output: the input at the step's start")
        )

    def do_step(self, current_time, step_size):
        self.y = self.u
        return True

    def get_real(self, vrs):
        return [self.u if vr == 0 else self.y for vr in vrs]

    def set_real(self, vrs, values):
        for vr, value in zip(vrs, values, strict=True):
            if vr != 0:
                raise TypeError(f"Variable with valueReference={vr} is not an input")
            self.u = value
