"""Tests of the documentation site (``docs/``, ``make docs``).

The site is built once per module, as ``make docs`` builds it (warnings are errors), from a copy of
``docs/`` and the Markdown files it includes, so that autosummary's generated pages land in a
temporary folder and not in the checkout. It needs the ``[docs]`` extra (Sphinx, myst-parser);
without it the tests skip, saying so.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import prru_pin

ROOT = Path(__file__).resolve().parents[1]
#: The guide's pages (Markdown), whose code blocks the tests run or check.
PAGES = sorted((ROOT / "docs").glob("*.md"))
#: The modules of the [docs] extra (the MathJax one is named with dashes, as Sphinx loads it).
DOCS_EXTRA = ("sphinx", "myst_parser", "sphinx-mathjax-offline")
#: Files outside docs/ that its pages include.
INCLUDED = ("README.md", "CONTRIBUTING.md", "CHANGELOG.md")
#: A cold build (every module imported, one page each) takes about 25 s on a quiet 2-core
#: machine; 600 s leaves room for a busy one.
BUILD_SECONDS = 600


def python_blocks(text: str) -> list[str]:
    """The ``python`` code blocks of a Markdown text that are code to run (not quoted source)."""
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def quoted_blocks(text: str) -> list[tuple[str, str]]:
    """``(path, source)`` of the blocks titled with a package path: quoted source, not run."""
    return re.findall(r'```python title="([^"]+)"\n(.*?)```', text, flags=re.S)


def run_block(code: str, path: Path) -> dict:
    """Execute one block in a fresh namespace and return the namespace."""
    namespace: dict = {}
    exec(compile(code, str(path), "exec"), namespace)
    return namespace


def cli_commands() -> set[str]:
    """The subcommands of ``prru-pin``, from its parser."""
    from prru_pin.cli import _parser

    sub = next(a for a in _parser()._actions if a.dest == "command")
    return set(sub.choices)


def _page_blocks() -> list:
    return [
        pytest.param(page, i, block, id=f"{page.stem}-{i}")
        for page in PAGES
        for i, block in enumerate(python_blocks(page.read_text()))
    ]


@pytest.mark.parametrize(("page", "index", "block"), _page_blocks())
def test_every_python_block_of_the_guide_runs(page, index, block, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # blocks may write files (calibrated.urdf) in the working folder
    namespace = run_block(block, page)
    # the claims the blocks' comments make (the rest of each block must simply run)
    if "minimal" in namespace:  # getting started: the 3-PRRU's 60, the 6-UPS's 66
        assert namespace["minimal"].n == 60
        assert namespace["result"].rms_position < 3e-5  # 10 um per axis: rms about 1e-5
        assert namespace["ups_minimal"].n == 66
    if "error" in namespace:  # extending: 44 unknowns, 10 held, ~3 um held-out height error
        result, error = namespace["result"], namespace["error"]
        assert (result.unknowns.n, len(result.unknowns.held)) == (44, 10)
        assert error.mean_position < 1e-5  # 10 um gauge noise, 150 heights


def test_the_guide_has_its_python_blocks():
    # getting started's usage, extending's gauge calibration: a page that lost one fails here
    counts = {page.stem: len(python_blocks(page.read_text())) for page in PAGES}
    assert counts["getting-started"] >= 1 and counts["extending"] >= 1


def test_quoted_source_is_the_package_source():
    import importlib
    import inspect

    quoted = [block for page in PAGES for block in quoted_blocks(page.read_text())]
    assert [path for path, _ in quoted] == ["prru_pin/gauge.py"]
    module = importlib.import_module("prru_pin.gauge")
    assert quoted[0][1] == inspect.getsource(module.HeightMeasurement)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.stem)
def test_guide_commands_are_subcommands_of_prru_pin(page):
    used = set(re.findall(r"^\s*prru-pin (\w[\w-]*)", page.read_text(), flags=re.M))
    assert used <= cli_commands(), used - cli_commands()


@pytest.fixture(scope="module")
def build(tmp_path_factory) -> subprocess.CompletedProcess[str]:
    """``sphinx-build -W`` (warnings are errors) of a copy of the sources into ``<tmp>/html``."""
    for module in DOCS_EXTRA:
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"{module} is not installed (the [docs] extra: make docs)")
    work = tmp_path_factory.mktemp("docs")
    shutil.copytree(ROOT / "docs", work / "docs", ignore=shutil.ignore_patterns("_build", "api"))
    for name in INCLUDED:
        shutil.copy2(ROOT / name, work / name)
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html"]
    return subprocess.run(
        [*command, str(work / "docs"), str(work / "html")],
        capture_output=True,
        text=True,
        timeout=BUILD_SECONDS,
        check=False,
    )


@pytest.fixture(scope="module")
def site(build) -> Path:
    """The built HTML site."""
    return Path(build.args[-1])


def test_the_build_passes_with_warnings_as_errors(build):
    # -q prints only warnings (each one an error under -W): nothing at all is printed
    assert (build.returncode, build.stderr) == (0, "")


@pytest.mark.parametrize(
    "page",
    [
        "index.html",
        "getting-started.html",
        "conventions.html",
        "theory.html",
        "mechanisms.html",
        "calibration.html",
        "real-data.html",
        "reports.html",
        "benchmarks.html",
        "architecture.html",
        "extending.html",
        "api.html",
        "contributing.html",
        "changelog.html",
        "api/prru_pin.html",
        "api/prru_pin.kinematics.html",
        "api/prru_pin.calibration.html",
        "api/prru_pin.calibration.identify.html",
    ],
    ids=lambda p: p.removesuffix(".html"),
)
def test_pages_exist(site, page):
    assert (site / page).is_file()


def test_every_public_module_has_a_page(site):
    package = Path(prru_pin.__file__).parent
    modules = {
        ".".join(("prru_pin", *p.relative_to(package).with_suffix("").parts))
        for p in package.rglob("*.py")
        if not any(part.startswith("_") for part in p.relative_to(package).parts)
    }
    missing = sorted(m for m in modules if not (site / "api" / f"{m}.html").is_file())
    assert missing == []


def test_docstring_math_is_rendered(site):
    # closures.Closure6D's docstring: ``.. math:: r = \log_6(^aM_b) ...`` becomes a MathJax block
    html = (site / "api" / "prru_pin.closures.html").read_text(encoding="utf-8")
    blocks = re.findall(r'<div class="math[^"]*">(.*?)</div>', html, flags=re.S)
    assert any(r"\log_6" in block for block in blocks)
    # typeset by the MathJax shipped in the site, not one read from the network
    assert 'src="../_static/mathjax/tex-chtml.js"' in html
    assert (site / "_static" / "mathjax" / "tex-chtml.js").is_file()


def test_docstring_cross_references_are_links(site):
    # zoo's module docstring names :func:`prru_pin.identifiability.minimal_parameters`
    html = (site / "api" / "prru_pin.zoo.html").read_text(encoding="utf-8")
    assert (
        'href="prru_pin.identifiability.html#prru_pin.identifiability.minimal_parameters"' in html
    )


def test_google_style_sections_are_fields(site):
    # napoleon turns "Args:" / "Returns:" into field lists, never literal section headers
    html = (site / "api" / "prru_pin.kinematics.html").read_text(encoding="utf-8")
    assert re.search(r"<dt[^>]*>Parameters", html)
    assert "Args:" not in html


def test_the_pages_hold_the_guide(site):
    html = (site / "mechanisms.html").read_text(encoding="utf-8")
    assert "Mechanism library" in html and "The zoo" in html
    assert "HeightMeasurement" in (site / "extending.html").read_text(encoding="utf-8")


def test_the_layer_table_is_the_contract():
    """docs/_generated/layers.md is the rendering of pyproject's [tool.prru_pin.layers] as it is."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "docs_figures", ROOT / "scripts" / "docs_figures.py"
    )
    assert spec and spec.loader
    figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figures)
    written = (ROOT / "docs" / "_generated" / "layers.md").read_text()
    assert written.split("\n", 1)[1] == figures.layers_table()


