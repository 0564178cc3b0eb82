"""Regenerate the figures the documentation quotes (``docs/_generated/``), each by its command.

Every figure the guide quotes from a run comes from one of these files, never from console text
pasted by hand; each file starts with the command that wrote it and the date, and the pages
include the files as they are. ``tests/test_docs.py`` reruns the demo (without its Monte Carlo
part) and checks the quoted tables against the fresh run, so they cannot go stale silently; the
timings cannot be checked that way (they move with the machine) and say so on their page.

Run from the repository root (each figure set alone, or all of them):

    .venv/bin/python scripts/docs_figures.py demo         # make demo's printout (~1 min)
    .venv/bin/python scripts/docs_figures.py benchmark    # make benchmark's printout (~1 min)
    .venv/bin/python scripts/docs_figures.py fk-profile   # where the FK time goes (~10 s)
    .venv/bin/python scripts/docs_figures.py scaling      # time and memory against rows (minutes)
    .venv/bin/python scripts/docs_figures.py layers       # the tier contract as a table (instant)
    .venv/bin/python scripts/docs_figures.py all

Every command runs with ``OPENBLAS_NUM_THREADS=1``, as ``make benchmark`` does. ``layers`` runs no
command: it renders ``[tool.prru_pin.layers]`` of pyproject.toml (the tier contract the architecture
test enforces), and ``tests/test_docs.py`` checks the rendered file is current.
"""

from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import tempfile
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser as a package
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "docs" / "_generated"


def _commands(work: Path) -> dict[str, tuple[list[str], str]]:
    """Figure set -> (command, file name); ``work`` holds outputs that are not figures."""
    python = sys.executable
    return {
        "demo": (
            [python, "-m", "prru_pin", "demo", "--out", str(work / "demo_out"), "--trials", "20"],
            "demo.md",
        ),
        "benchmark": ([python, "scripts/benchmark.py"], "benchmark.txt"),
        "fk-profile": ([python, "scripts/fk_profile.py"], "fk_profile.txt"),
        "scaling": ([python, "scripts/scaling.py"], "scaling.txt"),
    }


def _shown(command: list[str], work: Path) -> str:
    """The command as a user types it from the repository root (``work`` shown as ``.``)."""
    words = [".venv/bin/python" if word == sys.executable else word for word in command]
    words = [word.replace(f"{work}/", "") for word in words]
    return "OPENBLAS_NUM_THREADS=1 " + " ".join(words)


def _demo_text(stdout: str) -> str:
    """The demo's printout without its last lines (the output paths of this run's folder)."""
    return stdout.split("\noutputs: ")[0].rstrip() + "\n"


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


def regenerate(name: str) -> Path:
    """Run one figure set's command and write its file under ``docs/_generated/``.

    Args:
        name: one of ``demo``, ``benchmark``, ``fk-profile``, ``scaling``.

    Returns:
        The path written.
    """
    if name == "layers":
        path = GENERATED / "layers.md"
        header = "<!-- written by scripts/docs_figures.py layers from pyproject.toml -->"
        path.write_text(f"{header}\n{layers_table()}")
        return path
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        command, file_name = _commands(work)[name]
        shown = _shown(command, work)
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        done = subprocess.run(
            command, cwd=ROOT, env=env, capture_output=True, text=True, check=False
        )
    if done.returncode != 0:
        raise SystemExit(f"{shown} failed ({done.returncode}):\n{done.stderr}")
    text = _demo_text(done.stdout) if name == "demo" else done.stdout
    today = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d")
    if file_name.endswith(".md"):
        header = f"<!-- written by scripts/docs_figures.py {name} on {today}: {shown} -->"
    else:
        header = f"# written by scripts/docs_figures.py {name} on {today}: {shown}"
    GENERATED.mkdir(parents=True, exist_ok=True)
    path = GENERATED / file_name
    path.write_text(f"{header}\n{text}")
    return path


def main(argv: list[str] | None = None) -> None:
    """Regenerate the figure sets named on the command line."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    names = [*_commands(Path()), "layers", "all"]
    parser.add_argument("names", nargs="+", choices=names, help="figure sets to regenerate")
    args = parser.parse_args(argv)
    chosen = [n for n in names[:-1] if n in args.names or "all" in args.names]
    for name in chosen:
        print(f"wrote {regenerate(name).relative_to(ROOT)}")


if __name__ == "__main__":
    main()
