"""The command line explains itself: the command list, help on every option, a description and
an example of every command (each example parses), JSON errors under ``--json``, serial words
for serial arms, the compiled solver's notice, and docs/cli.md generated from the parser.
"""

from __future__ import annotations

import argparse
import io
import json
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

import prru_pin.cli as cli
from prru_pin.cli import _parser, compile_notice, main

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
sys.path.insert(0, str(SCRIPTS))

import cli_reference  # noqa: E402

DOCS = Path(__file__).resolve().parents[1] / "docs"
COMMANDS = sorted(cli.command_summaries(_parser()))
NAMES = [name for name, _ in COMMANDS]


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(actions[0].choices) if actions else {}


def surface_problems(parser: argparse.ArgumentParser) -> list[str]:
    """Options without a help text, commands without a description or an example epilog."""
    problems = [
        f"{parser.prog}: {'/'.join(a.option_strings) or a.dest} has no help"
        for a in parser._actions
        if not a.help
    ]
    for name, command in _subcommands(parser).items():
        if not command.description:
            problems.append(f"{name} has no description")
        if not (command.epilog or "").startswith(f"example: prru-pin {name}"):
            problems.append(f"{name} has no example (epilog 'example: prru-pin {name} ...')")
        problems += surface_problems(command)
    return problems


def test_no_argument_lists_every_command_on_one_line_each(capsys):
    assert main([]) == 2  # a command line without its command is a usage error
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.splitlines()
    assert lines[0].startswith("usage: prru-pin") and lines[1] == "commands:"
    listed = [line.split()[0] for line in lines[2:]]
    assert sorted(listed) == NAMES and len(lines) == 2 + len(NAMES)


def test_version(capsys):
    from prru_pin._version import __version__

    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"prru-pin {__version__}\n"


def test_every_option_has_help_and_every_command_a_description_and_example():
    assert surface_problems(_parser()) == []


def test_the_surface_check_fails_on_a_missing_help_description_or_example():
    parser = argparse.ArgumentParser(prog="p")
    sub = parser.add_subparsers(dest="command", help="the command")
    bare = sub.add_parser("bare", help="one line")
    bare.add_argument("--quiet", action="store_true")
    good = sub.add_parser("good", description="does it", epilog="example: prru-pin good")
    good.add_argument("--loud", action="store_true", help="say it")
    assert surface_problems(parser) == [
        "bare has no description",
        "bare has no example (epilog 'example: prru-pin bare ...')",
        "p bare: --quiet has no help",
    ]


@pytest.mark.parametrize("name", NAMES, ids=NAMES)
def test_each_example_parses(name):
    command = _subcommands(_parser())[name]
    argv = shlex.split(command.epilog.removeprefix("example: "))
    assert argv[:2] == ["prru-pin", name]
    assert _parser().parse_args(argv[1:]).command == name


def _json_error(capsys, argv: list[str]) -> tuple[int, dict, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    return code, json.loads(out), err


def test_a_user_error_under_json_is_json_on_stdout_too(capsys):
    code, doc, err = _json_error(capsys, ["info", "--robot", "nope", "--json"])
    assert code == 2
    assert doc["error"]["code"] == 2 and doc["error"]["type"] == "UnknownNameError"
    assert doc["error"]["message"].startswith("unknown mechanism 'nope'; valid: 3-PRRU")
    assert err == f"prru-pin: error: {doc['error']['message']}\n"  # the same line on stderr


def test_a_bad_option_under_json_is_json_on_stdout_too(capsys):
    code, doc, err = _json_error(capsys, ["info", "--bogus", "--json"])
    assert code == 2
    assert doc == {
        "error": {"code": 2, "type": "ArgumentError", "message": "unrecognized arguments: --bogus"}
    }
    assert err == "prru-pin: error: unrecognized arguments: --bogus\n"


def test_an_internal_error_under_json_is_json_on_stdout_too(capsys, monkeypatch):
    def broken(args):
        raise RuntimeError("unforeseen")

    monkeypatch.delenv("PRRU_PIN_DEBUG", raising=False)
    monkeypatch.setattr(cli, "cmd_info", broken)
    code, doc, err = _json_error(capsys, ["info", "--json"])
    assert code == 70 and doc["error"]["type"] == "RuntimeError"
    assert doc["error"]["message"].startswith("internal error (a bug, please report it): ")
    assert "RuntimeError: unforeseen" in err


def test_without_json_an_error_leaves_stdout_empty(capsys):
    assert main(["info", "--robot", "nope"]) == 2
    assert capsys.readouterr().out == ""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["fk", "--robot", "UR5", "0", "0", "0", "0", "0", "0"], "tool pose in base:"),
        (["fk", "0", "0", "0"], "platform pose in base:"),
    ],
    ids=["serial-arm", "parallel-robot"],
)
def test_fk_names_the_moving_end_in_the_robot_s_words(capsys, argv, words):
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == words
    if "UR5" in argv:  # a serial chain has no loop: no closure residual either
        assert "platform" not in out and "closure residual" not in out


