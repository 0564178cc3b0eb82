"""Motion capture (C3D) and a joint CSV to the measurement CSV: the marker-set kind.

:func:`import_c3d` reads the marker trajectories of a C3D file (`ezc3d
<https://github.com/pyomeca/ezc3d>`_; the ``recorders`` extra) and the robot's joints from a CSV
written on the same clock, finds where both stood still (:mod:`prru_pin.formats.stillness`, the rule
of :mod:`prru_pin.formats.bags`) and writes one row per still window: the mean actuators and the
mean of each chosen marker, columns ``x1, y1, z1 .. xk, yk, zk``
(``ReflectorsMeasurement(count=k)``: the markers' points on the platform are identified by the
calibration, or given to it).

- Markers are chosen by label (``POINT:LABELS``, then ``LABELS2`` .. for files of more than 255),
  in the order given: the first is marker 1.
- Units from ``POINT:UNITS`` (``mm``, ``cm`` or ``m``), converted to metres.
- Frame ``k`` of the file is at time ``(first_frame + k) / rate`` [s] (``first_frame`` 0-based
  as ezc3d gives it, ``rate`` the point rate): the joint CSV's times are on that clock. A lag
  between the two is measured all the same (:func:`prru_pin.formats.bags.join_streams`), refused
  beyond ``max_offset`` and reported.
- Gaps: a marker sample that is NaN or whose residual is negative (the C3D convention for an
  invalid point) is missing. A still window never holds a missing sample: a gap splits it, the
  longer still part is kept (shortened), and a window whose parts are all shorter than
  ``min_duration`` gives no row (dropped).

The joint CSV: a header row with a time column (``time`` by default, seconds) and the URDF names
of the model's actuated joints (any order; SI units, m or rad), one row per sample; other columns
are ignored and noted::

    time,limb1_p,limb2_p,limb3_p
    0.000,0.0886,0.0023,0.0952
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InvalidValueError, RecordingError
from ..measures import Measurements
from ..model import ClosedLoopModel
from ..outputs import PathLike
from ..reflectors import ReflectorsMeasurement
from .bags import MAX_OFFSET, RecordingImport, join_streams
from .reduction import close_matches, closest_first
from .stillness import MIN_DURATION, STILL_JOINTS, STILL_MARKERS, in_interval

#: C3D ``POINT:UNITS`` -> factor to metres.
UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
#: Largest joint CSV read [bytes]: 100 MB is hours of samples at 1 kHz.
MAX_JOINT_CSV = 100 * 2**20


def read_joint_csv(
    path: PathLike, clm: ClosedLoopModel, *, time_column: str = "time"
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The joint samples of a CSV (module doc).

    Args:
        path: the CSV file.
        clm: the model; its ``actuated_joints`` are the columns read.
        time_column: the name of the time column [s].

    Returns:
        (N,) times [s], (N, n_act) actuators [m or rad] in ``clm.actuated_joints`` order, and
        notes (the columns not used).

    Raises:
        RecordingError: a missing or unreadable file, no time column, a missing actuator
            column (its closest column named), a value that is not a finite number (its row and
            column), times that go back, no data row.
    """
    source = str(path)
    file = Path(path)
    if not file.is_file():
        raise RecordingError(source, "no such file")
    if file.stat().st_size > MAX_JOINT_CSV:
        raise RecordingError(source, f"larger than {MAX_JOINT_CSV} bytes: not a joint CSV")
    try:
        with file.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise RecordingError(source, f"cannot be read as CSV ({exc})") from exc
    if not rows:
        raise RecordingError(source, "the file is empty (no header row)")
    header = [c.strip() for c in rows[0]]
    wanted = [time_column, *clm.actuated_joints]
    for name in wanted:
        if name not in header:
            close = close_matches(name, [c for c in header if c not in wanted])
            raise RecordingError(
                source,
                f"no column {name!r}"
                + (f" (closest: {', '.join(map(repr, close))})" if close else "")
                + f"; expected {', '.join(wanted)} (time [s], then the actuated joints [m or "
                f"rad]); the header: {', '.join(header)}",
            )
    index = [header.index(name) for name in wanted]
    data = np.empty((len(rows) - 1, len(wanted)))
    for r, row in enumerate(rows[1:]):
        for c, k in enumerate(index):
            cell = row[k].strip() if k < len(row) else ""
            try:
                data[r, c] = float(cell)
            except ValueError:
                data[r, c] = math.nan
            if not math.isfinite(data[r, c]):
                raise RecordingError(
                    source, f"row {r + 1} (data rows from 1), column {wanted[c]!r}: {cell!r} is "
                    "not a finite number",
                )  # fmt: skip
    if not len(data):
        raise RecordingError(source, f"no data rows after the header {header}")
    back = np.flatnonzero(np.diff(data[:, 0]) < 0)
    if len(back):
        r = int(back[0]) + 2
        raise RecordingError(
            source,
            f"row {r}: time {float(data[r - 1, 0])!r} is before the row above "
            f"({float(data[r - 2, 0])!r})",
        )
    unused = [c for c in header if c not in wanted]
    notes = [f"{source}: columns not used: {', '.join(unused)}"] if unused else []
    return data[:, 0], data[:, 1:], notes


