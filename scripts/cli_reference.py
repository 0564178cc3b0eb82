"""Write docs/cli.md, the command-line reference, from the parser of ``prru-pin``.

Every command with its description, its options (flags, value, help with the defaults filled
in) and its example, in the order of ``prru-pin --help``; the global options first. The file is
generated, never edited: ``tests/test_cli_surface.py`` regenerates it in memory and compares.

Usage: ``python scripts/cli_reference.py [--out docs/cli.md]`` (the default path is the
repository's); ``--check`` exits with 1 when the file differs from what the parser gives.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "docs" / "cli.md"

HEADER = """\
# Command-line reference

Generated from the parser by `scripts/cli_reference.py`; do not edit. `prru-pin COMMAND --help`
prints the same for one command. `prru-pin` alone lists the commands on stderr and exits with 2;
the exit codes are listed in `prru_pin._boundary`.
"""


def _markdown(text: str) -> str:
    """Help text as Markdown: angle brackets and stars escaped (``<ik_task>`` is no HTML tag)."""
    return re.sub(r"([<>*\\])", r"\\\1", " ".join(text.split()))


def _help(action: argparse.Action) -> str:
    """An option's help with ``%(default)s`` and the other fields filled in, as argparse does."""
    params = {k: v for k, v in vars(action).items() if v is not argparse.SUPPRESS}
    if params.get("choices") is not None:
        params["choices"] = ", ".join(map(str, params["choices"]))
    return (action.help or "") % params


def _flags(action: argparse.Action) -> str:
    """``--poses POSES`` / ``file`` / ``--reflector X Y Z``: the option as it is typed."""
    if not action.option_strings:
        return str(action.metavar or action.dest)
    if action.nargs == 0:
        return ", ".join(action.option_strings)
    metavar = action.metavar or (
        "{" + ",".join(map(str, action.choices)) + "}" if action.choices else action.dest.upper()
    )
    value = " ".join(metavar) if isinstance(metavar, tuple) else str(metavar)
    return ", ".join(f"{flag} {value}" for flag in action.option_strings)


def _options(parser: argparse.ArgumentParser) -> list[str]:
    lines = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) or action.help is argparse.SUPPRESS:
            continue
        lines.append(f"- `{_flags(action)}`: {_markdown(_help(action))}")
    return lines


def _commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def reference(parser: argparse.ArgumentParser) -> str:
    """The Markdown reference of a parser and its commands.

    Args:
        parser: the parser of ``prru-pin`` (:func:`prru_pin.cli._parser`).

    Returns:
        The text of docs/cli.md.
    """
    blocks = [HEADER, "## Global options", "", *_options(parser)]
    for name, command in _commands(parser).items():
        blocks += ["", f"## `prru-pin {name}`", "", _markdown(command.description or "")]
        blocks += ["", "```console", (command.epilog or "").removeprefix("example: "), "```", ""]
        blocks += _options(command)
    return "\n".join(blocks) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Write (or ``--check``) the reference; returns the exit code."""
    cli = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    cli.add_argument("--out", type=Path, default=OUT, help="file to write (default docs/cli.md)")
    cli.add_argument("--check", action="store_true", help="compare instead of writing")
    args = cli.parse_args(argv)
    from prru_pin.cli import _parser

    text = reference(_parser())
    if args.check:
        same = args.out.is_file() and args.out.read_text(encoding="utf-8") == text
        print(f"{args.out}: {'up to date' if same else 'stale: run scripts/cli_reference.py'}")
        return 0 if same else 1
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
