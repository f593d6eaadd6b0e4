"""The process's one FMI logger: every FMU instance of every run logs through it.

fmpy formats an FMU's variadic message in a native proxy that holds one Python callback for the
whole process (the last one registered). So the router's callback is registered once, lives as
long as the process (an FMU left after fmi2Fatal may still log), and each instance gets callbacks
of its own whose ``componentEnvironment`` is a key: FMI hands it back with every message, and
pythonfmu does, so messages reach the run and instance that caused them even with several runs on
several threads (:mod:`orchestrator.engine.master`).

FMI 3.0 passes a formatted message with the instance environment (``fmi3LogMessageCallback``,
no variadic arguments, no proxy): :meth:`LogRouter.callbacks3` gives an FMI 3.0 instance the
router's one FMI 3.0 callback and a key for its environment, routed the same way.
"""

from __future__ import annotations

import ctypes
import re
import threading
from collections import deque

from fmpy import calloc, free
from fmpy.fmi2 import (
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import fmi3LogMessageCallback
from fmpy.logging import addLoggerProxy

#: fmi2Status by value
STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")

#: pythonfmu's (and PythonFMU3's) message for a Python exception raised in a slave: the C++ call
#: that met it, then the exception's repr, or "unknown error" when it has no value
_PYTHON_EXCEPTION = re.compile(r"\[(\w+)\] Fatal py exception encountered: \[(\w+)\] \w+\n?(.*)", re.DOTALL)


def readable(log) -> list[str]:
    """An instance's log messages as a user reads them.

    pythonfmu reports a Python exception raised in a slave as "Fatal py exception encountered:
    [exitInitializationMode] PyObject_CallMethod", a line break and the exception's repr (or
    "unknown error"): the message becomes the exception (``[Fatal] RuntimeError('...')``). One that
    names no exception is left out when the FMU logged anything else (the slave's own message of
    why it failed, as robotrack's slaves log it), and otherwise says only where it was raised.
    """
    lines = list(log)
    kept = []
    for line in lines:
        match = _PYTHON_EXCEPTION.fullmatch(line)
        if match is None:
            kept.append(line)
            continue
        label, call, raised = match.group(1), match.group(2), match.group(3).strip()
        if raised and raised != "unknown error":
            kept.append(f"[{label}] {raised}")
        elif len(lines) == 1:
            kept.append(f"[{label}] a Python exception in the slave's {call}, with no message")
    return kept


class LogRouter:
    """The router (the module docstring says why there is one)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._queues: dict[int, deque] = {}
        self._next_key = 1
        self._callback = fmi2CallbackLoggerTYPE(self._log)
        self._allocate = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._free = fmi2CallbackFreeMemoryTYPE(free)
        self._proxy = None
        self._callback3 = fmi3LogMessageCallback(self._log3)

    def register(self) -> None:
        """(Re)install the callback behind fmpy's proxy (another fmpy user may have replaced it)."""
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._callback
        addLoggerProxy(ctypes.byref(callbacks))
        self._proxy = callbacks.logger  # now the native proxy, which calls self._callback

    def _queue(self, queue) -> tuple[deque, int]:
        with self._lock:
            key = self._next_key
            self._next_key += 1
            queue = self._queues[key] = deque(maxlen=20) if queue is None else queue
        return queue, key

    def callbacks(self, queue=None) -> tuple[fmi2CallbackFunctions, deque, int]:
        """Callbacks for one new FMI 2.0 instance, the queue its messages go to, and its key.

        ``queue`` (anything with ``append``) receives the messages; default: the last 20.
        """
        queue, key = self._queue(queue)
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._proxy
        callbacks.allocateMemory = self._allocate
        callbacks.freeMemory = self._free
        callbacks.componentEnvironment = key
        return callbacks, queue, key

    def callbacks3(self, queue=None):
        """The log callback of one new FMI 3.0 instance, its queue, and its key (the instance
        environment to instantiate it with)."""
        queue, key = self._queue(queue)
        return self._callback3, queue, key

    def release(self, key: int) -> None:
        with self._lock:
            self._queues.pop(key, None)

    def _log(self, environment, instance_name, status, category, message):
        queue = self._queues.get(environment or 0)
        if queue is not None:
            label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
            queue.append(f"[{label}] {message.decode('utf-8', 'replace')}")

    def _log3(self, environment, status, category, message):
        self._log(environment, None, status, category, message or b"")


#: the process's router
ROUTER = LogRouter()
