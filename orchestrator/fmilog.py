"""The process's one FMI logger: every FMU instance of every run logs through it.

fmpy formats an FMU's variadic message in a native proxy that holds one Python callback for the
whole process (the last one registered). So the router's callback is registered once, lives as
long as the process (an FMU left after fmi2Fatal may still log), and each instance gets callbacks
of its own whose ``componentEnvironment`` is a key: FMI hands it back with every message, and
pythonfmu does, so messages reach the run and instance that caused them even with several runs on
several threads (:mod:`orchestrator.master`).
"""

from __future__ import annotations

import ctypes
import threading
from collections import deque

from fmpy import calloc, free
from fmpy.fmi2 import (
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

#: fmi2Status by value
STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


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

    def register(self) -> None:
        """(Re)install the callback behind fmpy's proxy (another fmpy user may have replaced it)."""
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._callback
        addLoggerProxy(ctypes.byref(callbacks))
        self._proxy = callbacks.logger  # now the native proxy, which calls self._callback

    def callbacks(self, queue=None) -> tuple[fmi2CallbackFunctions, deque, int]:
        """Callbacks for one new instance, the queue its messages go to, and its key.

        ``queue`` (anything with ``append``) receives the messages; default: the last 20.
        """
        with self._lock:
            key = self._next_key
            self._next_key += 1
            queue = self._queues[key] = deque(maxlen=20) if queue is None else queue
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._proxy
        callbacks.allocateMemory = self._allocate
        callbacks.freeMemory = self._free
        callbacks.componentEnvironment = key
        return callbacks, queue, key

    def release(self, key: int) -> None:
        with self._lock:
            self._queues.pop(key, None)

    def _log(self, environment, instance_name, status, category, message):
        queue = self._queues.get(environment or 0)
        if queue is not None:
            label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
            queue.append(f"[{label}] {message.decode('utf-8', 'replace')}")


#: the process's router
ROUTER = LogRouter()
