"""Ctrl-C that no library can swallow.

Python turns SIGINT into :class:`KeyboardInterrupt` wherever the main thread happens to be.
Some places drop it: a ctypes callback (Numba loads its cache through llvmlite's
``_raw_object_cache_notify``, one) prints "Exception ignored on calling ctypes callback
function" and returns, and the run then finished and wrote its outputs, exit 0. So the
handler :func:`latched` installs raises as Python's own does (Ctrl-C stops the work at once
where it can) *and* remembers the interrupt; :func:`check` raises it again at the safe points
(between the simulation's chunks, before an output set is committed, when a command ends), so
an interrupt that was swallowed stops the run there and nothing is written.

A flag alone (a handler that only sets it) would leave every loop without a safe point,
rendering or retargeting, deaf to Ctrl-C; the hook alone (``sys.unraisablehook``) would miss a
library that catches ``BaseException``. The state is one flag per process, as a signal's
disposition is.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

_pending = False
"""A Ctrl-C came during :func:`latched` (raised or not)."""


def _on_sigint(signum, frame):
    global _pending
    _pending = True
    raise KeyboardInterrupt


def check() -> None:
    """A safe point: raise :class:`KeyboardInterrupt` if Ctrl-C came, even one a library swallowed.

    In the main thread only (where Python raises it too): a worker thread (``serve``'s simulation)
    goes on until the main thread stops it."""
    if _pending and threading.current_thread() is threading.main_thread():
        raise KeyboardInterrupt


def handled() -> None:
    """The command has stopped for the Ctrl-C and said so: :func:`check` no longer raises, and Python
    exits with the command's status (130).

    CPython marks the interpreter "interrupted, unhandled" when a KeyboardInterrupt leaves an
    ``exec`` or ``eval`` of a string (dataclasses, namedtuple and Numba's signature parser make
    them; a Ctrl-C during imports lands there), however far up it is caught; ``python -m`` then
    ends by SIGINT (status -2) whatever ``main`` returned. Each ``exec`` of a string clears the mark
    on entry (``run_eval_code_obj`` in ``Python/pythonrun.c``), so one is made here.
    """
    global _pending
    _pending = False
    exec("")


@contextlib.contextmanager
def latched():
    """Within the block, Ctrl-C raises :class:`KeyboardInterrupt` and is remembered for :func:`check`.

    An interrupt dropped in a ctypes callback (or a ``__del__``) is not printed: it is raised
    again at the next :func:`check`. An error leaving the block after a Ctrl-C is that Ctrl-C,
    made into a library's own error (pybind11 turns it into ``ImportError: initialization failed``
    when it lands in MuJoCo's import): it leaves as :class:`KeyboardInterrupt`. The previous
    handler and ``sys.unraisablehook`` come back on exit. Outside the main thread (where no signal
    handler can be set) the block runs as is.
    """
    global _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous_handler, previous_hook = signal.getsignal(signal.SIGINT), sys.unraisablehook

    def hook(unraisable):
        global _pending
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _pending = True  # raised again at the next check()
        else:
            previous_hook(unraisable)

    _pending = False
    signal.signal(signal.SIGINT, _on_sigint)
    sys.unraisablehook = hook
    try:
        yield
    except Exception as exc:
        if _pending:
            raise KeyboardInterrupt from exc
        raise
    finally:
        signal.signal(signal.SIGINT, previous_handler)
        sys.unraisablehook = previous_hook
        _pending = False