#: The demo's tables as the docs quote them (``scripts/docs_figures.py demo``).
DEMO_FIGURES = ROOT / "docs" / "_generated" / "demo.md"
#: A rerun on another machine or BLAS differs in the last printed digit at most (the fits stop
#: at 1e-10 relative); 2 % plus 2 units of the last printed digit leaves room for that and still
#: fails on any real change of a figure (a stale row differs by 10 % or more).
DEMO_RTOL = 0.02


def _table_rows(text: str, title: str) -> dict[str, list[float]]:
    """The rows ``| name | numbers |`` of the Markdown table after the line starting ``title``."""
    block = text.split(title, 1)[1].split("\n\n", 2)[1]
    rows = {}
    for line in block.splitlines()[2:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = [float("nan") if c == "-" else float(c) for c in cells[1:]]
    return rows


@pytest.fixture(scope="module")
def demo_text(demo_run) -> str:
    """The demo's printout at its default sizes, without the Monte Carlo part (the session's
    ``prru-pin demo --trials 0``)."""
    assert demo_run.rc == 0, demo_run.err
    return demo_run.out


@pytest.mark.parametrize(
    "title", ["Held-out poses", "Compensation on the true robot"], ids=["held-out", "compensation"]
)
def test_the_quoted_demo_tables_are_this_code_s(demo_text, title):
    quoted = _table_rows(DEMO_FIGURES.read_text(), title)
    fresh = _table_rows(demo_text, title)
    assert quoted.keys() == fresh.keys()
    for model, numbers in quoted.items():
        last_digit = 1e-4 if title == "Held-out poses" else 1e-2  # the tables' printed precision
        assert np.allclose(
            numbers, fresh[model], rtol=DEMO_RTOL, atol=2 * last_digit, equal_nan=True
        ), (model, numbers, fresh[model])


def test_the_quoted_demo_unknowns_are_this_code_s(demo_text):
    pattern = r"CMC: (\d+) unknowns, .*; conventional: (\d+) unknowns"
    quoted = re.search(pattern, DEMO_FIGURES.read_text())
    fresh = re.search(pattern, demo_text)
    assert quoted and fresh and quoted.groups() == fresh.groups()


@pytest.mark.parametrize(
    "page", [*PAGES, ROOT / "README.md", ROOT / "CONTRIBUTING.md"], ids=lambda p: p.name
)
def test_named_source_files_exist(page):
    """Every ``prru_pin/...py`` path a page names is a file of the tree (modules move: issue 19)."""
    named = set(re.findall(r"prru_pin/[a-z_/]+\.py", page.read_text()))
    assert sorted(p for p in named if not (ROOT / p).is_file()) == []
