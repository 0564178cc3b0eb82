"""Regenerate the figures the documentation quotes (``docs/_generated/``), each by its command.

Every figure the guide quotes from a run comes from one of these files, never from console text
pasted by hand; each file starts with the command that wrote it and the date, and the pages
include the files as they are. ``tests/test_docs.py`` recomputes what each file quotes and
compares: counts and ranks exactly, fitted figures within a stated tolerance, so they cannot go
stale silently; the timings cannot be checked that way (they move with the machine) and say so on
their page. A table the suite computes anyway is checked by the test that computes it: the zoo's
in ``tests/test_zoo.py`` and ``tests/test_thirdparty.py`` (hence the zoo's protocol here is their
fixtures', :data:`ZOO_PROTOCOL`), the real robots' in ``tests/test_real_data.py``; the
comparisons are ``tests/_figures.py``.

Run from the repository root (each figure set alone, or all of them):

    .venv/bin/python scripts/docs_figures.py demo             # make demo's printout (~1 min)
    .venv/bin/python scripts/docs_figures.py benchmark        # make benchmark's printout (~1 min)
    .venv/bin/python scripts/docs_figures.py fk-profile       # where the FK time goes (~10 s)
    .venv/bin/python scripts/docs_figures.py scaling          # time, memory against rows (minutes)
    .venv/bin/python scripts/docs_figures.py zoo              # prru-pin zoo (~1 min)
    .venv/bin/python scripts/docs_figures.py zoo-thirdparty   # the zoo's third-party rows (~1 min)
    .venv/bin/python scripts/docs_figures.py real-robots      # scripts/real_robots.py (minutes)
    .venv/bin/python scripts/docs_figures.py real-data        # scripts/real_data.py (~1 min)
    .venv/bin/python scripts/docs_figures.py identifiability  # theory's printouts (~10 s)
    .venv/bin/python scripts/docs_figures.py error-models     # counts of two error models (~30 s)
    .venv/bin/python scripts/docs_figures.py layers           # the tier contract (instant)
    .venv/bin/python scripts/docs_figures.py all

Every command runs with ``OPENBLAS_NUM_THREADS=1``, as ``make benchmark`` does. A figure set may
hold several commands (``identifiability``: each printout under its ``$ command`` line) and may
keep only some rows of a wide table (an excerpt, said on its command line); a zoo exits 3 when a
row misses a target or its counts disagree (the third-party one by design), which its file
records. ``layers`` runs no
command: it renders ``[tool.prru_pin.layers]`` of pyproject.toml (the tier contract the
architecture test enforces), and ``tests/test_docs.py`` checks the rendered file is current.
"""

from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser as a package
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "docs" / "_generated"
#: Stands for a run's scratch folder in a command (outputs that are not figures go there).
WORK = "{work}"
#: The zoo's calibration protocol in the docs: the one of the suite's zoo fixtures
#: (tests/test_zoo.py, tests/test_thirdparty.py: 100 training poses, 30 held out, 2 true robots),
#: so that the tests that compute the rows anyway check the whole quoted tables.
ZOO_PROTOCOL = ("--poses", "100", "--test-poses", "30", "--trials", "2")


@dataclass(frozen=True)
class Run:
    """One command of a figure set.

    Attributes:
        args: the command line after the interpreter (``-m prru_pin ...`` or a script).
        keep: for an excerpt, the first-cell prefixes of the table rows kept (none if empty);
            None keeps the whole printout.
        note: what the excerpt leaves out, shown after the command.
        exit_codes: the exit statuses that are the command's expected outcome.
    """

    args: tuple[str, ...]
    keep: tuple[str, ...] | None = None
    note: str = ""
    exit_codes: tuple[int, ...] = (0,)


@dataclass(frozen=True)
class FigureSet:
    """A file of ``docs/_generated/`` and the runs that write it.

    Attributes:
        file_name: the file written (``.md``: included as Markdown; otherwise as text).
        runs: the commands, in order; with more than one, each printout follows its
            ``$ command`` line.
        render: the printout as the file holds it (the output of one run).
    """

    file_name: str
    runs: tuple[Run, ...]
    render: Callable[[str], str] = field(default=lambda text: text)


def _demo_text(stdout: str) -> str:
    """The demo's printout without its last lines (the output paths of this run's folder)."""
    return stdout.split("\noutputs: ")[0].rstrip() + "\n"


