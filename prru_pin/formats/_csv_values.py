"""The measurement CSV's rows: numbers parsed, ranges and actuator limits checked, marker sets
sorted out, the row count checked.

Part of :mod:`prru_pin.formats.measurements` (its module docstring describes the format).
"""

from __future__ import annotations

import array
import math
import warnings
from collections.abc import Iterator, Mapping

import numpy as np
import pinocchio as pin

from ..exceptions import MeasurementError, PrruWarning
from ..measures import MeasurementKind
from ..model import ClosedLoopModel
from ..reflectors import ReflectorsMeasurement
from ._csv_columns import ANGLES, UNITS, Layout, joint_unit, loader_held
from ._csv_stream import row_where

# Largest plausible |length| [m] of a measured coordinate: no laser tracker or camera measures a
# robot 100 m away, so a larger value is a file in other units (millimetres, most likely).
PLAUSIBLE_RANGE = 100.0
_MM_HINT = 'the file looks like millimetres: pass units="mm" (--units mm)'
_DEG_HINT = 'the joints look like degrees: pass angles="deg" (--angles deg)'


#: An actuator reading beyond its joint's limit by at most this fraction of the joint's range,
#: and at most :data:`LIMIT_SLACK` [m or rad], is an encoder at an end stop: it is set to the
#: limit, with a warning. Farther is an error.
LIMIT_SLACK_FRACTION = 0.05
#: The largest excess over a limit set to the limit, by unit [m, rad] (an encoder's few counts).
LIMIT_SLACK = {"m": 1e-3, "rad": 1e-2}
#: Two markers of a set whose coordinates differ by at most this on every row [m] are one marker
#: written twice (a copy to rounding; no instrument resolves a nanometre).
SAME_MARKER_TOL = 1e-9
#: Markers of a set whose distances vary less than this over the rows (largest std) [m] are a
#: rigid body the motion-capture software exported: raw markers scatter by their noise (>= 1e-5).
RIGID_BODY_STD = 1e-6


def _quaternion(convention: str, angles: np.ndarray) -> np.ndarray:
    """(4,) the quaternion ``x, y, z, w`` of orientation values in a convention [rad]."""
    if convention in ("xyzw", "wxyz"):
        return angles if convention == "xyzw" else angles[[1, 2, 3, 0]]
    if convention == "rpy":
        rotation = pin.rpy.rpyToMatrix(float(angles[0]), float(angles[1]), float(angles[2]))
    else:
        rotation = pin.exp3(angles)
    return np.array(pin.Quaternion(rotation).coeffs())


def _parse_row(
    row: list[str], layout: Layout, n_fields: int, where: str, source: str
) -> np.ndarray:
    """The used values of one data row, in ``layout.names`` order, as floats (file units)."""
    if len(row) != n_fields:
        raise MeasurementError(source, f"{where} has {len(row)} fields; the header has {n_fields}")
    values = np.empty(len(layout.names))
    for k, (name, col) in enumerate(zip(layout.names, layout.positions, strict=True)):
        text = row[col].strip()
        if not text:
            raise MeasurementError(source, f"{where}, column {name!r}: the value is empty")
        try:
            value = float(text)
        except ValueError:
            raise MeasurementError(
                source, f"{where}, column {name!r}: {text!r} is not a number"
            ) from None
        if not math.isfinite(value):
            raise MeasurementError(
                source, f"{where}, column {name!r}: {text!r} is not finite (NaN or inf)"
            )
        values[k] = value
    return values


def _span(values: np.ndarray, unit: str) -> str:
    return f"{float(values.min()):.6g} .. {float(values.max()):.6g} {unit}"


