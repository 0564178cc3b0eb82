"""Command-line interface ``prru-pin``.

Every subcommand takes ``--urdf PATH`` (URDF, xacro or SDF; default: the shipped 3-PRRU) or
``--robot NAME`` (the mechanism library), and most take ``--json`` for
machine-readable output. Errors of the package, bad arguments included, end the program with exit
code 2 and one line on stderr (``prru-pin: error: ...``), never a traceback; under ``--json`` the
same failure is also one JSON document on stdout (``{"error": {"code", "type", "message"}}``).
Ctrl-C ends it with exit code 130 and ``prru-pin: interrupted``. ``prru-pin`` with no argument
lists the commands, one line each, on stderr and exits with 2 (a command line without its
command is a usage error, as for argparse and grep); ``prru-pin --help`` prints the same on
stdout and exits with 0.

Inputs that can never hurt: every numeric argument is checked when it is parsed (finite, in its
range); every file a command reads must be a regular file; the outputs of a command are written
all or nothing through :func:`prru_pin.outputs.write_outputs`, which never replaces an input, a
folder or a device, and never writes one path twice.

The package holds one private module per command group behind this curated namespace:
``_model_cmds`` (info, fk, ik, identifiability, zoo), ``_calibrate`` (calibrate, demo), ``_data``
(simulate, validate, import-bag, import-c3d), ``_export`` (export, report), ``_studies``
(montecarlo, calibrate-many); ``_commands`` builds the argparse tree, ``_options`` holds its
argument types and shared options, ``_inputs`` reads the robot and the measurement files,
``_render`` the text tables and lines, ``_notices`` the compiled solver's notice. A command runs
as ``cmd_<name>`` looked up in this namespace when it is called.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence

from ..exceptions import OutputExistsError, PrruError
from ._calibrate import (
    EXIT_IMPLAUSIBLE_FIT,
    MAX_NOISE_ESTIMATE,
    MAX_REDUCED_CHI_SQUARE,
    MIN_TRAVEL,
    cmd_calibrate,
    cmd_demo,
)
from ._commands import build_parser as _parser
from ._commands import command_summaries
from ._data import cmd_import_bag, cmd_import_c3d, cmd_simulate, cmd_validate
from ._export import cmd_export, cmd_report
from ._inputs import MAX_COORDINATE, MAX_POSES, MAX_STD_ANGLE, MAX_STD_LENGTH, MAX_TRIALS
from ._model_cmds import (
    EXIT_DISAGREE,
    cmd_fk,
    cmd_identifiability,
    cmd_ik,
    cmd_info,
    cmd_zoo,
)
from ._notices import compile_notice
from ._options import UsageError

# the tables' renderers, which the tests of validate and of marker sets read
from ._render import error_table as _error_table  # noqa: F401
from ._render import noise_text as _noise_text  # noqa: F401
from ._render import one_line
from ._studies import MAX_WORKERS, cmd_calibrate_many, cmd_montecarlo

#: Exit code of a usage error: a bad option, or no command at all.
EXIT_USAGE = 2


def _error(exc: BaseException, line: str, json_errors: bool) -> int:
    """The one line of a failure on stderr (and its JSON on stdout under ``--json``); exit 2."""
    from .._boundary import say_json

    line = f"prru-pin: error: {one_line(line)}"
    print(line, file=sys.stderr)
    if json_errors:
        say_json(EXIT_USAGE, type(exc).__name__, line)
    return EXIT_USAGE


def _command(name: str) -> Callable[[argparse.Namespace], int]:
    # read from this namespace when called, so that a command replaced here (a test's
    # monkeypatch, a program that wraps one) is the one that runs
    return globals()["cmd_" + name.replace("-", "_")]


def _run(args: argparse.Namespace, json_errors: bool) -> int:
    """The subcommand, its errors turned into one line on stderr and exit code 2."""
    try:
        with compile_notice():
            return _command(args.command)(args)
    except OutputExistsError as exc:  # its message names the Python keyword force=True
        return _error(exc, f"{exc.path} exists; pass --force to overwrite it", json_errors)
    except BrokenPipeError:  # the reader of stdout went away (prru-pin ... | head)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error at exit
        return 1
    except (PrruError, OSError) as exc:  # OSError: paths the package did not anticipate
        return _error(exc, str(exc), json_errors)
    except ValueError as exc:  # a failure the checks did not foresee (LinAlgError, ...)
        return _error(exc, f"{type(exc).__name__}: {exc}", json_errors)


def _listing() -> int:
    """``prru-pin`` alone: the commands, one line each, on stderr; a usage error (exit 2)."""
    summaries = command_summaries(_parser())
    width = max(len(name) for name, _ in summaries) + 2
    lines = [
        "usage: prru-pin [--debug] [--threads N] COMMAND [options]   (prru-pin --help, "
        "prru-pin COMMAND --help)",
        "commands:",
        *(f"  {name.ljust(width)}{summary}" for name, summary in summaries),
    ]
    print("\n".join(lines), file=sys.stderr)
    return EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    """The CLI; returns the exit code (the table in :mod:`prru_pin._boundary`).

    0 on success (``--help`` included); 2 on a package error or a bad argument (one line
    ``prru-pin: error: ...`` on stderr; under ``--json`` also ``{"error": {...}}`` on stdout) and
    with no argument at all (the command list on stderr); 1 when stdout is closed early; 130 on
    Ctrl-C (``prru-pin: interrupted``), 143 on SIGTERM (``prru-pin: terminated``) when the
    handlers of :mod:`prru_pin._entry` (the console script) are installed; 70 on an exception
    that no check anticipated (one line saying it is a bug; its traceback under a leading
    ``--debug`` or ``PRRU_PIN_DEBUG=1``), 71 out of memory. Argparse's exits are returned too,
    not raised.

    Args:
        argv: the arguments after the program name (default ``sys.argv[1:]``).

    Returns:
        The exit code.
    """
    from .._boundary import debug_option, json_option, run_guarded, say_json  # stdlib only

    args, debug = debug_option(sys.argv[1:] if argv is None else argv)
    json_errors = json_option(args)

    def command() -> int:
        if not args:
            return _listing()
        try:
            parsed = _parser().parse_args(args)
        except UsageError as exc:  # a bad argument: its line already printed
            if json_errors:
                say_json(EXIT_USAGE, "ArgumentError", exc.line)
            return EXIT_USAGE
        except SystemExit as exc:  # --help, --version (0)
            return exc.code if isinstance(exc.code, int) else EXIT_USAGE
        return _run(parsed, json_errors)

    return run_guarded(command, debug=debug, json_errors=json_errors)


__all__ = [
    "EXIT_DISAGREE",
    "EXIT_IMPLAUSIBLE_FIT",
    "EXIT_USAGE",
    "MAX_COORDINATE",
    "MAX_NOISE_ESTIMATE",
    "MAX_POSES",
    "MAX_REDUCED_CHI_SQUARE",
    "MAX_STD_ANGLE",
    "MAX_STD_LENGTH",
    "MAX_TRIALS",
    "MAX_WORKERS",
    "MIN_TRAVEL",
    "cmd_calibrate",
    "cmd_calibrate_many",
    "cmd_demo",
    "cmd_export",
    "cmd_fk",
    "cmd_identifiability",
    "cmd_ik",
    "cmd_import_bag",
    "cmd_import_c3d",
    "cmd_info",
    "cmd_montecarlo",
    "cmd_report",
    "cmd_simulate",
    "cmd_validate",
    "cmd_zoo",
    "command_summaries",
    "compile_notice",
    "main",
]
