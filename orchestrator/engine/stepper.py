"""The macro-step loop in C: the planned calls of a run of macro steps, without Python between them.

A planned macro step (:func:`orchestrator.engine.exchange.planner`) is a list of ``(function,
arguments)``: the FMU library's functions, called through ctypes with arguments built once per
run. :func:`compile_calls` turns such a list into a :class:`Calls` table of C structures (the
function's address, what kind of call it is, its arguments as addresses and integers), which
:meth:`Calls.run` hands to ``orchestrator.engine._steps.run``: the same calls, in the same order, with
the same arguments and the same time ``start + k * h``, as the Python loop of
:mod:`orchestrator.engine.master` makes, and the stage buffer copied into the next row after each
recorded step. What the Python loop pays per call (the loop itself and ctypes' dispatch, about
0.3 µs a call here) is gone; what the FMUs do inside the calls is not changed.

The C loop is used where it is built (``pip install`` compiles ``orchestrator/engine/_steps.c``; a
machine without a C compiler gets the Python loop, with the same results) and where every call
of the plan is one it knows: ``fmi2``/``fmi3`` ``Get``/``Set`` of a value type, ``fmi2DoStep``,
``fmi3DoStep``, a copy between two buffers of the same C type, and a clocked run's
``fmi3EnterEventMode``, ``fmi3SetClock``, ``fmi3UpdateDiscreteStates`` (one that asks for another
update or to terminate stops the loop with the status :data:`ASKED`) and ``fmi3EnterStepMode``.
Any other plan runs in Python.
``ROBOTRACK_PYTHON_LOOP=1`` in the environment, or :data:`ENABLED` set to False, chooses the
Python loop everywhere (to compare the two, or to debug). An extension built from another
version of ``_steps.c`` (an editable install does not rebuild it when the file changes) is not
used: the Python loop runs, and a :class:`StaleExtensionWarning` says so once, with the command
that rebuilds it. Which version it was built from is the SHA-256 of the source, which setup.py
compiles into it and this module compares with the file's (:data:`SOURCE`).

As ctypes does, a call into a library loaded with ``ctypes.PyDLL`` (a pythonfmu FMU, which runs
Python) keeps the GIL and raises a Python exception left by the call; any other releases the GIL
around the call.

Ctrl-C: the master runs the C loop in pieces of at most
:data:`orchestrator.engine.interrupt.CHECK_EVERY` steps and looks at the interrupt flag between two
pieces, where the Python loop looked at it. Without :func:`orchestrator.engine.interrupt.stopping_on_sigint`
(the command line's), a KeyboardInterrupt can only be raised in an FMU's own Python during the C
loop (pythonfmu reports it as a failed call), where the Python loop could also raise it between
two calls: wrap a long run in ``stopping_on_sigint()`` to stop it cleanly.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import warnings
from collections.abc import Sequence
from pathlib import Path

from .exchange import copy_value

try:
    from . import _steps
except ImportError:  # not built: the Python loop
    _steps = None

#: use the C loop where it is built (see the module docstring)
ENABLED = os.environ.get("ROBOTRACK_PYTHON_LOOP", "") in ("", "0")

_GET_SET_2, _GET_SET_3, _DO_STEP_2, _DO_STEP_3, _COPY, _INSTANCE_3, _UPDATE_3 = 1, 2, 3, 4, 5, 6, 7
#: the status of an fmi3UpdateDiscreteStates that returned OK but asked for another update or to
#: terminate (``ASKED`` in _steps.c)
ASKED = 64
_POINTER, _BUFFER, _SIZE = ctypes.c_void_p, (ctypes.Array, ctypes.c_void_p), ctypes.c_size_t
#: the value types whose fmi<N>Get<Type> and fmi<N>Set<Type> the master calls in a macro step
_TYPES = {"fmi2": ("Real", "Integer", "Boolean"), "fmi3": ("Float64", "Int32", "Boolean")}
#: (prefix, function) -> (kind, the ctypes class of each argument): what the C loop passes as
#: ctypes passes it (c_double: the address of the time or the step size, read at each call)
_SIGNATURES = {
    ("fmi2", "Get"): (_GET_SET_2, (_POINTER, ctypes.Array, _SIZE, _BUFFER)),
    ("fmi2", "Set"): (_GET_SET_2, (_POINTER, ctypes.Array, _SIZE, _BUFFER)),
    ("fmi3", "Get"): (_GET_SET_3, (_POINTER, ctypes.Array, _SIZE, _BUFFER, _SIZE)),
    ("fmi3", "Set"): (_GET_SET_3, (_POINTER, ctypes.Array, _SIZE, _BUFFER, _SIZE)),
    ("fmi2", "DoStep"): (_DO_STEP_2, (_POINTER, ctypes.c_double, ctypes.c_double, ctypes.c_int)),
    ("fmi3", "DoStep"): (
        _DO_STEP_3,
        (_POINTER, ctypes.c_double, ctypes.c_double, ctypes.c_bool, _POINTER, _POINTER, _POINTER, _POINTER),
    ),
    ("fmi3", "EnterEventMode"): (_INSTANCE_3, (_POINTER,)),
    ("fmi3", "EnterStepMode"): (_INSTANCE_3, (_POINTER,)),
    ("fmi3", "SetClock"): (_GET_SET_2, (_POINTER, ctypes.Array, _SIZE, ctypes.Array)),  # no nValues
    ("fmi3", "UpdateDiscreteStates"): (_UPDATE_3, (_POINTER,) * 7),
}
#: the calls of a clocked run that the C loop makes (fmi3<name>)
_CLOCK_CALLS = ("EnterEventMode", "EnterStepMode", "SetClock", "UpdateDiscreteStates")


class Entry(ctypes.Structure):
    """One planned call, as ``entry`` in ``_steps.c``."""

    _fields_ = [
        ("kind", ctypes.c_int64),
        ("keep_gil", ctypes.c_int64),
        ("function", ctypes.c_void_p),
        ("a", ctypes.c_size_t * 8),
    ]


#: the C loop's source: beside this module in a source tree (an editable install); a plain
#: install may leave it out
SOURCE = Path(__file__).with_name("_steps.c")


class StaleExtensionWarning(RuntimeWarning):
    """The built ``orchestrator.engine._steps`` is not the one of ``orchestrator/engine/_steps.c``."""


_said = False  # the StaleExtensionWarning was given


@functools.lru_cache(maxsize=4)
def _digest(source: Path) -> str | None:
    """The SHA-256 of ``source``, as setup.py compiles it into the extension; None without it."""
    try:
        return hashlib.sha256(source.read_bytes()).hexdigest()
    except OSError:
        return None


def _built() -> bool:
    """Whether ``orchestrator.engine._steps`` is built from the ``_steps.c`` beside this module (where
    there is none, the one it was installed with), for this module's entry; said once if not."""
    global _said
    if _steps is None:
        return False
    digest = _digest(SOURCE)
    same = digest is None or getattr(_steps, "SOURCE_DIGEST", None) == digest
    if same and _steps.ENTRY_SIZE == ctypes.sizeof(Entry):
        return True
    if not _said:
        _said = True
        warnings.warn(
            f"orchestrator.engine._steps ({_steps.__file__}) was built from another version of "
            "orchestrator/engine/_steps.c: the master runs its Python loop (the same results, slower); "
            "rebuild it with 'pip install -e .' (or 'pip install .') in the project's folder",
            StaleExtensionWarning,
            stacklevel=3,
        )
    return False


