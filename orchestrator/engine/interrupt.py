"""Ctrl-C that stops a command at a clean point: between two macro steps, never inside an FMU call.

By default Python turns SIGINT into a KeyboardInterrupt wherever the main thread happens to be.
Inside an FMU call that is wrong twice: a pythonfmu slave runs in this interpreter, so the
exception is raised in the slave's ``do_step``, which reports it as ``fmi2Fatal`` (the user's
keystroke blamed on the FMU), and an instance after fmi2Fatal may never be freed.

:func:`stopping_on_sigint` changes that for the block it wraps, in the main thread only (the
command line wraps every command in it; a library user opts in the same way, and without it
nothing changes: SIGINT is Python's KeyboardInterrupt as usual):

- while the main thread is inside a :func:`deferred` block (the master holds one around all its
  FMU calls; a report writer around writing its files), Ctrl-C only sets a flag. The master
  looks at it (:func:`requested`) every :data:`CHECK_EVERY` macro steps, between two steps,
  and raises :class:`Interrupted` with the rows computed so far; a block that ends with the flag
  set raises it as it ends;
- elsewhere, Ctrl-C raises :class:`Interrupted` at once, as Python would raise KeyboardInterrupt;
- a second Ctrl-C inside a deferred block that has not ended yet (an FMU that hangs in one call)
  gives Ctrl-C back to Python: the third one raises KeyboardInterrupt inside the call.

A run on another thread sees the flag too (the handler runs in the main thread; the flag is the
process's), and stops at its next check.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from ..errors import Interrupted

#: macro steps between two looks at the flag (~20 ms of the default system at 1 ms)
CHECK_EVERY = 1000

_flag = threading.Event()  # Ctrl-C was pressed: every run, on any thread, stops at its next check
_pending = False  # ... and the main thread has not raised Interrupted for it yet
_depth = 0  # deferred blocks the main thread is in (only the main thread changes it)
_installed = False  # stopping_on_sigint's handler is SIGINT's


def requested() -> bool:
    """True once Ctrl-C was pressed inside :func:`stopping_on_sigint` (until the block ends)."""
    return _flag.is_set()


def interrupted(time: float | None = None) -> Interrupted:
    """The :class:`Interrupted` to raise for the request (``time``: the simulated time reached);
    raised from the main thread, the request is then no longer pending."""
    global _pending
    if _is_main():
        _pending = False
    return Interrupted(time=time)


def _is_main() -> bool:
    return threading.current_thread() is threading.main_thread()


def _in_a_callback(frame) -> bool:
    """True if ``frame`` runs a callback whose exceptions Python prints and ignores (the weakref
    callback of the import system's module locks: a Ctrl-C during an import landed there)."""
    while frame is not None:
        code = frame.f_code
        if code.co_name == "cb" and code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame) -> None:
    global _pending
    if _depth == 0 and not _in_a_callback(frame):
        _flag.set()
        raise interrupted()
    if _pending:  # pressed again before the master reached its next check
        signal.signal(signal.SIGINT, signal.default_int_handler)
        print(
            "robotrack: still finishing an FMU call; Ctrl-C once more stops inside it (the FMUs may then "
            "not be freed)",
            file=sys.stderr,
            flush=True,
        )
    _flag.set()
    _pending = True


@contextmanager
def stopping_on_sigint() -> Iterator[None]:
    """Within the block, Ctrl-C stops at a clean point with :class:`Interrupted` (module docstring).

    Only in the main thread (elsewhere the block changes nothing: signals reach the main thread
    only); Python's own handler is back when the block ends.
    """
    global _installed, _pending
    if not _is_main() or _installed:
        yield
        return
    previous = signal.signal(signal.SIGINT, _handler)
    _flag.clear()
    _installed, _pending = True, False
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        _installed, _pending = False, False
        _flag.clear()


@contextmanager
def deferred() -> Iterator[None]:
    """A block that Ctrl-C does not interrupt: a request made inside it is raised when it ends
    (unless the block has looked at :func:`requested` and raised it already)."""
    global _depth
    if not _is_main():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if _installed and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            signal.signal(signal.SIGINT, _handler)  # the block ended: clean stops again
    if _depth == 0 and _pending:
        raise interrupted()


@contextmanager
def ignoring_sigint() -> Iterator[None]:
    """Child processes started inside the block ignore Ctrl-C for their life (a terminal's Ctrl-C
    reaches the whole process group): the parent stops them (a sweep's Dask workers)."""
    if not _is_main():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def ignore_sigint_here() -> bool:
    """Ignore SIGINT in this process (a local sweep worker, from its Dask plugin: Ctrl-C is the
    sweep's, which stops its cluster); True if done (only the main thread may set a handler)."""
    if threading.current_thread() is not threading.main_thread():
        return False
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return True