def _limit_message(
    values: np.ndarray,
    r: int,
    c: int,
    where: str,
    layout: Layout,
    clm: ClosedLoopModel,
    slack: np.ndarray,
) -> str:
    """The error of an actuator reading far outside its limits, with a hint when the whole
    file read in other units fits (and this column is off by more than the joint's range)."""
    n_file = len(layout.joints)
    joints = [clm.actuated_joints[j] for j in layout.joints]
    lim = clm.actuator_limits[list(layout.joints)]
    value, (lower, upper) = float(values[r, c]), lim[c].tolist()
    unit = joint_unit(clm, joints[c])
    shown = repr(value)
    if layout.scale[c] != 1.0:
        raw = float(value / layout.scale[c])
        shown += f" (the file's {raw!r} {'mm' if unit == 'm' else 'deg'})"
    message = (
        f"{where}, column {layout.names[c]!r} (actuator {joints[c]}): {shown} is outside its "
        f"limits [{lower!r}, {upper!r}]"
    )
    column = values[:, c]
    alternatives = {"m": ("mm", UNITS["mm"], layout.units == "m", "m", _MM_HINT)}
    alternatives["rad"] = ("degrees", ANGLES["deg"], layout.angles == "rad", "rad", _DEG_HINT)
    other, factor, applies, symbol, hint = alternatives[unit]
    same = [k for k in range(n_file) if joint_unit(clm, joints[k]) == unit]
    scaled = values[:, same] * factor
    fits = np.all(np.maximum(lim[same, 0] - scaled, scaled - lim[same, 1]) <= slack[same])
    worst = float(np.max(np.maximum(lower - column, column - upper)))
    # a hint only for numbers orders of magnitude off: beyond the limits by more than the range
    if applies and fits and worst > upper - lower:
        message += (
            f"; read as {symbol}, column {layout.names[c]!r} spans {_span(column, symbol)}; "
            f"read as {other}, {_span(column * factor, symbol)}, within its limits: {hint}"
        )
    return message


def _length_message(values: np.ndarray, r: int, c: int, where: str, layout: Layout) -> str:
    """The error of an implausible measured length, with both readings when mm would fit."""
    n_file, mm = len(layout.joints), UNITS["mm"]
    lengths = [n_file + k for k, u in enumerate(layout.kind.column_units) if u == "m"]
    value = float(values[r, c])
    message = (
        f"{where}, column {layout.names[c]!r}: {value!r} m is not a plausible measured "
        f"length (more than {PLAUSIBLE_RANGE!r} m from the device)"
    )
    if layout.units == "mm":
        return message + f" even read as millimetres (the file's {value / mm!r}); check its units"
    reach = float(np.abs(values[:, lengths]).max())
    if reach * mm > PLAUSIBLE_RANGE:
        return message + "; check the file's units"
    return message + (
        f"; read as m, the coordinates reach {reach:.6g} m from the device; read as mm, "
        f"{reach * mm:.6g} m: {_MM_HINT}"
    )