def available() -> bool:
    """Whether the C loop is built (from this version of ``_steps.c``) and enabled."""
    return ENABLED and _built()


class Calls:
    """A planned macro step as a C table; :meth:`run` makes its calls for a run of steps."""

    def __init__(self, calls: Sequence, table: ctypes.Array):
        self.calls = list(calls)  # keeps every buffer and argument the table points into alive
        self.table = table
        self._address = ctypes.addressof(table)
        self._reached = ctypes.c_ssize_t()
        self._reached_address = ctypes.addressof(self._reached)

    def run(
        self, now: ctypes.c_double, start: float, h: float, first: int, last: int, stage=0, rows=0, size=0
    ):
        """Make the calls for each macro step ``first <= k < last``; copy ``size`` bytes from
        ``stage`` to the next of ``rows`` after each step when ``rows`` is not 0.

        Returns None, or ``(k, index, status)`` of the first call that did not return OK
        (``index`` into :attr:`calls`; no call is made after it). A Python exception left by a
        call is raised. Either way :attr:`reached` is the first step not made in full.
        """
        self._reached.value = first
        return _steps.run(
            self._address,
            len(self.calls),
            ctypes.addressof(now),
            start,
            h,
            first,
            last,
            stage,
            rows,
            size,
            self._reached_address,
        )

    def run_through(
        self, now, start: float, h: float, first: int, last: int, rows, record: bool, stopped
    ) -> None:
        """Make the steps ``first <= k < last``, recording each into ``rows`` (a run's
        :class:`~orchestrator.engine.rows.Rows`) when ``record``. At a call that did not return OK,
        ``stopped(k, calls, index, status)`` handles it (``calls[index]`` is the call; it raises, or
        makes the rest of step ``k``); then
        the step's row is recorded and the run goes on from step ``k + 1``."""
        while first < last:
            try:
                failure = (
                    self.run(now, start, h, first, last, *rows.slot())
                    if record
                    else self.run(now, start, h, first, last)
                )
            finally:
                if record:
                    rows.advance(self.reached - first)
            if failure is None:
                return
            k, index, status = failure
            stopped(k, self.calls, index, status)
            if record:
                rows.record()
            first = k + 1

    @property
    def reached(self) -> int:
        """The step at which the last :meth:`run` stopped (``last`` when it made them all)."""
        return self._reached.value


