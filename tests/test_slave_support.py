"""The slaves' direct get and set (fmus.slave_support): pythonfmu's answers, its errors, faster."""

import pytest
from pythonfmu import Fmi2Causality, Fmi2Slave, Real

from fmus.servo_chain import ServoChain
from fmus.slave_support import RobotrackSlave
from fmus.track_plant import TrackPlant
from fmus.trajectory_generator import TrajectoryGenerator


def _vr(slave, name):
    return next(vr for vr, v in slave.vars.items() if v.name == name)


@pytest.mark.parametrize("cls", [ServoChain, TrackPlant, TrajectoryGenerator])
def test_every_get_answers_what_pythonfmu_answers(cls):
    slave = cls(instance_name="x")
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    for kind, get in (("Real", "get_real"), ("Integer", "get_integer"), ("Boolean", "get_boolean")):
        vrs = [vr for vr, v in slave.vars.items() if type(v).__name__ == kind]
        ours, theirs = getattr(slave, get)(vrs), getattr(Fmi2Slave, get)(slave, vrs)
        assert ours == theirs and [type(x) for x in ours] == [type(x) for x in theirs], kind
        assert type(ours) is list  # pythonfmu's C++ reads the answer with PyList_GetItem


def test_set_then_get_and_initialization_mode_outputs():
    plant = TrackPlant(instance_name="plant")
    plant.enter_initialization_mode()
    plant.set_real([_vr(plant, "theta_start"), _vr(plant, "lead")], [2.0, 0.01])
    # in initialization mode an output follows the parameters set so far (InitialUnknowns)
    assert plant.get_real([_vr(plant, "position"), _vr(plant, "theta")]) == [0.02, 2.0]
    plant.exit_initialization_mode()
    plant.set_real([_vr(plant, "torque")], [0.5])
    assert plant.torque == 0.5
    servo = ServoChain(instance_name="servo")
    servo.set_integer([_vr(servo, "dac_bits")], [12])
    assert servo.dac_bits == 12


def test_a_value_reference_of_another_type_gets_pythonfmus_error():
    servo = ServoChain(instance_name="servo")
    counts, torque = _vr(servo, "encoder_counts"), _vr(servo, "torque")
    with pytest.raises(TypeError, match=f"valueReference={counts} is not of type Real"):
        servo.get_real([torque, counts])
    with pytest.raises(TypeError, match=f"valueReference={torque} is not of type Integer"):
        servo.set_integer([torque], [1])
    with pytest.raises(TypeError, match=f"valueReference={counts} is not of type Boolean"):
        servo.get_boolean([counts])


class _Custom(RobotrackSlave):
    """A slave with a variable of its own getter: it goes pythonfmu's way."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.plain = 1.5
        self.register_variable(Real("plain", causality=Fmi2Causality.output, description="an attribute"))
        self.register_variable(
            Real(
                "twice", causality=Fmi2Causality.output, description="computed", getter=lambda: 2 * self.plain
            )
        )


def test_a_variable_with_its_own_getter_goes_pythonfmus_way():
    slave = _Custom(instance_name="c")
    assert slave.get_real([0, 1]) == [1.5, 3.0]
    assert slave.get_real([0]) == [1.5]
