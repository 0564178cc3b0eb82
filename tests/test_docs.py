"""Tests of the documentation site (``docs/``, ``make docs``).

The site is built once per module, as ``make docs`` builds it (warnings are errors), from a copy of
``docs/`` and the Markdown files it includes, so that autosummary's generated pages land in a
temporary folder and not in the checkout. It needs the ``[docs]`` extra (Sphinx, myst-parser);
without it the tests skip, saying so.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from _figures import (
    GENERATED,
    body,
    close,
    same_figures,
    same_lines,
    script,
    text_tables,
)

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


@pytest.fixture(scope="module")
def figures():
    """``scripts/docs_figures.py``."""
    return script("docs_figures")


def test_the_layer_table_is_the_contract(figures):
    """docs/_generated/layers.md is the rendering of pyproject's [tool.prru_pin.layers] as it is."""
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


# ------------------------------------------------------------------ every quoted figure generated
# The whole zoo, third-party and real-robots tables are checked where the suite computes them
# anyway, whole (tests/test_zoo.py, test_thirdparty.py, test_real_data.py: the comparisons of
# tests/_figures.py); here the printouts nothing else computes.


def _sections(text: str) -> list[tuple[str, str]]:
    """(command line, printout) of each ``$ command`` section of a generated file."""
    parts = re.split(r"^\$ (.*)\n", text, flags=re.M)[1:]
    return list(zip(parts[::2], parts[1::2], strict=True))


def _cli_printout(args: list[str], capsys) -> tuple[int, str]:
    """(exit status, stdout) of ``prru-pin ARGS`` run in this process."""
    from prru_pin.cli import main

    capsys.readouterr()
    status = main(args)
    return status, capsys.readouterr().out


#: Figures of an identifiability printout that are rounding, not results: a singular value after
#: the rank below ROUNDING (1e-14 on one machine, 3e-14 on another; the largest seen 3e-11, on a
#: subspace model), the gap it makes and the principal angle (1e-11 rad). They are checked
#: against bounds, not the quoted value: the rank is decided with a gap of more than
#: MIN_GAP_DECADES, the null spaces agree within MAX_ANGLE. A singular value after the rank above
#: ROUNDING is a result (a weakly seen direction) and is compared within FIT_RTOL.
ROUNDING = 1e-9
MIN_GAP_DECADES = 6.0
MAX_ANGLE = 1e-8


def _assert_singular_values_agree(a: str, b: str) -> None:
    """``singular values around the rank: sK = .., sK+1 = .. (gap .. decades)`` lines."""
    pattern = r"s(\d+) = (\S+), s(\d+) = (\S+) \(gap (\S+) decades\)"
    quoted, fresh = re.search(pattern, a), re.search(pattern, b)
    assert quoted and fresh and quoted[1] == fresh[1] and quoted[3] == fresh[3], (a, b)
    assert close(quoted[2], fresh[2]), (a, b)
    if max(float(quoted[4]), float(fresh[4])) < ROUNDING:
        assert min(float(quoted[5]), float(fresh[5])) > MIN_GAP_DECADES, (a, b)
    else:
        assert close(quoted[4], fresh[4]) and close(quoted[5], fresh[5]), (a, b)


def _assert_identifiability_agrees(quoted: str, fresh: str) -> None:
    """Tables, counts and verdicts equal; the singular value at the rank and the condition
    number within FIT_RTOL; the rounding figures within their bounds (ROUNDING)."""
    a_lines, b_lines = quoted.rstrip("\n").splitlines(), fresh.rstrip("\n").splitlines()
    assert len(a_lines) == len(b_lines)
    for a, b in zip(a_lines, b_lines, strict=True):
        if a.startswith("singular values around the rank"):
            _assert_singular_values_agree(a, b)
        elif a.startswith("largest principal angle") and "inf rad" not in a:
            angles = [float(re.search(r"space: (\S+) rad", line)[1]) for line in (a, b)]
            assert max(angles) < MAX_ANGLE, (a, b)
        elif a.startswith("  lost by"):
            # a lost direction is known up to its sign (the SVD's, which LAPACK builds choose)
            assert same_figures(*(re.sub(r"[-+](\d)", r"\1", line) for line in (a, b))), (a, b)
        elif a.startswith("minimal model:"):
            assert same_figures(a, b), (a, b)
        else:
            assert a == b