def markdown_with_text(stdout: str) -> str:
    """A printout holding Markdown tables as Markdown: the table lines as they are, every other
    run of lines in a ``text`` block (so the fixed-width tables around them keep their columns).
    """
    groups: list[tuple[bool, list[str]]] = []
    for line in stdout.rstrip("\n").splitlines():
        table = line.startswith("|")
        if not groups or groups[-1][0] != table:
            groups.append((table, []))
        groups[-1][1].append(line)
    parts = [
        "\n".join(lines) if table else "```text\n" + "\n".join(lines) + "\n```"
        for table, lines in groups
    ]
    return "\n\n".join(parts) + "\n"


def excerpt(stdout: str, keep: tuple[str, ...] | None) -> str:
    """The printout with only the table rows whose first cell starts with one of ``keep``.

    A table is a header line, a line of dashes and its rows up to the next blank line; lines
    outside the tables are kept. With ``keep`` None the printout is returned as it is; with no
    prefix the tables are left out whole (their header and the blank line after them too).
    """
    if keep is None:
        return stdout
    out: list[str] = []
    in_table = False
    for line in stdout.splitlines():
        if in_table and not line.strip():
            in_table = False
            if not keep:
                continue
        elif line.startswith("---") and out:
            in_table = True
            if not keep:
                out.pop()  # the header
                continue
        elif in_table and not line.startswith(keep):
            continue
        out.append(line)
    return "\n".join(out) + "\n"


def figure_sets() -> dict[str, FigureSet]:
    """Figure set name -> what it writes and by which commands."""
    cli = ("-m", "prru_pin")
    ident = (*cli, "identifiability")
    # a reflector point on the 3-PRRU's platform, and on the 3-RUU's (the theory page's)
    prru_point = ("--measure", "position", "--reflector", "0.12", "0.05", "0.03")
    ruu_point = ("--measure", "position", "--reflector", "0.05", "0.02", "0.03")
    return {
        "demo": FigureSet(
            "demo.md",
            (Run((*cli, "demo", "--out", f"{WORK}/demo_out", "--trials", "20")),),
            _demo_text,
        ),
        "benchmark": FigureSet("benchmark.txt", (Run(("scripts/benchmark.py",)),)),
        "fk-profile": FigureSet("fk_profile.txt", (Run(("scripts/fk_profile.py",)),)),
        "scaling": FigureSet("scaling.txt", (Run(("scripts/scaling.py",)),)),
        # exit 3: rows that miss a target or whose counts disagree, as the page says (the
        # warnings go to stderr)
        "zoo": FigureSet("zoo.txt", (Run((*cli, "zoo", *ZOO_PROTOCOL), exit_codes=(0, 3)),)),
        "zoo-thirdparty": FigureSet(
            "zoo_thirdparty.txt",
            # the reference alone, then every third-party row (the order of --thirdparty)
            (
                Run(
                    (*cli, "zoo", "--robots", "3-PRRU", "--thirdparty", *ZOO_PROTOCOL),
                    exit_codes=(0, 3),
                ),
            ),
        ),
        "real-robots": FigureSet(
            "real_robots.md",
            (Run(("scripts/real_robots.py", "--split", "all", "--markdown")),),
            markdown_with_text,
        ),
        "real-data": FigureSet("real_data.txt", (Run(("scripts/real_data.py",)),)),
        "identifiability": FigureSet(
            "identifiability.txt",
            (
                Run(
                    (*ident, "--poses", "60"),
                    keep=("limb1_", "platform"),
                    note="limbs 2 and 3 left out: as limb 1",
                ),
                Run(
                    (*ident, "--poses", "60", *prru_point),
                    keep=("platform",),
                    note="the limbs left out: as for pose",
                ),
                Run(
                    (*ident, "--poses", "40", "--robot", "6-UPS"),
                    keep=("leg2_", "platform_anchor3"),
                    note="leg 2 and its anchor only: the others alike",
                ),
                Run(
                    (*ident, "--robot", "3-RUU", "--poses", "30", *ruu_point),
                    keep=(),
                    note="the table left out",
                    exit_codes=(3,),  # the architecture: the derivation over-counts
                ),
            ),
        ),
        "error-models": FigureSet(
            "error_models.txt",
            tuple(
                Run(
                    (*ident, "--urdf", f"tests/data/spherical/{urdf}", "--poses", "30", *mode),
                    keep=(),
                    note="the table left out",
                    exit_codes=(0, 3),  # 3: the derivation and the numerical rank disagree
                )
                for urdf in ("spherical_3rrr_hinge.urdf", "coaxial_rings.urdf", "fivebar_ball.urdf")
                for mode in (("--admissible", "components"), ("--admissible", "auto"))
            ),
        ),
    }