@pytest.mark.slow
def test_identifiability_of_a_serial_arm_never_says_platform(capsys):
    assert main(["identifiability", "--robot", "UR5", "--poses", "30"]) == 0
    out, err = capsys.readouterr()
    assert "identifiable: formula" in out and "platform" not in out + err


def test_docs_cli_md_is_the_parser_s_reference():
    text = (DOCS / "cli.md").read_text(encoding="utf-8")
    assert text == cli_reference.reference(_parser()), "run python scripts/cli_reference.py"
    for name in NAMES:
        assert f"## `prru-pin {name}`" in text


def test_docs_index_lists_the_cli_reference():
    assert "   cli\n" in (DOCS / "index.rst").read_text(encoding="utf-8")


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _fresh_function():
    """A numba function of this package that is not compiled yet (its module says prru_pin)."""
    import numba

    def probe(x):
        return x + 1.0

    probe.__module__ = "prru_pin._notice_probe"
    return numba.njit(cache=False)(probe)


def test_the_first_compilation_is_announced_with_its_seconds():
    stream = _Terminal()
    function = _fresh_function()
    with compile_notice(stream):
        assert function(1.0) == 2.0
        assert function(2.0) == 3.0  # compiled once: one notice
    first, done = stream.getvalue().splitlines()
    assert first.startswith("prru-pin: note: compiling the closure solver")
    seconds = float(done.removeprefix("prru-pin: note: the closure solver compiled in ")[:-2])
    assert 0.0 < seconds < 600.0  # a real duration, of any machine


def test_nothing_is_said_when_nothing_compiles_or_stderr_is_no_terminal():
    function = _fresh_function()
    function(0.0)  # compiled here, before the block
    quiet, log = _Terminal(), io.StringIO()
    with compile_notice(quiet):
        function(1.0)
    with compile_notice(log):
        _fresh_function()(1.0)  # compiles, but into a log
    assert quiet.getvalue() == "" and log.getvalue() == ""


# numba is imported inside the block, as the solver's first use imports it (kinematics imports
# the kernel lazily): the notice must be listening already
_LAZY_NUMBA = """
import io, sys
from prru_pin.cli._notices import compile_notice
class Terminal(io.StringIO):
    def isatty(self):
        return True
stream = Terminal()
assert "numba" not in sys.modules
with compile_notice(stream):
    import numba
    def probe(x):
        return x + 1.0
    probe.__module__ = "prru_pin._notice_probe"
    numba.njit(cache=False)(probe)(1.0)
print(len(stream.getvalue().splitlines()))
"""


@pytest.mark.slow
def test_the_notice_listens_before_numba_is_imported():
    proc = subprocess.run(
        [sys.executable, "-c", _LAZY_NUMBA], capture_output=True, text=True, timeout=300
    )
    assert proc.stdout.strip() == "2", proc.stderr[-2000:]