@pytest.mark.parametrize("name", ["identifiability", "error-models"])
def test_the_theory_page_s_printouts_are_this_code_s(name, figures, capsys, monkeypatch):
    """docs/_generated/identifiability.txt and error_models.txt: each ``prru-pin
    identifiability`` run again (from the repository root, as the generator runs it)."""
    monkeypatch.chdir(ROOT)  # the commands name files relative to it
    figure_set = figures.figure_sets()[name]
    sections = _sections(body(GENERATED / figure_set.file_name))
    assert [line.split("   ")[0] for line, _ in sections] == [
        figures.shown(r) for r in figure_set.runs
    ]
    for run, (line, quoted) in zip(figure_set.runs, sections, strict=True):
        status, fresh = _cli_printout(list(run.args[2:]), capsys)
        assert status in run.exit_codes and (f"# exit {status}" in line) == (status != 0)
        _assert_identifiability_agrees(quoted, figures.excerpt(fresh, run.keep))


# ------------------------------------------- figures quoted in sentences, against the printouts
def _zoo_table(file_name: str, index: int = 0) -> dict[str, dict[str, str]]:
    """Table ``index`` of a generated zoo printout: robot -> column -> cell."""
    header, rows = text_tables(body(GENERATED / file_name))[index]
    return {name: dict(zip(header, cells, strict=True)) for name, cells in rows.items()}


def _page(name: str) -> str:
    """A page's text with its line breaks as spaces (a quoted figure may wrap)."""
    return " ".join((ROOT / "docs" / name).read_text().split())


def test_the_library_s_closure_ranks_are_the_zoo_s():
    """Mechanism library: "(rows and rank: 3-PRRU 12/12, ...)" is the zoo's rows and rows minus
    redundant rows."""
    zoo = _zoo_table("zoo.txt")
    quoted = re.search(r"\(rows and rank: (.*?)\)", _page("mechanisms.md"))
    assert quoted
    pairs = dict(re.findall(r"([\w-]+) (\d+/\d+)", quoted[1]))
    closed = {n: r for n, r in zoo.items() if r["closures"] != "-"}
    assert pairs.keys() == closed.keys()
    for name, row in closed.items():
        assert pairs[name] == f"{row['rows']}/{int(row['rows']) - int(row['redundant'])}", name


def test_the_zoo_s_reading_quotes_the_zoo():
    """The figures the mechanism page's reading of the zoo quotes are the zoo's."""
    zoo, text = _zoo_table("zoo.txt"), _page("mechanisms.md")
    formulas = _zoo_table("zoo.txt", 1)
    # "4r + 2p + 6 holds ... over-counts ... (3-PRS 60 vs 42, 6-UPS 138 vs 66, ...)"
    quoted = re.findall(r"([\w-]+) (\d+) vs (\d+)", text)
    assert len(quoted) == 4
    for name, formula, analytic in quoted:
        assert (zoo[name]["4r+2p+6"], zoo[name]["analytic"]) == (formula, analytic), name
    # "from the numeric rank too (3-PRS-ball 42, 6-UPS-ball 93, 5-bar 29)": Vischer's count
    quoted = re.search(r"from the numeric rank too \((.*?)\)", text)
    assert quoted
    for name, value in re.findall(r"([\w-]+) (\d+)", quoted[1]):
        assert formulas[name]["Vischer"].split(" = ")[1] == f"{value} fails", name
    # "(worst: Panda 1.33, 3-RUU 1.27, 6-UPS-ball 1.20)": the three largest ratios
    quoted = re.search(r"\(worst: (.*?)\)", text)
    assert quoted
    ratios = {n: r["x 3-PRRU"] for n, r in zoo.items()}
    worst = sorted(ratios, key=lambda n: -float(ratios[n]))[:3]
    assert re.findall(r"([\w-]+) (\d\.\d\d)", quoted[1]) == [(n, ratios[n]) for n in worst]
    # "every formula counts 138 where 66 are identifiable" (the 6-UPS)
    quoted = re.search(r"every formula counts (\d+) where (\d+) are identifiable", text)
    assert quoted and quoted.groups() == (zoo["6-UPS"]["4r+2p+6"], zoo["6-UPS"]["analytic"])