def shown(run: Run) -> str:
    """The command as a user types it from the repository root."""
    words = [word.replace(f"{WORK}/", "") for word in run.args]
    if words[:2] == ["-m", "prru_pin"]:
        words = ["prru-pin", *words[2:]]
    else:
        words = [".venv/bin/python", *words]
    return "OPENBLAS_NUM_THREADS=1 " + " ".join(words)


def layers_table(pyproject: Path = ROOT / "pyproject.toml") -> str:
    """The tier contract as a Markdown table: one row per layer, modules grouped by subpackage.

    Args:
        pyproject: the file holding ``[tool.prru_pin.layers]``.

    Returns:
        The table, one line per layer, lowest first.
    """
    layers = tomllib.loads(pyproject.read_text())["tool"]["prru_pin"]["layers"]
    by_layer: dict[float, list[str]] = {}
    for module, layer in layers.items():
        by_layer.setdefault(float(layer), []).append(module)
    lines = ["| layer | modules |", "|---|---|"]
    for layer in sorted(by_layer):
        groups: dict[str, list[str]] = {}
        for module in by_layer[layer]:
            package, _, name = module.rpartition(".")
            if any(other.startswith(f"{module}.") for other in layers):
                package, name = module, "__init__"  # a subpackage's own __init__
            groups.setdefault(package, []).append(name)
        cells = [
            ", ".join(f"`{n}`" for n in names)
            if not package
            else f"`{package.replace('.', '/')}/`: " + ", ".join(f"`{n}`" for n in names)
            for package, names in groups.items()
        ]
        lines.append(f"| {layer:g} | {'; '.join(cells)} |")
    return "\n".join(lines) + "\n"


def _printout(run: Run, work: Path) -> tuple[str, int]:
    """(stdout, exit status) of one run, from the repository root, with one BLAS thread."""
    command = [sys.executable, *(word.replace(WORK, str(work)) for word in run.args)]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    if done.returncode not in run.exit_codes:
        raise SystemExit(f"{shown(run)} failed ({done.returncode}):\n{done.stderr}")
    return done.stdout, done.returncode


def _command_line(run: Run, status: int) -> str:
    """The command, the exit status when it is not 0, and what an excerpt leaves out."""
    line = shown(run) + (f"   # exit {status}" if status else "")
    return line + (f"   ({run.note})" if run.note else "")


def regenerate(name: str) -> Path:
    """Run one figure set's commands and write its file under ``docs/_generated/``.

    Args:
        name: a key of :func:`figure_sets`, or ``layers``.

    Returns:
        The path written.
    """
    if name == "layers":
        path = GENERATED / "layers.md"
        header = "<!-- written by scripts/docs_figures.py layers from pyproject.toml -->"
        path.write_text(f"{header}\n{layers_table()}")
        return path
    figures = figure_sets()[name]
    printouts = []
    with tempfile.TemporaryDirectory() as tmp:
        for run in figures.runs:
            stdout, status = _printout(run, Path(tmp))
            printouts.append((run, status, figures.render(excerpt(stdout, run.keep))))
    today = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
    if len(printouts) == 1:
        ((run, status, text),) = printouts
        what = f"{name} on {today}: {_command_line(run, status)}"
    else:  # each printout under its command line
        what = f"{name} on {today}"
        text = "\n".join(f"$ {_command_line(r, s)}\n{t}" for r, s, t in printouts)
    if figures.file_name.endswith(".md"):
        header = f"<!-- written by scripts/docs_figures.py {what} -->"
    else:
        header = f"# written by scripts/docs_figures.py {what}"
    GENERATED.mkdir(parents=True, exist_ok=True)
    path = GENERATED / figures.file_name
    path.write_text(f"{header}\n{text}")
    return path


def main(argv: list[str] | None = None) -> None:
    """Regenerate the figure sets named on the command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    names = [*figure_sets(), "layers", "all"]
    parser.add_argument("names", nargs="+", choices=names, help="figure sets to regenerate")
    args = parser.parse_args(argv)
    chosen = [n for n in names[:-1] if n in args.names or "all" in args.names]
    for name in chosen:
        print(f"wrote {regenerate(name).relative_to(ROOT)}")


if __name__ == "__main__":
    main()