def _word(argument) -> int:
    """An argument of a planned call as the C loop passes it (its class checked by the caller)."""
    if isinstance(argument, ctypes.c_void_p):
        return argument.value or 0
    if isinstance(argument, (ctypes.Array, ctypes.c_double)):
        return ctypes.addressof(argument)
    return int(argument.value)  # c_size_t, c_int, c_bool: by value


def compile_calls(calls: Sequence) -> Calls | None:
    """The :class:`Calls` of a planned macro step, or None where the Python loop must run it."""
    if not available():
        return None
    table = (Entry * max(1, len(calls)))()
    for entry, (function, arguments) in zip(table, calls, strict=False):
        if function is copy_value:
            target, i, source, j = arguments
            if target._type_ is not source._type_:
                return None  # a conversion: Python's assignment does it
            size = ctypes.sizeof(target._type_)
            entry.kind = _COPY
            entry.a[0] = ctypes.addressof(target) + i * size
            entry.a[1] = ctypes.addressof(source) + j * size
            entry.a[2] = size
            continue
        if not isinstance(function, ctypes._CFuncPtr) or function.__name__[:4] not in _TYPES:
            return None
        name = function.__name__
        operation = (
            name[4:]
            if name[4:] == "DoStep" or name[4:] in _CLOCK_CALLS
            else name[4:7]
            if name[7:] in _TYPES[name[:4]]
            else ""
        )
        kind, classes = _SIGNATURES.get((name[:4], operation), (None, ()))
        if kind is None or len(arguments) != len(classes):
            return None
        if not all(isinstance(a, c) for a, c in zip(arguments, classes, strict=True)):
            return None
        entry.kind = kind
        entry.keep_gil = bool(function._flags_ & ctypes._FUNCFLAG_PYTHONAPI)
        entry.function = ctypes.cast(function, ctypes.c_void_p).value
        for k, argument in enumerate(arguments):
            entry.a[k] = _word(argument)
    return Calls(calls, table)