def test_the_thirdparty_reading_quotes_its_rows():
    zoo, text = _zoo_table("zoo_thirdparty.txt"), _page("mechanisms.md")
    met = [  # the reference (3-PRRU) row included
        name
        for name, row in zoo.items()
        if not any("(!)" in cell or cell == "?" for cell in row.values())
    ]
    numbers = {"One": 1, "Two": 2, "Three": 3, "Four": 4, "Five": 5, "Six": 6}
    quoted = re.search(r"(\w+) rows meet every target", text)
    assert quoted and numbers[quoted[1]] == len(met), met
    iso3d = zoo["thirdparty:gepetto/5bar_linkage_iso3d"]
    quoted = re.search(r"\(`iso3d`\) agrees \(analytic (\d+),\s+numeric (\d+)", text)
    assert quoted and quoted.groups() == (iso3d["analytic"], iso3d["numeric"])
    assert iso3d["analytic"] == iso3d["numeric"]
    # "the 6 cm Delta ... is an over-count (analytic 23, numeric 20) and misses the noise floor
    # (125.07 um held out, 28.90 times the 3-PRRU's)"
    delta = zoo["thirdparty:gepetto/robot_delta"]
    quoted = re.search(
        r"over-count \(analytic (\d+), numeric (\d+)\) and misses the noise floor \((\S+) um "
        r"held out, (\S+) times",
        text,
    )
    ratio = delta["x 3-PRRU"].removesuffix(" (!)")
    assert quoted and quoted.groups() == (
        delta["analytic"],
        delta["numeric"],
        delta["held-out [um]"],
        ratio,
    )
    quoted = re.search(
        r"`5bar_linkage_iso3d` .*?: analytic (\d+), numeric (\d+)", _page("theory.md")
    )
    assert quoted and quoted.groups() == (iso3d["analytic"], iso3d["numeric"])


def _identifiability(index: int) -> str:
    """The printout of the ``index``-th command of docs/_generated/identifiability.txt."""
    return _sections(body(GENERATED / "identifiability.txt"))[index][1]


def test_the_theory_page_s_counts_are_the_printouts():
    text, zoo = _page("theory.md"), _zoo_table("zoo.txt")
    pose, position, _, ruu = (_identifiability(k) for k in range(4))

    def figure(pattern: str, printout: str) -> tuple[str, ...]:
        found = re.search(pattern, printout)
        assert found, pattern
        return found.groups()

    # "108 for the 3-PRRU (90 + 12 + 6), 105 for position"
    quoted = figure(r"(\d+) for the 3-PRRU \(90 \+ 12 \+ 6\), (\d+) for position", text)
    params = r"parameters \(complete model\): (\d+)"
    assert quoted == figure(params, pose) + figure(params, position)
    # "the zoo's table ...: 3-PRS 42, 6-UPS 66, 3-RUU 48, Delta 21, ... against 4r+2p+6 = 60, .."
    names, counts = figure(
        r"Mechanism library\": (.*?), \.\.\. against 4r\+2p\+6 = ([\d, ]+)\)", text
    )
    analytic = re.findall(r"([\w-]+) (\d+)", names)
    assert [(n, zoo[n]["analytic"]) for n, _ in analytic] == analytic
    assert [zoo[n]["4r+2p+6"] for n, _ in analytic] == counts.split(", ")
    # "the 3-RUU measured at one point (...: analytic 45, numeric 44, ..."
    quoted = figure(r"0\.03`: analytic (\d+), numeric (\d+),", text)
    assert quoted == figure(r"analytic (\d+), numeric rank (\d+)", ruu)
    # "identifies 57 = 4r + 2p + 3 ... the rank is 57 with a gap of 8 decades"
    quoted = figure(r"identifies (\d+) = 4r \+ 2p \+ 3", text)
    assert quoted == figure(r"formula 4r\+2p\+3 = (\d+)", position)
    rank, gap = figure(r"the rank is (\d+) with a gap of (\d+) decades", text)
    fresh_rank, fresh_gap = figure(r"numeric rank (\d+)\n.*\(gap (\S+) decades\)", position)
    # the gap is rounding (the singular value after the rank): the page rounds it to decades
    assert rank == fresh_rank and abs(float(gap) - float(fresh_gap)) < 1, (gap, fresh_gap)


