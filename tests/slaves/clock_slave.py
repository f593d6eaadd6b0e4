"""A small real FMU for the master's tests: it reports where its steps end, and whether a step
went past the stop time that ``fmi2SetupExperiment`` declared (``overran``)."""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Real


class ClockSlave(Fmi2Slave):
    """Outputs the end of its last step and whether any step ended after the declared stop time."""

    description = "Test FMU that records the end of each step"
    units = {"reached": ("s", None)}
    output_dependencies = {"reached": [], "overran": []}
    initial_dependencies = {"reached": [], "overran": []}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.reached = 0.0
        self.overran = False
        self._stop = None
        self.register_variable(
            Real("reached", causality=Fmi2Causality.output, description="End of the last step")
        )
        self.register_variable(
            Boolean("overran", causality=Fmi2Causality.output, description="A step ended after the stop time")
        )

    def setup_experiment(self, start_time, stop_time, tolerance):
        self.reached = start_time
        self._stop = stop_time

    def do_step(self, current_time, step_size):
        self.reached = current_time + step_size
        if self._stop is not None and self.reached > self._stop * (1 + 1e-12):
            self.overran = True
        return True
