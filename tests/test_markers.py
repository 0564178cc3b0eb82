"""Tests of the suite's markers (``tests/conftest.py``): the names it lists are real tests.

A test renamed or moved would silently drop out of its marker (and `make test-fast` would run a
slow test again, or skip nothing): every module and test name listed must exist, found in the
test files' syntax trees.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import conftest
import pytest

TESTS = Path(__file__).resolve().parent
LISTS = {
    "slow": conftest.SLOW_TESTS,
    "cluster": conftest.CLUSTER_TESTS,
    "fast": conftest.FAST_TESTS,
}


def _functions(path: Path) -> set[str]:
    """Names of the module-level functions of a test file (its tests and its fixtures)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}


def _missing(lists: dict[str, frozenset[str]]) -> list[str]:
    """The listed ``module::name`` entries that are not a test of that module (``name[id]``, one
    parametrisation: its function)."""
    missing = []
    for module, names in sorted(lists.items()):
        path = TESTS / module
        found = _functions(path) if path.is_file() else set()
        functions = {name: name.split("[")[0] for name in names}
        missing += [f"{module}::{n}" for n, f in sorted(functions.items()) if f not in found]
    return missing


@pytest.mark.parametrize("marker", sorted(LISTS), ids=sorted(LISTS))
def test_every_listed_test_exists(marker):
    assert _missing(LISTS[marker]) == []


def test_every_listed_parametrisation_is_collected():
    """A ``name[id]`` entry is a test pytest collects (a renamed id would run in the fast set
    again): the modules that list one, collected in a fresh process."""
    listed = {
        f"tests/{module}::{name}"
        for module, names in conftest.SLOW_TESTS.items()
        for name in names
        if "[" in name
    }
    modules = sorted({entry.split("::")[0] for entry in listed})
    assert len(modules) >= 2  # the check below is not vacuous
    collect = [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider"]
    done = subprocess.run(
        [*collect, *modules],
        capture_output=True,
        text=True,
        cwd=TESTS.parent,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-2000:]
    assert sorted(listed - set(done.stdout.split())) == []


def test_every_browser_fixture_exists():
    fixtures = {module: frozenset({name}) for module, name in conftest.BROWSER_FIXTURES.items()}
    assert _missing(fixtures) == []


def test_every_slow_module_exists():
    assert sorted(m for m in conftest.SLOW_MODULES if not (TESTS / m).is_file()) == []


def test_fast_tests_are_of_slow_modules():
    assert sorted(set(conftest.FAST_TESTS) - conftest.SLOW_MODULES) == []


def test_the_check_finds_a_missing_name():
    lists = {"test_markers.py": frozenset({"test_every_slow_module_exists", "test_gone"})}
    assert _missing(lists) == ["test_markers.py::test_gone"]
    assert _missing({"test_no_such_file.py": frozenset({"test_x"})}) == [
        "test_no_such_file.py::test_x"
    ]


def test_markers_are_registered(pytestconfig):
    registered = {line.split(":")[0] for line in pytestconfig.getini("markers")}
    assert set(conftest.MARKERS) <= registered


class _Item:
    """The two attributes of a collected test the hook reads, and the markers it adds."""

    def __init__(
        self, module: str, name: str, fixtures: tuple[str, ...] = (), param: str = "id"
    ) -> None:
        self.path = TESTS / module
        self.originalname = name
        self.name = f"{name}[{param}]"
        self.fixturenames = list(fixtures)
        self.markers: list[str] = []

    def add_marker(self, marker: pytest.MarkDecorator) -> None:
        self.markers.append(marker.name)


@pytest.mark.parametrize(
    ("module", "name", "fixtures", "param", "expected"),
    [
        ("test_demo.py", "test_outputs_listed_exist", (), "id", ["slow"]),
        ("test_studies.py", "test_dask_cluster_gives_the_same_csv", (), "id", ["slow", "cluster"]),
        (
            "test_selection.py",
            "test_a_camera_mounted_50_mrad_off_calibrates_with_the_defaults",
            (),
            "id",
            ["slow"],
        ),
        ("test_html_report.py", "test_browser_x", ("runs", "opened"), "id", ["slow", "browser"]),
        ("test_html_report.py", "test_page_x", ("runs",), "id", ["slow"]),
        ("test_selection.py", "test_folds_refuse_too_few", ("opened",), "id", []),
        ("test_markers.py", "test_markers_are_registered", (), "id", []),
        ("test_kernel.py", "test_perturbed_models_solve_as_in_python", (), "Delta", ["slow"]),
        ("test_kernel.py", "test_perturbed_models_solve_as_in_python", (), "3-PRRU", []),
        ("test_cli.py", "test_argparse_rejects_non_number", (), "id", []),
    ],
    ids=[
        "slow-module",
        "slow-cluster",
        "slow-test",
        "browser-fixture",
        "no-browser-fixture",
        "fixture-of-another-module",
        "this-file",
        "slow-parametrisation",
        "other-parametrisation",
        "fast-test-of-a-slow-module",
    ],
)
def test_the_hook_marks_by_module_and_name(pytestconfig, module, name, fixtures, param, expected):
    item = _Item(module, name, fixtures, param)
    conftest.pytest_collection_modifyitems(pytestconfig, [item])
    assert item.markers == expected