def test_every_generated_file_is_included_by_a_page():
    """No generated file is orphaned and none is pasted instead of included."""
    included = {
        name
        for page in PAGES
        for name in re.findall(
            r"^```\{(?:literal)?include\} _generated/(\S+)", page.read_text(), re.M
        )
    }
    assert sorted(p.name for p in GENERATED.iterdir()) == sorted(included)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.stem)
def test_no_page_holds_a_pasted_printout(page):
    """A console session (a ``$ command`` line in a code block) is a figure pasted by hand: the
    pages include docs/_generated/ instead."""
    blocks = re.findall(r"^```[^\n{]*\n(.*?)^```", page.read_text(), flags=re.S | re.M)
    assert [b for b in blocks if re.search(r"^\$ ", b, flags=re.M)] == []


@pytest.mark.slow
def test_the_simulated_real_data_table_is_this_code_s(capsys):
    """``scripts/real_data.py`` run again: the real-data page's table of simulated cases."""
    capsys.readouterr()
    script("real_data").main()
    same_lines(body(GENERATED / "real_data.txt"), capsys.readouterr().out)


def _error_model_counts() -> dict[tuple[str, str], tuple[str, str, str]]:
    """(urdf stem, admissible mode) -> (parameters, analytic, numeric) of error_models.txt."""
    out = {}
    for line, printout in _sections(body(GENERATED / "error_models.txt")):
        found = re.search(r"spherical/(\w+)\.urdf .*--admissible (\w+)", line)
        counts = re.search(r"model\): (\d+)\n.*analytic (\d+), numeric rank (\d+)", printout)
        assert found and counts, line
        out[found[1], found[2]] = counts.groups()
    return out


def test_the_theory_page_s_error_model_counts_are_the_printouts():
    counts, text = _error_model_counts(), _page("theory.md")
    hinge, hinge_auto = (
        counts["spherical_3rrr_hinge", "components"],
        counts["spherical_3rrr_hinge", "auto"],
    )
    # "the component model of the spherical 3-RRR ... keeps 13 parameters, 9 identifiable, while
    # its exactly assemblable errors have rank 24"
    quoted = re.search(r"keeps (\d+) parameters, (\d+) identifiable, .*? have rank (\d+)", text)
    assert quoted and quoted.groups() == (hinge[0], hinge[2], hinge_auto[2])
    for label, urdf in (
        ("the spherical 3-RRR", "spherical_3rrr_hinge"),
        ("the coaxial-rings mechanism", "coaxial_rings"),
        ("the ball-loop five-bar", "fivebar_ball"),
    ):  # "the spherical 3-RRR 9 -> 24": the analytic counts of the two modes
        quoted = re.search(rf"{label} (\d+) -> (\d+)", text)
        fresh = counts[urdf, "components"][1], counts[urdf, "auto"][1]
        assert quoted and quoted.groups() == fresh, label
    # "... where the numerical rank over the whole range reads 16"
    quoted = re.search(r"numerical rank over the whole range reads (\d+)", text)
    assert quoted and quoted[1] == counts["fivebar_ball", "auto"][2]


def _real_rows() -> dict[tuple[str, str], list[str]]:
    """(data set, split) -> the cells of the real-data table (docs/_generated/real_robots.md)."""
    rows = {}
    for line in body(GENERATED / "real_robots.md").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and cells[1] in ("even", "odd", "blocks", "random"):
            rows[cells[0], cells[1]] = cells
    return rows


