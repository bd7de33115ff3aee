"""Ctrl-C through solvers that swallow it.

CasADi polls for SIGINT inside IPOPT's iterations: Python's default handler raises
KeyboardInterrupt there, CasADi catches it, stops the solve within an iteration (status
`NonIpopt_Exception_Thrown`) and prints `WARNING("KeyboardInterruptException")`, and the caller
goes on as if the solve had merely failed. So a user's Ctrl-C would be recorded as a failed
OCP and the run would continue.

`install()` puts a handler in place of Python's default one that does the same (raises
KeyboardInterrupt, so pure-Python work stops at once and IPOPT within an iteration) and also
remembers the request; `check()`, called after every solve (`GliderOCP.solve`), raises
KeyboardInterrupt when a request was made, so the interrupted solve is never recorded.
Later signals while the process is already stopping only keep the flag set (no second
exception in the middle of the clean-up that writes the journal and releases the lock).

Process-wide state (a signal handler and one flag): used by the command line, the worker
processes and the Evaluator; nothing else here has side effects.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Any, Iterator

_requested = threading.Event()


class Interrupted(KeyboardInterrupt):
    """The user asked to stop (SIGINT, Ctrl-C): what `check()` raises after a solve."""


def _handler(signum: int, frame: Any) -> None:
    first = not _requested.is_set()
    _requested.set()
    if first:
        raise Interrupted("interrupted by the user (SIGINT)")


def install() -> bool:
    """Install the handler for SIGINT if Python's default one is in place and this is the
    main thread (signal handlers can only be set there). Returns whether ours is in place."""
    if threading.current_thread() is not threading.main_thread():
        return signal.getsignal(signal.SIGINT) is _handler
    current = signal.getsignal(signal.SIGINT)
    if current is signal.default_int_handler:
        signal.signal(signal.SIGINT, _handler)
        return True
    return current is _handler


def requested() -> bool:
    """Whether SIGINT arrived since the last `clear()`."""
    return _requested.is_set()


def check() -> None:
    """Raise `Interrupted` if SIGINT arrived (even if a solver swallowed its exception)."""
    if _requested.is_set():
        raise Interrupted("interrupted by the user (SIGINT)")


@contextlib.contextmanager
def surfaced() -> Iterator[None]:
    """Inside: a SIGINT whose exception was raised while a C extension held the call (CasADi's
    SWIG wrappers then report `SystemError: ... returned a result with an exception set`)
    surfaces as `Interrupted`; any other SystemError goes on as it was."""
    try:
        yield
    except SystemError as exc:
        if _requested.is_set():
            raise Interrupted("interrupted by the user (SIGINT)") from exc
        raise


def clear() -> None:
    """Forget a request (tests; a process that handled one and goes on)."""
    _requested.clear()
