"""The one boundary every failure of ``prru-pin`` ends at: signals, exit codes and the last line.

Standard library only (layer 0): the console entry point (:mod:`prru_pin._entry`) installs the
signal handlers from here before numpy, Pinocchio or the rest of the package is imported.

Signals. :func:`install_signal_handlers` makes SIGINT raise :class:`KeyboardInterrupt` and SIGTERM
raise :class:`Terminated` (a :class:`BaseException`, so that ``except Exception`` never swallows
it), wherever the main thread is: the ``finally`` blocks on the way out remove every temporary
file (:func:`prru_pin.outputs.write_outputs`). Python runs a signal handler in the main thread
between two bytecodes, so a signal received inside a long C call (a Pinocchio or numba batch) is
acted on when that call returns. Inside :func:`signals_deferred` a signal is recorded instead and
raised when the block ends: the renames that publish a run's outputs, and the removal of its
temporary files, are never cut in two. A second signal while the first one's exception is already
unwinding through such a block is dropped (the run is stopping anyway).

Exit codes of ``prru-pin`` (``main`` returns them; 2, 3 and 4 are the CLI's own, see
:mod:`prru_pin.cli`):

====  ========================================================================================
0     success (``--help`` included)
1     stdout was closed early (``prru-pin ... | head``)
2     an error of the package or a bad argument: one line ``prru-pin: error: ...``; no
      command at all (``prru-pin`` alone): the list of the commands
3     ``validate`` / ``zoo``: the data or the models disagree (the line says how)
4     a fit that cannot be right, not written (``--force-write`` writes it)
70    an internal error, a bug (EX_SOFTWARE): one line ``prru-pin: internal error (a bug, please
      report it): TYPE: MESSAGE; rerun with --debug for the traceback``
71    out of memory (EX_OSERR: the system could not give the run the memory it asked for)
130   SIGINT (Ctrl-C): ``prru-pin: interrupted`` (128 + 2, as a shell reports it)
143   SIGTERM (``timeout``, a service manager, a cluster's scheduler): ``prru-pin: terminated``
      (128 + 15)
====  ========================================================================================

Under ``--json`` (anywhere before a ``--``) a failure's line is also written on stdout as one
JSON document, ``{"error": {"code": CODE, "type": CLASS, "message": MESSAGE}}`` (codes 2, 70, 71,
130 and 143; :func:`json_error`), so that a program reading the JSON output reads the failure too.

No traceback is printed, except under ``--debug`` (the first argument, before the subcommand)
or the environment variable ``PRRU_PIN_DEBUG`` set to anything but empty or ``0``: then an
internal error or an out-of-memory error prints its traceback above its line.

The window that remains, honestly: a signal that arrives before the interpreter has run the
entry point's first lines (its own start-up, a few tens of milliseconds) meets the interpreter's
defaults: SIGTERM ends the process at once (no line; nothing has been written yet), SIGINT may
print the interpreter's traceback of ``KeyboardInterrupt``. SIGKILL is never seen by a process.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from types import FrameType

#: Exit code of an internal error, a bug (``EX_SOFTWARE`` of BSD's sysexits.h).
EXIT_SOFTWARE = 70
#: Exit code of a run that ran out of memory (``EX_OSERR``: a resource the system refused).
EXIT_MEMORY = 71
#: Exit codes of SIGINT and SIGTERM: 128 + the signal number, as a shell reports a process
#: killed by that signal (the signal numbers are POSIX's, the same on every platform).
EXIT_INTERRUPTED = 128 + 2
EXIT_TERMINATED = 128 + 15
#: The global option (first argument) and the environment variable that print tracebacks.
DEBUG_OPTION = "--debug"
#: The option of machine-readable output: under it a failure is also a JSON document on stdout.
JSON_OPTION = "--json"
DEBUG_VARIABLE = "PRRU_PIN_DEBUG"
#: Longest exception message shown in the internal-error line [characters]: a message that
#: holds a whole array would bury the line.
MAX_MESSAGE = 500

INTERRUPTED = "prru-pin: interrupted"
TERMINATED = "prru-pin: terminated"
# the signals the boundary handles: SIGINT (Ctrl-C) and SIGTERM (a polite kill)
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(BaseException):
    """SIGTERM, raised in the main thread by the boundary's handler.

    A :class:`BaseException` like :class:`KeyboardInterrupt`: code that catches ``Exception``
    lets it through, ``finally`` blocks and ``except BaseException`` cleanups run.

    Attributes:
        signum: the signal received (``signal.SIGTERM``).
    """

    def __init__(self, signum: int = signal.SIGTERM):
        self.signum = int(signum)
        super().__init__(f"signal {self.signum} ({signal.Signals(self.signum).name})")


# Deferral state: depth of nested signals_deferred blocks, and the signals they recorded. Python
# runs every handler in the main thread, so plain module state is enough.
_depth = 0
_pending: list[int] = []
# how many of each signal the handler received: signals_raise re-delivers only a real signal
_received: dict[int, int] = {}


def signal_exception(signum: int) -> BaseException:
    """The exception a signal is turned into: KeyboardInterrupt for SIGINT, else Terminated."""
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


def _on_signal(signum: int, frame: FrameType | None) -> None:
    """The handler of SIGINT and SIGTERM: raise at once, or record inside a deferred block."""
    _received[signum] = _received.get(signum, 0) + 1
    if _depth:
        _pending.append(signum)
        return
    raise signal_exception(signum)


def _signal_of(exc: BaseException | None) -> int | None:
    """The signal an exception stands for (KeyboardInterrupt: SIGINT), None for any other."""
    if isinstance(exc, Terminated):
        return exc.signum
    return signal.SIGINT if isinstance(exc, KeyboardInterrupt) else None


def install_signal_handlers() -> None:
    """Make SIGINT raise KeyboardInterrupt and SIGTERM raise :class:`Terminated` (main thread).

    A signal the process was started with ignored (``nohup``, a shell's background job) stays
    ignored.

    Raises:
        ValueError: called from another thread than the main one (Python's rule for handlers).
    """
    for signum in _SIGNALS:
        if signal.getsignal(signum) != signal.SIG_IGN:
            signal.signal(signum, _on_signal)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM for the block, then raise the first one received.

    For the steps that must not be cut in two: renaming a run's temporary files onto its
    outputs, and removing them. Only the boundary's handler defers (:func:`install_signal_handlers`
    or :func:`signals_raise`); under another handler the block runs as it is. The recorded signal
    is dropped when the block ends by a signal's exception already (the run is stopping).

    Yields:
        Nothing; nested blocks raise when the outermost ends.

    Raises:
        KeyboardInterrupt: SIGINT arrived during the block.
        Terminated: SIGTERM arrived during the block.
    """
    global _depth
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        if not _depth and _pending:
            signum = _pending[0]
            _pending.clear()
            if _signal_of(sys.exc_info()[1]) is None:
                raise signal_exception(signum)


def _replaceable(signum: int, handler: object) -> bool:
    """The interpreter's default (SIGINT: KeyboardInterrupt, SIGTERM: end at once), not a
    handler nor an ``ignore`` the program chose."""
    return handler == signal.SIG_DFL or (
        signum == signal.SIGINT and handler is signal.default_int_handler
    )


@contextlib.contextmanager
def signals_raise() -> Iterator[None]:
    """For the block, SIGINT and SIGTERM raise (KeyboardInterrupt, :class:`Terminated`) even in a
    program that installed no handler, so that the block's cleanups run.

    For library calls that leave temporary files while they run (:func:`write_outputs`). Only
    the interpreter's defaults are replaced, in the main thread only; a handler the program
    installed (or an ignored signal) is left as it is. When the block ends by a signal whose
    original disposition was to end the process (SIGTERM's default), that disposition is restored
    and the signal delivered again: the process ends as it would have, after the cleanups.

    Yields:
        Nothing.
    """
    import threading  # here, not at the top: the entry point imports this module first thing

    if threading.current_thread() is not threading.main_thread():
        yield  # handlers can be set in the main thread only (and run only there)
        return
    saved = {s: signal.getsignal(s) for s in _SIGNALS}
    replaced = [s for s, h in saved.items() if _replaceable(s, h)]
    before = dict(_received)
    for signum in replaced:
        signal.signal(signum, _on_signal)
    try:
        yield
    finally:
        for signum in replaced:
            signal.signal(signum, saved[signum])
        stopped_by = _signal_of(sys.exc_info()[1])
        if stopped_by is not None and stopped_by in replaced:
            caught = _received.get(stopped_by, 0) > before.get(stopped_by, 0)
            if caught and saved[signal.Signals(stopped_by)] == signal.SIG_DFL:
                signal.raise_signal(stopped_by)  # the default: the process ends here, cleanups done


def debug_option(argv: Sequence[str]) -> tuple[list[str], bool]:
    """Split the global ``--debug`` option off a command line.

    Args:
        argv: the arguments after the program name.

    Returns:
        The arguments without a leading ``--debug``, and whether tracebacks are wanted: the
        option given first, or ``PRRU_PIN_DEBUG`` set to anything but empty or ``0``.
    """
    args = list(argv)
    debug = bool(args) and args[0] == DEBUG_OPTION
    if debug:
        args.pop(0)
    return args, debug or os.environ.get(DEBUG_VARIABLE, "") not in ("", "0")


def json_option(argv: Sequence[str]) -> bool:
    """Whether a command line asks for machine-readable output (``--json`` before any ``--``).

    Args:
        argv: the arguments after the program name.

    Returns:
        True when a failure is to be written as JSON on stdout too (:func:`json_error`).
    """
    args = list(argv)
    end = args.index("--") if "--" in args else len(args)
    return JSON_OPTION in args[:end]


def json_error(code: int, kind: str, line: str) -> str:
    """The JSON document of a failure under ``--json``, written on stdout beside its line on stderr.

    Args:
        code: the exit code (the module doc's table).
        kind: the class name of what failed (``InvalidValueError``, ``ArgumentError`` for a bad
            option, ``KeyboardInterrupt``, ...).
        line: the failure's line on stderr; its ``prru-pin: `` and ``error: `` prefixes are left
            out of the message.

    Returns:
        ``{"error": {"code": CODE, "type": KIND, "message": MESSAGE}}`` on one line.
    """
    import json  # here, not at the top: the entry point imports this module first thing

    message = line.removeprefix("prru-pin: ").removeprefix("error: ")
    return json.dumps({"error": {"code": code, "type": kind, "message": message}})


def say_json(code: int, kind: str, line: str) -> None:
    """Write :func:`json_error` on stdout; a closed stdout is no reason for a traceback."""
    try:
        print(json_error(code, kind, line), flush=True)
    except (OSError, ValueError):  # stdout closed or gone (prru-pin ... | head)
        pass


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def _describe(exc: BaseException) -> str:
    """``TYPE: MESSAGE`` of an exception on one line (the type module-qualified unless builtin)."""
    kind = type(exc)
    name = kind.__qualname__
    if kind.__module__ != "builtins":
        name = f"{kind.__module__}.{name}"
    try:
        message = _one_line(str(exc))
    except Exception:  # an exception whose __str__ fails: its type is all there is
        message = "(its message cannot be printed)"
    if len(message) > MAX_MESSAGE:
        message = message[: MAX_MESSAGE - 3] + "..."
    return f"{name}: {message}" if message else name


def _say(line: str) -> None:
    """The last line on stderr; a closed stderr is no reason for a traceback."""
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):  # stderr closed or gone
        pass


def _traceback(exc: BaseException) -> None:
    import traceback  # under --debug only: the entry point imports this module first thing

    with contextlib.suppress(OSError, ValueError):
        traceback.print_exception(type(exc), exc, exc.__traceback__, file=sys.stderr)


def internal_error_line(exc: BaseException, *, debug: bool) -> str:
    """The one line of an exception that no check of the package anticipated (a bug)."""
    tail = "the traceback is above" if debug else f"rerun with {DEBUG_OPTION} for the traceback"
    return f"prru-pin: internal error (a bug, please report it): {_describe(exc)}; {tail}"


def memory_error_line(exc: MemoryError) -> str:
    """The one line of a run that ran out of memory (numpy's message says how much it asked)."""
    try:
        detail = _one_line(str(exc)) or "MemoryError"
    except Exception:  # a MemoryError whose message cannot be built (no memory left)
        detail = "MemoryError"
    return (
        f"prru-pin: error: out of memory ({detail}); the run needs more memory than this machine "
        "gives it: fewer rows, a smaller model, or a machine with more memory"
    )


def run_guarded(
    body: Callable[[], int], *, debug: bool = False, last: bool = False, json_errors: bool = False
) -> int:
    """Run ``body`` and turn whatever ends it into an exit code and at most one line on stderr.

    ``body`` returns its exit code and prints its own lines for the errors it maps (the CLI's
    ``prru-pin: error: ...``); what comes out of it is mapped as the module doc's table says.
    ``SystemExit`` and the other ``BaseException``s but the two signals' pass through.

    Args:
        body: the work; returns the exit code.
        debug: print the traceback of an internal or out-of-memory error above its line.
        last: the process ends after this (the console entry point): once the work and its line
            are done, a signal ends the process at once with its line and code
            (:func:`exit_at_once_on_signals`) rather than raising into the interpreter's exit.
        json_errors: the run was asked for ``--json``: the line of a failure is also written on
            stdout as a JSON document (:func:`json_error`).

    Returns:
        The exit code: ``body``'s, or 70, 71, 130, 143.
    """
    try:
        code = body()
        if last:
            exit_at_once_on_signals()  # inside the try: a signal before the switch is caught here
        return code
    except (KeyboardInterrupt, Terminated, Exception) as exc:  # other BaseExceptions pass
        failure = exc
    code = EXIT_SOFTWARE
    # a second signal while the line is written is dropped: the run is stopping
    with contextlib.suppress(KeyboardInterrupt, Terminated), signals_deferred():
        code, line = _outcome(failure, debug)
        if debug and code in (EXIT_SOFTWARE, EXIT_MEMORY):
            _traceback(failure)
        _say(line)
        if json_errors:
            say_json(code, type(failure).__name__, line)
        if last:
            exit_at_once_on_signals()
    return code


def _outcome(exc: BaseException, debug: bool) -> tuple[int, str]:
    """The exit code and the line of what ended a run."""
    signum = _signal_of(exc)
    if signum is not None:
        return _signal_outcome(signum)
    if isinstance(exc, MemoryError):
        return EXIT_MEMORY, memory_error_line(exc)
    return EXIT_SOFTWARE, internal_error_line(exc, debug=debug)


def _signal_outcome(signum: int) -> tuple[int, str]:
    if signum == signal.SIGINT:
        return EXIT_INTERRUPTED, INTERRUPTED
    return EXIT_TERMINATED, TERMINATED


def _exit_at_once(signum: int, frame: FrameType | None) -> None:
    """After the work: a signal ends the process at once with its line and code (nothing is left
    to clean up; an exception now would surface in the interpreter's exit handlers)."""
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.flush()
    code, line = _signal_outcome(signum)
    _say(line)
    os._exit(code)


def exit_at_once_on_signals() -> None:
    """Once the work is done: SIGINT and SIGTERM end the process at once (line and exit code)
    instead of raising into the interpreter's exit handlers (main thread only)."""
    for signum in _SIGNALS:
        if signal.getsignal(signum) is _on_signal:
            signal.signal(signum, _exit_at_once)


def ignore_signals_at_exit() -> None:
    """The last exit handler (:func:`atexit.register` it first): SIGINT and SIGTERM ignored while
    the interpreter tears its modules down.

    The interpreter puts back the default of every signal that has a Python handler before it
    frees its modules (half a second with numpy, Pinocchio and numba loaded), so a SIGTERM then
    would kill the process without its line or its exit code; an ignored signal stays ignored.
    The work and the exit handlers are done by then: the run's exit code stands.
    """
    for signum in _SIGNALS:
        if signal.getsignal(signum) in (_on_signal, _exit_at_once):
            signal.signal(signum, signal.SIG_IGN)


__all__ = [
    "DEBUG_OPTION",
    "DEBUG_VARIABLE",
    "EXIT_INTERRUPTED",
    "EXIT_MEMORY",
    "EXIT_SOFTWARE",
    "EXIT_TERMINATED",
    "JSON_OPTION",
    "Terminated",
    "debug_option",
    "exit_at_once_on_signals",
    "ignore_signals_at_exit",
    "install_signal_handlers",
    "internal_error_line",
    "json_error",
    "json_option",
    "memory_error_line",
    "run_guarded",
    "say_json",
    "signal_exception",
    "signals_deferred",
    "signals_raise",
]