def test_the_real_data_page_s_reading_quotes_the_table():
    rows, text = _real_rows(), _page("real-data.md")
    tiago = "TIAGo arm, Qualisys, 4 markers"
    # "keeps the registration, 3.810 mm against 3.573 for the offsets (6.6 % worse, 0.8 paired
    # standard errors), and on the even split full, 4.587 against 4.456 (2.9 %, 0.2 SE)"
    pattern = (
        r"keeps the (\w+), (\S+) mm against (\S+) for the offsets \((\S+) % worse, (\S+) paired "
        r"standard errors\), and on the even split (\w+), (\S+) against (\S+) \((\S+) %, (\S+) SE\)"
    )
    quoted = re.search(pattern, text)
    assert quoted
    for k, split in ((1, "odd"), (6, "even")):
        kept, default, offsets, percent, se = quoted.groups()[k - 1 : k + 4]
        row = rows[tiago, split]
        assert (row[7].split(" ")[0], row[6], row[4]) == (kept, default, offsets), split
        assert f"{100 * (float(default) / float(offsets) - 1):.1f}" == percent, split
        assert re.search(rf"\+{se} SE vs \(b\)", row[8]), split
    # "registration and offsets differ by 0.06-0.46 mm ... on its four splits"
    quoted = re.search(r"registration and offsets differ by (\S+)-(\S+) mm", text)
    gaps = [abs(float(r[3]) - float(r[4])) for (name, _), r in rows.items() if name == tiago]
    assert quoted and (quoted[1], quoted[2]) == (f"{min(gaps):.2f}", f"{max(gaps):.2f}")
    # "the default beats both baselines on every split, by A to B standard errors, ..."
    quoted = re.search(r"by (\d+) to (\d+) standard errors against the registration", text)
    sigmas = [
        -float(s)
        for (name, _), r in rows.items()
        if not name.startswith("TIAGo")
        for s in re.findall(r"([-+]\S+) SE vs \(a\)", r[8])
    ]
    assert quoted and (int(quoted[1]), int(quoted[2])) == (
        int(min(sigmas)),
        int(np.ceil(max(sigmas))),
    )
    # "(against the offsets the UR10's by 4.7 to 9.4, TALOS's by 0.9 to 5.7)"
    quoted = re.search(r"the UR10's by (\S+) to (\S+), TALOS's by (\S+) to (\S+)\)", text)
    assert quoted
    for k, prefix in ((1, "UR10"), (3, "TALOS")):
        sigmas = [
            -float(s)
            for (name, _), r in rows.items()
            if name.startswith(prefix)
            for s in re.findall(r"([-+]\S+) SE vs \(b\)", r[8])
        ]
        assert (quoted[k], quoted[k + 1]) == (f"{min(sigmas):.1f}", f"{max(sigmas):.1f}")


def test_the_real_data_page_s_accuracy_figures_are_the_printout_s():
    """ "Measured over predicted on the even split ...: TIAGo 1.61 +- 0.24, ...": the ratios of
    the printout's last table (its first four rows are the even split's)."""
    text = _page("real-data.md")
    table = body(GENERATED / "real_robots.md").split("measured/predicted\n", 1)[1]
    ratios = re.findall(r"(\d+\.\d\d \+- \d+\.\d\d)\n", table)
    quoted = re.search(r"Measured over predicted on the even split .*?: (.*?); on the core", text)
    assert quoted
    assert re.findall(r"\d+\.\d\d \+- \d+\.\d\d", quoted[1]) == ratios[:4]
    # "on the core of the residuals (1.4826 times their median absolute deviation) 0.81 to 1.51":
    # robust over predicted, the even split's rows
    rows = [line.split() for line in table.splitlines()[:4]]
    robust = [float(r[-4]) / float(r[-9]) for r in rows]  # robust over predicted
    quoted = re.search(r"median absolute deviation\) (\S+) to (\S+);", text)
    assert quoted and (quoted[1], quoted[2]) == (f"{min(robust):.2f}", f"{max(robust):.2f}")
    # "on the other splits 0.86 to 1.43": the other twelve rows of the real sets
    others = [float(r.split(" ")[0]) for r in ratios[4:16]]
    quoted = re.search(r"on the other splits (\S+) to (\S+)\.", text)
    assert quoted and (quoted[1], quoted[2]) == (f"{min(others):.2f}", f"{max(others):.2f}")
    # "On the simulated 3-PRRU (100 poses) the ratio is 0.97 (position) and 0.87 (orientation)"
    quoted = re.search(r"the ratio is (\S+) \(position\) and (\S+) \(orientation\)", text)
    noisy = [r.split(" ")[0] for r in ratios[-2:]]
    assert quoted and list(quoted.groups()) == noisy


def test_the_theory_page_s_reflector_figure_is_the_real_data_table_s():
    """ "a reflector guessed 62 mm off on the UR5's wrist axis: 4.6 um held out with the default"
    is the real-data page's table's row (scripts/real_data.py), rounded."""
    quoted = re.search(r"62 mm off on the UR5's wrist axis: (\S+) um held out", _page("theory.md"))
    (row,) = [r for r in body(GENERATED / "real_data.txt").splitlines() if "62 mm off" in r]
    fresh = re.search(r"  (\S+) um;", row)
    assert quoted and fresh and quoted[1] == f"{float(fresh[1]):.1f}"


