"""The console entry point ``prru-pin``: the signal handlers first, the BLAS threads, then the CLI.

Importing this module imports nothing heavy (no numpy, no Pinocchio: the package's
``__init__`` is lazy), so SIGINT and SIGTERM are handled from the first milliseconds on: Ctrl-C
during the second that numpy, Pinocchio and the compiled solver take to load ends with
``prru-pin: interrupted`` and exit 130, SIGTERM with ``prru-pin: terminated`` and exit 143,
neither with a traceback. The exit codes are listed in :mod:`prru_pin._boundary`.

BLAS threads. numpy's BLAS (OpenBLAS, MKL, or either on OpenMP) starts a pool of one thread per
core when it loads. The products of a calibration are small (tens of columns), so those threads
mostly wait on each other, and a machine running several processes (``--workers``, a fleet, a
test suite) oversubscribes its cores: a quiet machine ran the zoo subset 4 times faster with one
thread per process, a busy one 100 times. :func:`limit_blas_threads` therefore sets one thread
per process before numpy is imported, unless asked otherwise: ``--threads N`` (before the
command) sets N, and a user's own ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` or
``MKL_NUM_THREADS`` set beforehand is left as it is. The worker processes inherit the setting.
"""

from __future__ import annotations

import atexit
import os
import sys
from collections.abc import MutableMapping, Sequence

from ._boundary import (
    debug_option,
    ignore_signals_at_exit,
    install_signal_handlers,
    json_option,
    run_guarded,
)

#: The variables the BLAS libraries read their thread count from when they load: OpenBLAS's,
#: OpenMP's (numpy's OpenBLAS or MKL built on OpenMP; OpenBLAS also falls back to it) and MKL's.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: The global option (before the command) that sets the BLAS threads of each process.
THREADS_OPTION = "--threads"


def threads_option(argv: Sequence[str]) -> int | None:
    """The BLAS threads asked for on a command line: ``--threads N`` or ``--threads=N`` before
    the command.

    Args:
        argv: the arguments after the program name.

    Returns:
        N, or None when the option is not given before the command or its value is not a
        positive integer (the parser then refuses it with its own line).
    """
    args = list(argv)
    for k, arg in enumerate(args):
        if not arg.startswith("-"):
            return None  # the command: what follows are its own options
        if arg == THREADS_OPTION:
            value = args[k + 1] if k + 1 < len(args) else ""
        elif arg.startswith(THREADS_OPTION + "="):
            value = arg.partition("=")[2]
        else:
            continue
        return int(value) if value.isdigit() and int(value) >= 1 else None
    return None


def limit_blas_threads(
    argv: Sequence[str], environ: MutableMapping[str, str] | None = None
) -> None:
    """Set the BLAS threads of this process and its children; before numpy is imported.

    Args:
        argv: the arguments after the program name (``--threads N`` before the command).
        environ: the environment to set (default ``os.environ``).

    ``--threads N`` sets every variable of :data:`THREAD_VARIABLES` to N; without it, a variable
    the user set (to anything but empty) leaves them all as they are; else all are set to 1.
    """
    environ = os.environ if environ is None else environ
    threads = threads_option(argv)
    if threads is None and any(environ.get(name) for name in THREAD_VARIABLES):
        return  # the user's own setting
    for name in THREAD_VARIABLES:
        environ[name] = str(threads or 1)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``prru-pin`` with the signal handlers installed before any heavy import.

    Args:
        argv: the arguments after the program name (default ``sys.argv[1:]``); a leading
            ``--debug`` prints the traceback of an internal error; ``--threads N`` before the
            command sets the BLAS threads (:func:`limit_blas_threads`).

    Returns:
        The exit code (the table in :mod:`prru_pin._boundary`). A signal received after the
        work ends the process at once with its line and code; one received while the
        interpreter frees its modules, after its exit handlers, is ignored (the code stands).
    """
    atexit.register(ignore_signals_at_exit)  # first registered, so the last to run
    install_signal_handlers()
    args = sys.argv[1:] if argv is None else list(argv)
    limit_blas_threads(debug_option(args)[0])

    def command() -> int:
        from .cli import main as cli_main  # the heavy imports, inside the boundary

        return cli_main(args)

    return run_guarded(
        command, debug=debug_option(args)[1], last=True, json_errors=json_option(args)
    )


if __name__ == "__main__":
    sys.exit(main())
