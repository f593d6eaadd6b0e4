"""A small real FMU for the master's tests: ``y = gain * u`` with direct feedthrough.

Its output follows its input at once, also in initialization mode (the InitialUnknowns say so),
the way a swapped-in third-party component may: a master must give it its real initial input.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class GainSlave(Fmi2Slave):
    """y = gain * u, computed whenever y is read."""

    description = "Test FMU with direct feedthrough"
    units = {"gain": ("1", None), "u": ("m", None), "y": ("m", None)}
    output_dependencies = {"y": ["u"]}
    initial_dependencies = {"y": ["u", "gain"]}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain = 2.0
        self.u = 0.0
        self.register_variable(
            Real(
                "gain",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="Gain",
            )
        )
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="Input"))
        self.register_variable(
            Real(
                "y", causality=Fmi2Causality.output, description="gain * u", getter=lambda: self.gain * self.u
            )
        )

    def do_step(self, current_time, step_size):
        return True