# ------------------------------------------ figures quoted in sentences, against the suite's runs
# The sentences that quote a figure a test computes are checked where that test's fixtures are
# (tests/test_identifiability.py: the 3-UPU and small-box counts); the ones that quote a test's
# acceptance bounds are checked against that test's source, so that the page and the assertion
# cannot drift apart; the demo's weak directions against the session's demo run.
def _test_source(file_name: str, function: str | None = None) -> str:
    """The text of ``tests/FILE_NAME``, or of its function ``FUNCTION`` (up to the next
    top-level statement)."""
    text = (ROOT / "tests" / file_name).read_text()
    if function is None:
        return text
    found = re.search(rf"^def {function}\(.*?(?=^\S)", text, flags=re.S | re.M)
    assert found, (file_name, function)
    return found[0]


def test_the_subspace_calibration_sentence_quotes_its_test():
    """Theory: "read with 4 urad of orientation noise, stays within 3 times that noise held out
    with the subspace model and is more than 10 times worse with components" is what
    test_calibration_with_the_subspace_reaches_the_noise asserts."""
    name = "test_calibration_with_the_subspace_reaches_the_noise"
    pattern = (
        r"read with (\d+) urad of orientation noise, stays within (\d+) times that noise held out "
        rf"with the subspace model and is more than (\d+) times worse with components \(`{name}`"
    )
    quoted = re.search(pattern, _page("theory.md"))
    source = _test_source("test_error_model.py", name)
    noise = re.search(r"noise_p, noise_o = \S+, (\S+)\n", source)
    bound = re.search(r"assert subspace <= (\d+) \* noise_o", source)
    ratio = re.search(r"assert components >= (\d+) \* subspace", source)
    assert quoted and noise and bound and ratio
    assert float(quoted[1]) * 1e-6 == pytest.approx(float(noise[1]), rel=1e-12)  # 4 urad, 4e-6
    assert (quoted[2], quoted[3]) == (bound[1], ratio[1])


def test_the_pose_noise_sentence_quotes_its_test():
    """Real data: "a reduced chi-square between 0.5 and 1.5, 5 sigma of its scatter" is the
    acceptance of test_poses_from_reflectors_with_their_noise."""
    quoted = re.search(
        r"reduced chi-square between (\S+) and (\S+), (\d+) sigma of its scatter, in "
        r"`tests/test_reflectors.py`",
        _page("real-data.md"),
    )
    source = _test_source("test_reflectors.py", "test_poses_from_reflectors_with_their_noise")
    bounds = re.search(r"assert (\S+) <= res\.noise_check\.reduced_chi_square <= (\S+)\n", source)
    sigmas = re.search(r"(\d+) sigma of its scatter", source)
    assert quoted and bounds and sigmas
    assert (quoted[1], quoted[2], quoted[3]) == (bounds[1], bounds[2], sigmas[1])


def test_the_accuracy_sentence_quotes_its_test():
    """Real data: "the held-out mean error over the predicted mean std is between 0.3 and 3" is
    tests/test_accuracy.py's RATIO_RANGE."""
    quoted = re.search(
        r"over the predicted mean std is between (\S+) and (\S+) \(", _page("real-data.md")
    )
    fresh = re.search(r"^RATIO_RANGE = \((\S+), (\S+)\)$", _test_source("test_accuracy.py"), re.M)
    assert quoted and fresh
    assert (float(quoted[1]), float(quoted[2])) == (float(fresh[1]), float(fresh[2]))


def test_the_hazard_count_is_the_table_s():
    """Real data: "`tests/test_hazards.py` holds 155 such inputs" is the length of its table."""
    quoted = re.search(r"`tests/test_hazards\.py` holds (\d+) such inputs", _page("real-data.md"))
    hazards = importlib.import_module("test_hazards")  # tests/ is on sys.path, as for _figures
    assert quoted and int(quoted[1]) == len(hazards.HAZARDS)