def check_ranges(
    values: np.ndarray, lines: np.ndarray, layout: Layout, clm: ClosedLoopModel, source: str
) -> tuple[np.ndarray, list[str]]:
    """Actuators within their limits, lengths plausible, over the whole file (so that a unit
    hint sees every row): the first offending row is an error; readings beyond a limit by less
    than the end-stop slack are set to the limit, with a warning (returned).

    Args:
        values: (m, n_file + kind.width) SI values (actuators first).
        lines: (m,) the file line of each row.
    """
    n_file = len(layout.joints)
    joints = list(layout.joints)
    lim = clm.actuator_limits[joints]
    lower, upper = lim[:, 0], lim[:, 1]
    acts = values[:, :n_file]
    units = np.array([joint_unit(clm, clm.actuated_joints[j]) for j in joints], dtype=object)
    fixed = np.array([LIMIT_SLACK[u] for u in units], dtype=float)
    slack = np.minimum(fixed, LIMIT_SLACK_FRACTION * (upper - lower))
    excess = np.maximum(lower - acts, acts - upper)
    far = excess > slack
    lengths = [n_file + k for k, u in enumerate(layout.kind.column_units) if u == "m"]
    implausible = np.abs(values[:, lengths]) > PLAUSIBLE_RANGE
    bad = far.any(axis=1) | implausible.any(axis=1)
    if bad.any():
        r = int(np.argmax(bad))
        where = row_where(r + 1, int(lines[r]))
        if far[r].any():
            message = _limit_message(values, r, int(np.argmax(far[r])), where, layout, clm, slack)
        else:
            c = lengths[int(np.argmax(implausible[r]))]
            message = _length_message(values, r, c, where, layout)
        raise MeasurementError(source, message)
    beyond = excess > 0
    if not beyond.any():
        return values, []
    with np.errstate(divide="ignore", invalid="ignore"):  # a joint of zero range is never here
        relative = np.where(beyond, excess / slack, -1.0)
    r, c = (int(i) for i in np.unravel_index(int(np.argmax(relative)), excess.shape))
    joint, unit = clm.actuated_joints[joints[c]], units[c]
    side, limit = ("lower", lower[c]) if acts[r, c] < lower[c] else ("upper", upper[c])
    warning = (
        f"{int(beyond.sum())} actuator reading(s) beyond their joint's limit by no more than "
        f"the end-stop slack ({LIMIT_SLACK_FRACTION:.0%} of the range, at most "
        f"{LIMIT_SLACK['m']:g} m or {LIMIT_SLACK['rad']:g} rad) set to the limit; the worst: "
        f"{row_where(r + 1, int(lines[r]))}, column {layout.names[c]!r} (actuator {joint}) "
        f"{float(acts[r, c])!r} {unit}, {side} limit {float(limit)!r}, excess "
        f"{float(excess[r, c]):.3g} {unit}"
    )
    out = values.copy()
    out[:, :n_file] = np.clip(acts, lower, upper)
    return out, [warning]


def parse_data(
    rows: Iterator[tuple[int, list[str]]],
    layout: Layout,
    n_fields: int,
    quaternion_tol: float,
    source: str,
    watched: Mapping[str, int],
) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[float, float]]]:
    """(m, n_file + kind.width) SI values of the data rows (an orientation converted to the pose
    kind's quaternion), validated row by row as they stream; (m,) their file lines; and the
    (min, max) in file units of each ``watched`` column (name -> position; a column not used,
    its cells that are no finite number skipped)."""
    n_file = len(layout.joints)
    out = array.array("d")  # 8 bytes a value: no per-row object is kept
    lines = array.array("q")
    seen: dict[bytes, tuple[int, int]] = {}
    spans: dict[str, tuple[float, float]] = {}
    rotation = layout.rotation
    k = 0
    for k, (line, row) in enumerate(rows, start=1):
        where = row_where(k, line)
        v = _parse_row(row, layout, n_fields, where, source) * layout.scale
        for name, position in watched.items():
            try:
                cell = float(row[position])
            except (ValueError, IndexError):
                continue
            if math.isfinite(cell):
                low, high = spans.get(name, (cell, cell))
                spans[name] = (min(low, cell), max(high, cell))
        reading = v[n_file:]
        if rotation is not None:
            quat = _quaternion(rotation.convention, reading[3:])
            if not np.isfinite(quat).all():  # angles so large that the conversion overflows
                raise MeasurementError(
                    source,
                    f"{where}: orientation ({', '.join(rotation.angles)}) = "
                    f"{tuple(reading[3:].tolist())} [rad] converts to no rotation (not finite)",
                )
            reading = np.concatenate([reading[:3], quat])
        reading, problem = layout.kind.check_row(reading, quaternion_tol)
        if problem is not None:
            raise MeasurementError(source, f"{where}: {problem}")
        # a real repeat of one actuator setting differs by its measurement noise; identical
        # values in every used column are a row copied twice (+ 0.0: -0.0 equals 0.0)
        key = (v + 0.0).tobytes()
        if key in seen:
            first, first_line = seen[key]
            raise MeasurementError(
                source,
                f"data rows {first} and {k} (1-based, header not counted; file lines "
                f"{first_line} and {line}) are identical in every used column "
                f"({', '.join(layout.names)})",
            )
        seen[key] = (k, line)
        out.extend(v[:n_file].tolist())
        out.extend(np.asarray(reading, dtype=float).tolist())
        lines.append(line)
    width = n_file + layout.kind.width
    values = np.frombuffer(out, dtype=float).reshape(k, width)
    return values, np.frombuffer(lines, dtype=np.int64), spans


