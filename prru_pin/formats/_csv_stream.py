"""The measurement CSV as a bounded stream of rows (size and line-length limits).

Part of :mod:`prru_pin.formats.measurements` (its module docstring describes the format).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from ..exceptions import MeasurementError

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer


# Longest line accepted [characters, line terminator not counted]. A pose row is about 200
# characters; a longer line is a file that is not line-oriented CSV (or has lost its newlines).
# Lines are read with readline(limit), so an endless line costs at most this much memory.
MAX_LINE = 1 << 20


def row_where(k: int, line: int) -> str:
    """Where a data row is, for the messages: its number ``k`` and its file line."""
    return f"data row {k} (1-based, header not counted; file line {line})"


def _size(n: int) -> str:
    return f"{n} bytes" + (f" ({n / 2**20:.1f} MiB)" if n >= 2**20 else "")


class _CountingReader(io.RawIOBase):
    """A read-only binary file that counts the bytes read from it (``count``)."""

    def __init__(self, raw: io.RawIOBase) -> None:
        super().__init__()
        self._raw = raw
        self.count = 0

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: WriteableBuffer) -> int | None:
        n = self._raw.readinto(buffer)
        self.count += n or 0
        return n


def _lines(
    fh: io.TextIOWrapper, counter: _CountingReader, size: int, limit: int, source: str
) -> Iterator[str]:
    """The file's lines (terminators kept), each checked against ``_MAX_LINE``, the bytes read so
    far against ``limit`` (a file can grow after its size was read, or report a wrong size)."""
    number = 0
    while True:
        # readline(size) stops after size characters: an endless line is never held whole
        line = fh.readline(MAX_LINE + 2)
        if counter.count > limit:
            raise MeasurementError(
                source,
                f"the file is larger than the limit max_bytes={_size(limit)}: {counter.count} "
                f"bytes read by file line {number + 1}, although it reported {size} bytes (it "
                "grows, or does not report its size); pass a larger max_bytes to read it",
            )
        if not line:
            return
        number += 1
        if len(line.rstrip("\r\n")) > MAX_LINE:
            raise MeasurementError(
                source,
                f"file line {number} is longer than {MAX_LINE} characters (the longest line "
                "accepted; a measurement row has a few hundred): not a line-oriented CSV file, "
                "or its newlines are lost",
            )
        yield line


def csv_rows(
    path: Path, source: str, max_bytes: int
) -> Generator[tuple[int, list[str]], None, None]:
    """Non-blank CSV rows with their file line numbers, read as a stream."""
    reader = None
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise MeasurementError(
                source,
                f"the file has {_size(size)}, more than the limit max_bytes={_size(max_bytes)}; "
                "pass a larger max_bytes to read it",
            )
        # mode "rb": the file is only ever read; utf-8-sig drops a spreadsheet's byte-order mark
        with open(path, "rb", buffering=0) as raw:
            counter = _CountingReader(raw)
            fh = io.TextIOWrapper(io.BufferedReader(counter), encoding="utf-8-sig", newline="")
            reader = csv.reader(_lines(fh, counter, size, max_bytes, source))
            for row in reader:
                if any(c.strip() for c in row):
                    yield reader.line_num, row
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        # decoding runs on chunks ahead of the csv reader: only a csv error has an exact line
        where = f" (file line {reader.line_num})" if isinstance(exc, csv.Error) and reader else ""
        raise MeasurementError(source, f"cannot read the file as UTF-8 CSV{where}: {exc}") from exc


def header_index(header: list[str], source: str) -> dict[str, int]:
    """Column name -> position, refusing a name that appears twice."""
    index: dict[str, int] = {}
    for k, name in enumerate(c.strip() for c in header):
        if not name:
            continue
        if name in index:
            raise MeasurementError(
                source,
                f"column {name!r} appears twice in the header (columns {index[name] + 1} "
                f"and {k + 1}, 1-based)",
            )
        index[name] = k
    return index


def regular_file(path: str | Path) -> tuple[Path, str]:
    """(path, its text) of an existing regular file (a FIFO or a folder is refused)."""
    path = Path(path)
    if not path.exists():
        raise MeasurementError(str(path), "no such file")
    if not path.is_file():
        raise MeasurementError(str(path), "not a regular file")
    return path, str(path)