def _read_c3d(path: PathLike) -> Any:
    source = str(path)
    try:
        import ezc3d  # type: ignore[import-untyped, import-not-found, unused-ignore]
    except ImportError as exc:
        raise RecordingError(
            source, f"reading C3D files needs ezc3d: pip install 'prru-pin[recorders]' ({exc})"
        ) from exc
    if not Path(path).is_file():
        raise RecordingError(source, "no such file")
    try:
        return ezc3d.c3d(str(path))
    except (OSError, RuntimeError, ValueError) as exc:
        raise RecordingError(source, f"not a C3D file ezc3d can read ({exc})") from exc


def _labels(points: dict) -> list[str]:
    """Every point label: LABELS, then LABELS2, LABELS3, .. (files of more than 255 points)."""
    labels = list(points["LABELS"]["value"])
    k = 2
    while f"LABELS{k}" in points:
        labels += list(points[f"LABELS{k}"]["value"])
        k += 1
    return [str(label).strip() for label in labels]


def _marker_list(markers: Sequence[str] | str) -> list[str]:
    names = markers.split(",") if isinstance(markers, str) else list(markers)
    names = [str(n).strip() for n in names]
    if not names or not all(names) or len(set(names)) != len(names):
        raise InvalidValueError(
            "markers", markers, "one or more distinct marker labels (a list, or 'A,B,C')"
        )
    return names


