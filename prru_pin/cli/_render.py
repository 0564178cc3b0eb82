"""The text the commands print: tables, magnitudes in their units, the calibration's lines.

Rendering only: every function takes the figures a command computed (a report, a payload, a
summary) and returns lines; none computes a figure. ``--json`` prints the payload instead
(:func:`emit`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .. import calibration as cal
from .._json import to_json


def emit(args, payload: dict, text: str) -> None:
    print(to_json(payload) if args.json else text)


def table(rows: Sequence[Sequence[object]], header: Sequence[str]) -> str:
    cells = [[str(c) for c in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def one_line(message: object) -> str:
    return "; ".join(line.strip() for line in str(message).splitlines() if line.strip())


#: Units of the validation table: (small unit, its scale, large unit, its scale) per quantity
#: kind; the large one where a model's median error reaches 1 of it (a real robot's mm errors).
_ERROR_UNITS = {"m": ("um", 1e6, "mm", 1e3), "rad": ("urad", 1e6, "mrad", 1e3)}


def magnitude(value: float, si: str) -> str:
    """A length [m] or an angle [rad] in um or urad, or in mm or mrad from 1 of them on (a real
    robot's errors)."""
    small, small_scale, large, large_scale = _ERROR_UNITS[si]
    if abs(value) >= 1 / large_scale:
        return f"{value * large_scale:.3f} {large}"
    return f"{value * small_scale:.2f} {small}"


def calibration_text(args, meas, report, accuracy) -> list[str]:
    tr, fit = report.training_errors, report.fit
    dev = report.to_dict()["device_frame"]["base_in_device"]
    lines = [
        f"{args.model} calibration from {meas.n} poses ({report.measure}, {args.file})",
        f"  unknowns: {len(report.parameters)}, iterations: {fit.iterations}, "
        f"cost {fit.cost_initial:.4g} -> {fit.cost_final:.4g}, {fit.seconds:.2f} s",
        f"  training errors: mean position {magnitude(tr.mean_position, 'm')}, max "
        f"{magnitude(tr.max_position, 'm')}"
        + (
            f"; mean orientation {magnitude(tr.mean_orientation, 'rad')}"
            if np.isfinite(tr.mean_orientation)
            else ""
        ),
        f"  device frame: base at {np.round(dev['position'], 6).tolist()} m, rpy "
        f"{np.round(dev['rpy'], 6).tolist()} rad in the device frame",
    ]
    details = report.details
    if "noise_estimate" in details:
        lines.append("  noise: " + noise_text(details))
    if details.get("model_selection"):
        lines.extend(selection_text(details["model_selection"], meas.n))
    if "weak_directions" in details:
        n_place = len(report.parameters) - sum(
            p.name.startswith("device.") for p in report.parameters
        )
        weak = len(details["weak_directions"])
        check = details["noise_check"]
        held = f" ({weak} weak, held near the prior: see the report)" if weak else ""
        lines.append(
            f"  identified: {n_place - weak} of {n_place} placement directions{held}; reduced "
            f"chi-square {check['reduced_chi_square']:.3g}"
        )
    if accuracy is not None:
        a = accuracy.summary()
        lines.append(
            f"  predicted accuracy over {len(accuracy.position)} {args.accuracy_region} poses: "
            "position std "
            f"mean {magnitude(a.mean_point, 'm')}, max {magnitude(a.max_point, 'm')}; "
            f"orientation std mean {magnitude(a.mean_orientation, 'rad')}"
        )
    return lines


def noise_text(details: dict) -> str:
    """The noise line: per unit the estimate, and the given value when one was given; for a
    marker set, whether its markers differ and, when each was weighted with its own, their
    stds."""
    parts = []
    for unit, estimate in details["noise_estimate"].items():
        if unit == "markers":
            continue
        given = details["noise_given"].get(unit)
        parts.append(
            f"{magnitude(estimate, unit)} estimated"
            + ("" if given is None else f" ({magnitude(given, unit)} given, used)")
        )
    test = details.get("marker_noise_test")
    if test is not None:
        used = details["noise_used"].get("markers")
        parts[0] += " (pooled)" if used else ""
        verdict = f"{'differ' if test['differ'] else 'alike'} (Bartlett p {test['p_value']:.2g})"
        parts.append(
            f"markers {verdict}: "
            + (
                ", ".join(f"{name} {magnitude(std, 'm')}" for name, std in used.items()) + " used"
                if used
                else "pooled std used"
            )
        )
    rounds = details["noise_rounds"]
    return f"{', '.join(parts)} ({rounds} fit{'s' if rounds > 1 else ''})"


def selection_text(selection: dict, poses: int) -> list[str]:
    """The model-size table: per level unknowns, training and cross-validated RMS, the choice."""
    values = [
        v
        for r in selection["table"]
        for v in (r["training_rms_position"], r["cv_rms_position"])
        if v is not None and np.isfinite(v)
    ]
    small, small_scale, large, large_scale = _ERROR_UNITS["m"]
    big = max(values, default=0.0) >= 1 / large_scale  # one unit for the column set
    unit, factor, digits = (large, large_scale, 3) if big else (small, small_scale, 2)
    header = (
        "level",
        "unknowns",
        f"train RMS [{unit}]",
        f"CV RMS [{unit}]",
        "CV score",
        "kept",
    )

    def cell(value: float | None) -> str:
        return "-" if value is None or not np.isfinite(value) else f"{value * factor:.{digits}f}"

    rows = [
        (
            r["label"],
            r["unknowns"],
            cell(r["training_rms_position"]),
            cell(r["cv_rms_position"]),
            "-"
            if r["score"] is None or not np.isfinite(r["score"])
            else f"{r['score']:.3g} +- {r['standard_error']:.2g}",
            "yes" if r["chosen"] else "",
        )
        for r in selection["table"]
    ]
    kept = next(r for r in selection["table"] if r["chosen"])
    return [
        f"  model size ({selection['folds']}-fold cross-validation by pose, seed "
        f"{selection['seed']}{_subsample_text(selection, poses)}; position residuals' RMS per "
        "axis): "
        f"kept {selection['label']}: {kept['why']}",
        *("    " + line for line in table(rows, header).splitlines()),
    ]


def _subsample_text(selection: dict, poses: int) -> str:
    """Where the model size was chosen on fewer poses than the fit (``--selection-poses``)."""
    chosen_on = selection.get("selection_poses")
    if not chosen_on or chosen_on >= poses:
        return ""
    return f", on a seeded subsample of {chosen_on} of {poses} poses, then fitted on all"


def _error_quantities(summary: cal.ErrorSummary) -> dict[tuple[str, str], cal.ErrorStatistics]:
    """The rows of :func:`error_table` of one model: (name, SI unit) -> statistics."""
    rows: dict[tuple[str, str], cal.ErrorStatistics | None] = {}
    if len(summary.points) > 1:
        rows.update(((name, "m"), stats) for name, stats in summary.points)
        rows["all markers", "m"] = summary.position
    else:
        rows["position", "m"] = summary.position
    if summary.orientation is not None and summary.orientation.count:
        rows["orientation", "rad"] = summary.orientation
    nan = cal.ErrorStatistics.of([])
    return {key: nan if stats is None else stats for key, stats in rows.items()}


def error_table(summaries: Sequence[tuple[str, cal.ErrorSummary]]) -> str:
    """RMS, mean, median, 95th percentile and max of each model's errors, side by side: per
    point (each marker of a set), all points together, orientation; in um and urad, or mm and
    mrad where a model's median error is 1 mm or 1 mrad or more."""
    nan = cal.ErrorStatistics.of([])
    tables = [(model, _error_quantities(summary)) for model, summary in summaries]
    rows = []
    for name, si in tables[0][1]:
        stats = [quantities.get((name, si), nan) for _, quantities in tables]
        small, small_scale, large, large_scale = _ERROR_UNITS[si]
        medians = [s.median for s in stats if math.isfinite(s.median)]
        big = max(medians, default=0.0) >= 1 / large_scale
        unit, scale, digits = (large, large_scale, 3) if big else (small, small_scale, 2)
        for k, ((model, _), s) in enumerate(zip(tables, stats, strict=True)):
            values = (s.rms, s.mean, s.median, s.p95, s.max)
            label = f"{name} [{unit}]" if k == 0 else ""
            rows.append([label, model] + [f"{v * scale:.{digits}f}" for v in values])
    header = ["", "", "RMS", "mean", "median", f"{cal.PERCENTILE:g}%", "max"]
    return "\n".join("  " + line for line in table(rows, header).splitlines())
