"""Comparison of the figures ``docs/_generated/`` quotes with the same figures computed again.

Shared by ``tests/test_docs.py`` and the tests whose fixtures already compute a whole quoted table
(``test_zoo.py``, ``test_thirdparty.py``, ``test_real_data.py``), so that each table is computed
once per suite and checked where it is computed.
"""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "docs" / "_generated"
#: Figures of a fit, recomputed on this machine, agree with the quoted ones to 2 % plus 2 units
#: of their last printed digit: a rerun on another machine or BLAS moves the last digit at most
#: (the fits stop at 1e-10 relative; the demo's tables, measured, move less), while a stale row
#: differs by 10 % or more.
FIT_RTOL = 0.02
#: The zoo's columns of fitted figures (compared within FIT_RTOL); every other cell is a count
#: (the analytic and numerical ranks, the formulas) or a name, and is compared exactly.
ZOO_FITTED = ("held-out [um]", "x 3-PRRU", "nominal [mm]")


def script(name: str) -> ModuleType:
    """A script of ``scripts/`` imported as a module (scripts are not part of the package)."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(ROOT / "scripts"))


def close(quoted: str, fresh: str) -> bool:
    """Two printed figures agree within FIT_RTOL and two units of the quoted last digit."""
    if quoted == fresh:
        return True
    try:
        a, b = float(quoted), float(fresh)
    except ValueError:
        return False
    digits = len(quoted.split(".")[1]) if "." in quoted else 0
    return bool(np.isclose(a, b, rtol=FIT_RTOL, atol=2 * 10.0**-digits))


def same_figures(quoted: str, fresh: str) -> bool:
    """Two cells hold the same words and signs, and numbers that agree (:func:`close`)."""
    number = r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?"
    words = [re.sub(number, "#", cell) for cell in (quoted, fresh)]
    pairs = zip(re.findall(number, quoted), re.findall(number, fresh), strict=False)
    counts = len(re.findall(number, quoted)) == len(re.findall(number, fresh))
    return words[0] == words[1] and counts and all(close(a, b) for a, b in pairs)


def same_lines(quoted: str, fresh: str) -> None:
    """Two printouts line by line: the same words, the numbers within FIT_RTOL (spaces
    normalised: a column's width follows its widest figure)."""
    a_lines, b_lines = (
        [" ".join(line.split()) for line in text.strip("\n").splitlines()]
        for text in (quoted, fresh)
    )
    assert len(a_lines) == len(b_lines), (len(a_lines), len(b_lines))
    for a, b in zip(a_lines, b_lines, strict=True):
        assert same_figures(a, b), (a, b)


def body(path: Path) -> str:
    """A generated file without its first line (the command that wrote it, and the date)."""
    return path.read_text().split("\n", 1)[1]


def text_tables(text: str) -> list[tuple[list[str], dict[str, list[str]]]]:
    """The fixed-width tables of a printout (a header, a line of dashes, rows up to a blank
    line), each as (header cells, first cell -> the row's cells); cells are split at 2+ spaces."""
    lines, tables = text.splitlines(), []
    for k, line in enumerate(lines[1:], start=1):
        if not line.startswith("---"):
            continue
        header, rows = re.split(r"\s{2,}", lines[k - 1].strip()), {}
        for row in lines[k + 1 :]:
            if not row.strip():
                break
            cells = re.split(r"\s{2,}", row.strip())
            rows[cells[0]] = cells
        tables.append((header, rows))
    return tables


def assert_zoo_rows_agree(quoted_text: str, fresh_text: str) -> None:
    """Every row of the fresh zoo printout is the quoted one: counts and the literature's formula
    cells equal, the fitted figures within FIT_RTOL (the ``(!)`` marks equal)."""
    quoted, fresh = text_tables(quoted_text), text_tables(fresh_text)
    assert quoted_text.splitlines()[0] == fresh_text.splitlines()[0]  # the protocol line
    for (header, quoted_rows), (fresh_header, fresh_rows) in zip(quoted, fresh, strict=True):
        assert header == fresh_header
        for name, cells in fresh_rows.items():
            assert name in quoted_rows, name
            for column, a, b in zip(header, quoted_rows[name], cells, strict=True):
                if column in ZOO_FITTED:
                    assert same_figures(a, b), (name, column, a, b)
                else:
                    assert a == b, (name, column, a, b)


def assert_whole_zoo_agrees(quoted_text: str, fresh_text: str) -> None:
    """:func:`assert_zoo_rows_agree`, and the fresh printout has every quoted row, in order,
    and the same lines outside the tables (the formulas' legend)."""
    assert_zoo_rows_agree(quoted_text, fresh_text)
    quoted, fresh = text_tables(quoted_text), text_tables(fresh_text)
    assert [list(rows) for _, rows in fresh] == [list(rows) for _, rows in quoted]
    outside = [
        [line for line in text.splitlines() if "  " not in line.strip() and "---" not in line]
        for text in (quoted_text, fresh_text)
    ]
    assert outside[0] == outside[1]