def _markers(c3d: Any, names: list[str], source: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(N,) frame times [s], (N, 3 k) marker coordinates [m] (NaN: missing), and notes."""
    points = c3d["parameters"]["POINT"]
    labels = _labels(points)
    for name in names:
        if name not in labels:
            raise RecordingError(
                source,
                f"no marker labelled {name!r}; the file's labels: "
                f"{', '.join(closest_first(name, labels)) or 'none'}",
            )
    unit = str((points["UNITS"]["value"] or [""])[0]).strip()
    if unit not in UNITS:
        raise RecordingError(source, f"POINT:UNITS = {unit!r}: expected one of {', '.join(UNITS)}")
    rate = float(c3d["header"]["points"]["frame_rate"])
    if not rate > 0:
        raise RecordingError(source, f"point rate {rate!r} Hz: expected > 0")
    data = np.asarray(c3d["data"]["points"], dtype=float)  # (4, n_points, n_frames)
    residuals = np.asarray(c3d["data"]["meta_points"]["residuals"], dtype=float)
    cols, notes = [], []
    for k, name in enumerate(names, 1):
        i = labels.index(name)
        xyz = data[:3, i, :].T * UNITS[unit]
        missing = np.isnan(xyz).any(axis=1)
        if residuals.size:
            missing |= residuals[0, i, :] < 0
        xyz[missing] = np.nan
        cols.append(xyz)
        if missing.any():
            notes.append(f"marker {name!r} (marker {k}) missing in {int(missing.sum())} frame(s)")
    first = int(c3d["header"]["points"]["first_frame"])
    times = (first + np.arange(data.shape[2])) / rate
    notes.insert(
        0,
        f"{source}: {data.shape[2]} frames at {rate:g} Hz, units {unit}; markers "
        + ", ".join(f"{n} -> x{k}, y{k}, z{k}" for k, n in enumerate(names, 1)),
    )
    return times, np.hstack(cols), notes


def import_c3d(
    c3d: PathLike,
    joints_csv: PathLike,
    clm: ClosedLoopModel,
    *,
    markers: Sequence[str] | str,
    joint_threshold: float = STILL_JOINTS,
    marker_threshold: float = STILL_MARKERS,
    min_duration: float = MIN_DURATION,
    max_offset: float = MAX_OFFSET,
    time_column: str = "time",
) -> RecordingImport:
    """Static poses of a C3D file and a joint CSV as marker-set measurements (module doc).

    Args:
        c3d: the C3D file.
        joints_csv: the joint CSV on the C3D's clock (:func:`read_joint_csv`).
        clm: the model.
        markers: the labels of the platform's markers, in marker order (a list or ``"A,B,C"``).
        joint_threshold: largest peak-to-peak range of every joint in a still window [m or rad].
        marker_threshold: the same of each marker coordinate [m].
        min_duration: shortest still window, common to both streams [s].
        max_offset: largest accepted lag between the two clocks [s].
        time_column: the joint CSV's time column.

    Returns:
        The import, kind ``ReflectorsMeasurement(count=len(markers))`` (points to identify).

    Raises:
        RecordingError: not a C3D file, an unknown label (the file's labels listed), unknown
            units, a bad joint CSV (:func:`read_joint_csv`), a lag beyond ``max_offset``, no
            common still window (thresholds and longest stretches).
        InvalidValueError: bad ``markers``, thresholds, ``min_duration`` or ``max_offset``.
    """
    names = _marker_list(markers)
    for name, value in (
        ("joint_threshold", joint_threshold),
        ("marker_threshold", marker_threshold),
        ("min_duration", min_duration),
        ("max_offset", max_offset),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise InvalidValueError(name, value, "a finite value > 0")
    source = str(c3d)
    tm, xyz, marker_notes = _markers(_read_c3d(c3d), names, source)
    tj, q, joint_notes = read_joint_csv(joints_csv, clm, time_column=time_column)
    joint_signals = [(q[:, j], joint_threshold) for j in range(q.shape[1])]
    marker_signals = [(xyz[:, 3 * k : 3 * k + 3], marker_threshold) for k in range(len(names))]
    windows, lag, notes = join_streams(
        tj, joint_signals, tm, marker_signals,
        min_duration=min_duration, max_offset=max_offset, source=source,
        thresholds=f"joints {joint_threshold:g}, markers {marker_threshold:g} m",
    )  # fmt: skip
    shift = 0.0 if math.isnan(lag) else lag
    inside_j = [in_interval(tj, w) for w in windows]
    inside_m = [in_interval(tm - shift, w) for w in windows]
    actuators = np.array([q[m].mean(axis=0) for m in inside_j])
    values = np.array([xyz[m].mean(axis=0) for m in inside_m])
    counts = np.array([[m.sum(), n.sum()] for m, n in zip(inside_j, inside_m, strict=True)])
    all_notes = (
        *marker_notes,
        *joint_notes,
        *notes,
        "times: seconds on the joint CSV's clock (the C3D's)",
    )
    meas = Measurements(
        actuators, values, ReflectorsMeasurement(count=len(names)), source, notes=all_notes
    )
    return RecordingImport(meas, np.array(windows), counts, lag, (source, str(joints_csv)))


__all__ = ["MAX_JOINT_CSV", "UNITS", "import_c3d", "read_joint_csv"]