def marker_set(
    values: np.ndarray, n_file: int, kind: MeasurementKind
) -> tuple[np.ndarray, MeasurementKind, list[str], list[str]]:
    """A marker set with its repeated markers dropped: (values, kind, warnings, notes)."""
    if not isinstance(kind, ReflectorsMeasurement) or kind.count < 2:
        return values, kind, [], []
    m, k = len(values), kind.count
    points = values[:, n_file:].reshape(m, k, 3)
    repeats: dict[int, int] = {}  # a marker -> the earlier marker it repeats (0-based)
    for b in range(k):
        for a in range(b):
            if a not in repeats and np.abs(points[:, b] - points[:, a]).max() <= SAME_MARKER_TOL:
                repeats[b] = a
                break
    warnings_: list[str] = []
    if repeats:
        kept = [i for i in range(k) if i not in repeats]
        same = "; ".join(
            f"marker {b + 1} (x{b + 1}, y{b + 1}, z{b + 1}) repeats marker {a + 1}"
            for b, a in repeats.items()
        )
        moved = [f"{i + 1} as {n + 1}" for n, i in enumerate(kept) if i != n]
        warnings_.append(
            f"{same} on every row (to {SAME_MARKER_TOL:g} m): dropped, {len(kept)} marker(s) "
            "kept" + (f", read in order (marker {', '.join(moved)})" if moved else "")
        )
        points = points[:, kept]
        kind = ReflectorsMeasurement(count=len(kept))
        values = np.hstack([values[:, :n_file], points.reshape(m, -1)])
    notes: list[str] = []
    pairs = [(a, b) for b in range(points.shape[1]) for a in range(b)]
    if pairs and m >= 3:
        distances = np.stack(
            [np.linalg.norm(points[:, a] - points[:, b], axis=1) for a, b in pairs]
        )
        std = float(distances.std(axis=1).max())
        if std < RIGID_BODY_STD:
            notes.append(
                f"the {points.shape[1]} markers keep their distances to {std:.2g} m (the largest "
                f"std over the {m} rows, below {RIGID_BODY_STD:g} m): a rigid body exported by "
                "the motion-capture software, not raw markers; their errors are correlated (one "
                "error of the body's pose per row), not independent"
            )
    return values, kind, warnings_, notes


#: A locked joint's column varying by more than this (in the file's unit) is a moving joint.
_LOCKED_SPAN = 1e-6


def moving_locked_joints(
    spans: Mapping[str, tuple[float, float]], clm: ClosedLoopModel, source: str
) -> list[str]:
    """Warnings (also returned as notes) for locked joints whose column moves over the rows:
    the model holds them fixed, so their readings are ignored and the model is not the robot
    the file measured."""
    held = loader_held(clm)
    out = []
    for name, (low, high) in spans.items():
        if high - low > _LOCKED_SPAN:
            text = (
                f"column {name!r} varies over the rows ({low:.6g} .. {high:.6g} in the file's "
                f"unit) but the model holds joint {name} fixed at {held[name][0]!r} (locked): its "
                "readings are ignored; unlock it (leave it out of --lock) to use them"
            )
            warnings.warn(PrruWarning(f"{source}: {text}"), stacklevel=3)
            out.append(text)
    return out


def check_count(
    m: int, kind: MeasurementKind, min_poses: int, n_parameters: int | None, source: str
) -> None:
    """Refuse fewer rows (``m``) than ``min_poses`` or than ``n_parameters`` need."""
    required, why = min_poses, f"at least {min_poses} poses are required (min_poses={min_poses})"
    if n_parameters is not None:
        needed = math.ceil(n_parameters / kind.dim)
        required = max(required, needed)
        why = (
            f"{n_parameters} parameters need at least {required} poses "
            f"({kind.dim} equations per {kind.name} measurement)"
        )
    if m < required:
        raise MeasurementError(source, f"the file has {m} data row(s); {why}")
