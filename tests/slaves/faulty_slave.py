"""A small real FMU for the master's failure tests: it fails on purpose from ``fail_time`` on.

``mode`` chooses the failure: 0 returns False from do_step (fmi2Discard), 1 raises (pythonfmu
turns that into fmi2Fatal), 2 steps on but its output ``y`` becomes NaN (a broken upstream
component, for what our FMUs do with a non-finite input), 3 fails the second fmi2GetReal after
the step that reaches fail_time (the first reads that step's outputs; for a slow instance of a
multi-rate run, the second comes in a macro step in which it does not step). pythonfmu 0.7.0
has no way to return fmi2Warning or fmi2Error: a logged warning leaves the status OK.
"""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class FaultySlave(Fmi2Slave):
    """Counts its steps and fails on purpose from fail_time on."""

    description = "Test FMU that fails on purpose"
    units = {"fail_time": ("s", None), "steps": ("1", None), "u": ("N.m", None), "y": ("N.m", None)}
    output_dependencies = {"steps": [], "y": []}
    initial_dependencies = {"steps": [], "y": []}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.fail_time = 0.05
        self.mode = 0
        self.u = 0.0
        self.steps = 0.0
        self.y = 0.0
        self._late_reads = None  # mode 3: the reads since the step that reached fail_time
        self.register_variable(
            Real(
                "fail_time",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="Time from which every step fails",
            )  # fmt: skip
        )
        self.register_variable(
            Integer(
                "mode",
                causality=Fmi2Causality.parameter,
                variability=Fmi2Variability.fixed,
                description="0: discard, 1: raise (fatal), 2: output NaN, 3: a late get fails",
            )  # fmt: skip
        )
        self.register_variable(Real("u", causality=Fmi2Causality.input, description="An input to connect"))
        self.register_variable(Real("steps", causality=Fmi2Causality.output, description="Steps taken"))
        self.register_variable(Real("y", causality=Fmi2Causality.output, description="0, or NaN in mode 2"))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            if self.mode == 0:
                self.log(f"refusing the step at t = {current_time!r} s on purpose", Fmi2Status.error)
                return False
            if self.mode == 1:
                raise RuntimeError("failing on purpose")
            if self.mode == 2:
                self.y = float("nan")
        if self.mode == 3 and self._late_reads is None and current_time + step_size >= self.fail_time - 1e-12:
            self._late_reads = 0
        self.steps += 1
        return True

    def get_real(self, vrs):
        if self._late_reads is not None:
            self._late_reads += 1
            if self._late_reads > 1:
                raise RuntimeError("failing a get on purpose")
        return super().get_real(vrs)
