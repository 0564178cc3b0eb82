"""The outputs of a study: ``trials.csv``, the summary of ``summary.json``, the two plots.

``trials.csv`` writes floats with ``repr`` (a trial's numbers depend only on its spec, up to
rounding: see :mod:`prru_pin.studies`); the summary gives, per sweep and level, the spread of each
model's held-out mean position error and the fits' wall times; the plots need matplotlib (the
``[demo]`` extra).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..exceptions import InvalidValueError
from ._trials import AXES, TIMING_COLUMNS, TRIAL_COLUMNS, Row


def _cell(value: object) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)


def csv_text(rows: Sequence[Mapping[str, object]], columns: Sequence[str]) -> str:
    """CSV text of ``rows``: a header of ``columns``, one line per row (floats with ``repr``)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in columns])
    return buffer.getvalue()


def trials_csv(rows: Sequence[Row]) -> str:
    """``trials.csv``: the :data:`TRIAL_COLUMNS` of each row (floats with ``repr``, no timings).

    Args:
        rows: rows of :func:`run_trial`.

    Returns:
        The CSV text (a header, then one line per row, in the order given).
    """
    return csv_text(rows, TRIAL_COLUMNS)


def _spread(values: Sequence[float]) -> dict[str, float] | None:
    """Median and 10 / 90 % percentiles of the finite values (None when there are none)."""
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return None
    p10, median, p90 = np.percentile(v, [10, 50, 90])
    return {"median": float(median), "p10": float(p10), "p90": float(p90)}


def _better(rows: Sequence[Row]) -> int | None:
    """Trials whose CMC held-out mean error is below the conventional one (None: no
    conventional fits, e.g. point readings)."""
    pairs = [(r["cmc_mean_position"], r["conventional_mean_position"]) for r in rows]
    if not any(math.isfinite(c) for _, c in pairs):
        return None
    return sum(bool(m < c) for m, c in pairs)


def _level(axis: str, row: Row) -> float:
    return float(row["noise_position"]) if axis == AXES[0] else float(row["poses"])


def _axis_summary(axis: str, rows: Sequence[Row]) -> list[dict]:
    """Per level of one sweep: counts and the spread of each model's held-out mean error."""
    mine = [r for r in rows if r["study"] == axis]
    levels = sorted({_level(axis, r) for r in mine})
    out = []
    for level in levels:
        at = [r for r in mine if _level(axis, r) == level]
        first = at[0]
        out.append(
            {
                "noise_position": first["noise_position"],
                "noise_orientation": first["noise_orientation"],
                "poses": first["poses"],
                "trials": len(at),
                "converged": sum(int(r["converged"]) for r in at),
                "failed_fits": sum(bool(r["error"]) for r in at),
                "cmc_better_than_conventional": _better(at),
                "mean_position": {
                    m: _spread([r[f"{m}_mean_position"] for r in at])
                    for m in ("nominal", "conventional", "cmc")
                },
            }
        )
    return out


def summarize_study(rows: Sequence[Row]) -> dict:
    """The study's summary: per sweep and level the spread of the held-out mean position error
    (median, 10 %, 90 % [m]) and counts; the fits' wall times [s] (median, max, total, per
    trial).

    Args:
        rows: rows of :func:`run_trial` (timing columns included).

    Returns:
        Plain data for ``summary.json``: ``trials``, ``noise`` and ``poses`` (one entry per
        level), ``timing``.
    """
    timing: dict[str, object] = {}
    for col in TIMING_COLUMNS:
        v = [float(r[col]) for r in rows if math.isfinite(r[col])]
        timing[col] = {
            "median": float(np.median(v)) if v else None,
            "max": max(v) if v else None,
            "total": float(sum(v)),
        }
    timing["per_trial"] = [{"index": r["index"], **{c: r[c] for c in TIMING_COLUMNS}} for r in rows]
    return {
        "trials": len(rows),
        "converged": sum(int(r["converged"]) for r in rows),
        "failed_fits": sum(bool(r["error"]) for r in rows),
        **{axis: _axis_summary(axis, rows) for axis in AXES},
        "timing": timing,
    }


def check_plotting() -> None:
    """Raise now when the plots cannot be drawn (matplotlib, the ``[demo]`` extra, missing).

    Raises:
        InvalidValueError: matplotlib is not installed.
    """
    _pyplot()


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise InvalidValueError(
            "plots", "matplotlib", 'matplotlib installed: pip install "prru_pin[demo]"'
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _log_axes(ax, x: np.ndarray) -> None:
    """Log scales, the levels as x ticks, y ticks at 1, 2, 5 per decade, plain numbers."""
    from matplotlib import ticker

    plain = ticker.FuncFormatter(lambda v, _: f"{v:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.xaxis.set_major_formatter(plain)
    ax.xaxis.set_minor_formatter(ticker.NullFormatter())
    ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(plain)
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())


def plot_study(summary: Mapping[str, Any], axis: str) -> bytes:
    """PNG of one sweep: median and 10-90 % band of the CMC and conventional held-out mean
    position error [um] against the noise level [um] or the training poses, log scales.

    Args:
        summary: the output of :func:`summarize_study`.
        axis: ``"noise"`` or ``"poses"``.

    Returns:
        The PNG bytes.

    Raises:
        InvalidValueError: an unknown axis, or matplotlib missing (the ``[demo]`` extra).
    """
    if axis not in AXES:
        raise InvalidValueError("axis", axis, " or ".join(AXES))
    plt = _pyplot()
    levels = summary[axis]
    noise_axis = axis == AXES[0]
    x = np.array([e["noise_position"] * 1e6 if noise_axis else e["poses"] for e in levels])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for model, label, color in (("conventional", "conventional", "C1"), ("cmc", "CMC", "C0")):
        spreads = [e["mean_position"][model] for e in levels]
        keep = [k for k, s in enumerate(spreads) if s is not None]
        if not keep:
            continue
        med, lo, hi = (
            np.array([spreads[k][q] * 1e6 for k in keep]) for q in ("median", "p10", "p90")
        )
        ax.plot(x[keep], med, "o-", color=color, label=f"{label} (median)")
        ax.fill_between(x[keep], lo, hi, color=color, alpha=0.25, label=f"{label} (10-90 %)")
    _log_axes(ax, x)
    ax.set_xlabel("position noise std per axis [um]" if noise_axis else "training poses")
    ax.set_ylabel("held-out mean position error [um]")
    trials = max((e["trials"] for e in levels), default=0)
    what = "noise level" if noise_axis else "number of training poses"
    ax.set_title(f"Accuracy against the {what} ({trials} robots per level)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


__all__ = ["check_plotting", "csv_text", "plot_study", "summarize_study", "trials_csv"]