def test_the_weak_directions_sentence_quotes_the_demo(demo_run):
    """Real data: "the demo's CMC fit of the 3-PRRU ... has 33 weak among its 54 placement
    directions, the weakest seen ... with a std of 46 prior stds without a prior": the demo's
    report.json (the session's ``prru-pin demo --trials 0``, which the demo tables above read)."""
    quoted = re.search(
        r"the demo's CMC fit of the 3-PRRU, (\d+) poses over its whole range, has (\d+) weak among "
        r"its (\d+) placement directions, the weakest seen by the data with a std of (\d+) prior "
        r"stds without a prior",
        _page("real-data.md"),
    )
    assert demo_run.rc == 0, demo_run.err
    cmc = json.loads((demo_run.folder / "report.json").read_text())["cmc"]
    relative = [w["std_relative_to_prior"] for w in cmc["details"]["weak_directions"]]
    # posterior std 1 / sqrt(1 + lam) prior stds with the prior, 1 / sqrt(lam) without it
    weakest = max(r / np.sqrt(1.0 - r**2) for r in relative)
    assert quoted
    assert (int(quoted[1]), int(quoted[2])) == (cmc["poses"], len(relative))
    assert int(quoted[3]) == cmc["n_unknowns"] - 6  # less the device frame's twist (no prior)
    # a property of the data's Jacobian at the solution: a rerun moves it far below the rounding
    assert int(quoted[4]) == round(weakest), (quoted[4], weakest)


def test_the_conventions_page_s_condition_number_is_the_printout_s():
    """Conventions: "condition number is ... 1.1e5 at 60 deg (`prru-pin identifiability --poses
    60`" is the first printout of docs/_generated/identifiability.txt (that command), rounded."""
    quoted = re.search(
        r"and (\S+) at 60 deg \(`prru-pin identifiability --poses 60`", _page("conventions.md")
    )
    fresh = re.search(r"condition number (\S+) \(unit-norm columns\)", _identifiability(0))
    assert quoted and fresh and quoted[1] == f"{float(fresh[1]):.1e}".replace("e+0", "e")


def test_the_ball_five_bar_s_gap_is_the_printout_s():
    """Theory: "(its 17th singular value is 3.3e-8, a gap of 5.4 decades only: exit 3)" is the
    ball-loop five-bar's ``--admissible auto`` printout of docs/_generated/error_models.txt."""
    quoted = re.search(
        r"\(its (\d+)th singular value is (\S+), a gap of (\S+) decades only: exit (\d+)\)",
        _page("theory.md"),
    )
    ((line, printout),) = [
        s
        for s in _sections(body(GENERATED / "error_models.txt"))
        if "fivebar_ball.urdf" in s[0] and "auto" in s[0]
    ]
    fresh = re.search(r", s(\d+) = (\S+) \(gap (\S+) decades\)", printout)
    status = re.search(r"# exit (\d+)", line)
    assert quoted and fresh and status
    assert quoted[1] == fresh[1] and quoted[4] == status[1]
    # the page rounds to two significant figures: 3.313e-08 -> 3.3e-8, 5.41 -> 5.4
    assert quoted[2] == f"{float(fresh[2]):.1e}".replace("e-0", "e-")
    assert quoted[3] == f"{float(fresh[3]):.1f}"


def test_the_jacobian_sentence_quotes_its_acceptance():
    """Theory: "matches central finite differences ... within 1e-6 relative (`FD_RTOL` of
    `tests/test_error_model.py`" is that constant."""
    quoted = re.search(
        r"central finite differences of the full forward kinematics within (\S+) relative "
        r"\(`FD_RTOL` of `tests/test_error_model\.py`",
        _page("theory.md"),
    )
    fresh = re.search(r"^FD_RTOL = (\S+)$", _test_source("test_error_model.py"), re.M)
    assert quoted and fresh and float(quoted[1]) == float(fresh[1])


def test_the_gauge_sentence_quotes_its_test():
    """Extending: "with 10 um gauge noise the held-out height error stays below 10 um and 100 times
    below the nominal model's" are tests/test_gauge.py's acceptance constants."""
    quoted = re.search(
        r"with (\d+) um gauge noise the held-out height error stays below (\d+) um and (\d+) times "
        r"below the nominal model's",
        _page("extending.md"),
    )
    source = _test_source("test_gauge.py")
    bound = re.search(r"^MAX_MEAN_HEIGHT_ERROR = (\S+)$", source, re.M)
    ratio = re.search(r"^MIN_IMPROVEMENT = (\S+)$", source, re.M)
    noise = re.search(r"the readings have (\d+) um noise each", source)
    assert quoted and bound and ratio and noise
    assert (quoted[1], float(quoted[2]) * 1e-6, float(quoted[3])) == (
        noise[1],
        pytest.approx(float(bound[1]), rel=1e-12),  # 10 um, 10e-6
        float(ratio[1]),
    )


