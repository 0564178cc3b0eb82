"""Writing text files atomically (never over a file unless forced), JSON documents, and floats
as the shortest text that reads back exactly.
"""

from __future__ import annotations

from pathlib import Path

from .._json import to_json
from ..outputs import write_outputs


def format_float(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (repr); -0.0 is written 0.0."""
    return repr(float(value) + 0.0)


def atomic_write(path: str | Path, text: str, force: bool) -> Path:
    """Write text through :func:`prru_pin.outputs.write_outputs` (one output): a temporary file
    beside ``path``, then a rename; never onto anything but a regular file.

    Returns:
        ``path`` as given.
    """
    write_outputs({path: text}, force=force)
    return Path(path)


def write_json(path: str | Path, obj: object, *, force: bool = False) -> Path:
    """Write a JSON document (indented, NaN written as null) as :func:`atomic_write` does."""
    return atomic_write(path, to_json(obj) + "\n", force)


def yaml_float(value: float) -> str:
    """Shortest text that reads back as exactly ``value``, also for PyYAML (YAML 1.1 reads
    ``1e-05`` as a string: its floats need a dot)."""
    text = repr(float(value) + 0.0)
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text
