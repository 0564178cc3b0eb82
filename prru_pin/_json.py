"""JSON text of plain data with numpy values (the one encoder of every report and output)."""

from __future__ import annotations

import json
import math

import numpy as np


def _clean(value: object) -> object:
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def to_json(obj: object) -> str:
    """Indented JSON of plain data with numpy values; non-finite floats become null."""
    return json.dumps(_clean(obj), indent=2, allow_nan=False)