def test_the_delta_s_figures_are_the_zoo_s():
    """Mechanism library: "The Delta keeps 50 error components" is the zoo's ``params`` cell;
    "the 6 cm Delta (`robot_delta`, joint origins up to 10.8 cm apart at home: its true robots'
    errors are 0.108 mm and 1 mrad)" is its size and the zoo's draw, 1 mm per metre of it."""
    from prru_pin.zoo import error_draw, load_thirdparty, mechanism_size

    text = _page("mechanisms.md")
    quoted = re.search(r"The Delta keeps (\d+) error components", text)
    assert quoted and quoted[1] == _zoo_table("zoo.txt")["Delta"]["params"]
    quoted = re.search(
        r"joint origins up to (\S+) cm apart at home: its true robots' errors are (\S+) mm and "
        r"(\d+) mrad\)",
        text,
    )
    delta = load_thirdparty("thirdparty:gepetto/robot_delta")
    size, (position, orientation) = mechanism_size(delta), error_draw(delta)  # [m], ([m], [rad])
    assert quoted
    assert (quoted[1], quoted[2], quoted[3]) == (
        f"{100 * size:.1f}",
        f"{1e3 * position:.3f}",
        f"{1e3 * orientation:g}",
    )


def test_the_conventions_page_s_untilted_condition_number_is_this_code_s(tmp_path, capsys):
    """Conventions: "condition number is 2.9e6 at tilt 0 ... (`prru-pin identifiability --poses
    60`, with `--params my.yaml` holding `u_tilt_deg: 0.0` for the first)": that command."""
    quoted = re.search(
        r"condition number is (\S+) at tilt 0 and \S+ at 60 deg \(`prru-pin identifiability "
        r"--poses 60`, with `--params my\.yaml` holding `u_tilt_deg: 0\.0` for the first\)",
        _page("conventions.md"),
    )
    params = tmp_path / "my.yaml"
    # the shipped parameters with the U cross untilted (xacro needs every key)
    shipped = prru_pin.locate_urdf("prru_params.yaml").read_text()
    untilted, n = re.subn(r"^u_tilt_deg: \S+", "u_tilt_deg: 0.0", shipped, flags=re.M)
    assert n == 1
    params.write_text(untilted)
    status, fresh = _cli_printout(
        ["identifiability", "--poses", "60", "--params", str(params)], capsys
    )
    condition = re.search(r"condition number (\S+) \(unit-norm columns\)", fresh)
    assert quoted and status == 0 and condition
    assert quoted[1] == f"{float(condition[1]):.1e}".replace("e+0", "e")


def _closure_condition(clm, q: np.ndarray) -> float:
    """The closure condition number at configuration ``q``: (nq,) [m or rad]."""
    return prru_pin.conditioning(clm, q).closure_condition


def test_the_conventions_page_s_closure_conditioning_is_this_code_s(clm):
    """Conventions: "Conditioning (condition number of the 12x12 passive closure Jacobian, SI
    units): 17.2 at home and at most ... over the 27 points of a 3x3x3 grid of the whole +-0.1 m
    actuator box", computed again (27 closure solves)."""
    import itertools

    quoted = re.search(
        r"passive closure Jacobian, SI units\): (\S+) at home and at most (\S+) over the (\d+) "
        r"points of a 3x3x3 grid of the whole \+-(\S+) m actuator box",
        _page("conventions.md"),
    )
    assert quoted
    half = float(quoted[4])  # [m]
    home = clm.q_home[clm.actuated_idx]
    grid = [home + np.array(c) for c in itertools.product((-half, 0.0, half), repeat=3)]
    solved = [prru_pin.solve_forward_kinematics(clm, a).q for a in grid]
    worst = max(_closure_condition(clm, q) for q in solved)
    assert int(quoted[3]) == len(grid)
    # printed to 3 digits: a rerun moves a condition number far below the last one
    assert (quoted[1], quoted[2]) == (
        f"{_closure_condition(clm, clm.q_home):.1f}",
        f"{worst:.1f}",
    )
