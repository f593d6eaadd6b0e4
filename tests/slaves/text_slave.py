"""A small real FMU for the master's tests: a String output and a String input."""

from pythonfmu import Fmi2Causality, Fmi2Slave, String


class TextSlave(Fmi2Slave):
    """Passes nothing on: it only has String ports, to test what the master connects."""

    description = "Test FMU with String ports"
    units = {}
    output_dependencies = {"label": []}
    initial_dependencies = {"label": []}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.label = "robot"
        self.note = ""
        self.register_variable(String("label", causality=Fmi2Causality.output, description="A label"))
        self.register_variable(String("note", causality=Fmi2Causality.input, description="A note"))

    def do_step(self, current_time, step_size):
        return True
