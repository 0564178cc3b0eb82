"""Measurement files (CSV) and URDF export of a nominal or calibrated model.

Measurement CSV: a header row of named columns, then one data row per measurement. Column order
is free; the columns the reader does not use (timestamps, passive joints, labels, ...) are listed
in a note (``Measurements.notes``), never dropped silently.

- the actuator positions [m or rad], named one of two ways (not both in one header):

  - ``q1`` .. ``q{n_act}``, in the order of ``ClosedLoopModel.actuated_joints``; all of them;
  - the URDF names of the actuated joints (``limb1_p``, ...), in any order, as ROS exports and
    FIGAROH's files have them; an actuated joint the file does not list is *held*: its actuator
    column is one value on every row (``hold=``, default its home value, or the middle of its
    limits when the home is outside them), recorded in ``Measurements.held`` and a note; but a
    column that names no joint of the model and whose closest actuated joint
    (:func:`prru_pin.reduction.close_matches`; an absent joint first among equals) is one the
    file does not list is a misspelt actuator column (``elbow`` for ``elbow_joint``): an error
    naming both, unless ``hold=`` gives that joint (its absence is then deliberate);

- the columns of one measurement kind (:mod:`prru_pin.measures`), in the device frame: ``x, y, z``
  [m] for one point (``position``); ``x, y, z, qx, qy, qz, qw`` for a pose (unit quaternion,
  scalar last); ``x1, y1, z1 .. xk, yk, zk`` for a set of k markers (``reflectors``, their points
  in the measured frame unknown). The kind is the registered one whose columns are all present
  (the most columns wins); a kind whose columns are only partly present is refused.
- a pose's orientation in the other conventions tools write, converted to the quaternion as it is
  read (``orientation=``; by default from the header): roll-pitch-yaw ``phix, phiy, phiz``
  (FIGAROH) or ``roll, pitch, yaw``, as ``pinocchio.rpy``: ``R = Rz(yaw) Ry(pitch) Rx(roll)``;
  a rotation vector ``rvx, rvy, rvz`` (``R = exp3(v)``); ``rx, ry, rz`` as either, with
  ``orientation`` saying which; a quaternion scalar first (``orientation="wxyz"``: the four
  quaternion columns in file order are ``w, x, y, z``). Position and orientation may carry one
  number suffix: ``x1, y1, z1, phix1, phiy1, phiz1`` is one pose.

Lengths are in metres, or in millimetres with ``units="mm"`` (the kind's length columns and the
prismatic actuators are scaled); angles in radians, or in degrees with ``angles="deg"`` (the
revolute actuators, roll-pitch-yaw and rotation-vector columns). An actuator reading beyond its
limit by at most the end-stop slack (:data:`LIMIT_SLACK_FRACTION` of its range, at most
:data:`LIMIT_SLACK`) is set to the limit with a warning; farther is an error. The file is read as
a stream, row by row, with a size limit (``max_bytes``) and a line-length limit (2**20
characters).

URDF export: the model's URDF text is the template; every ``<joint>``'s ``<origin>`` is rewritten
from the Pinocchio model (so a calibrated model is exported with its identified geometry), every
other element (limits, axes, transmissions, ``<loop_closure>``, ``<measured_frame>``, comments) is
kept.

Every writer writes atomically (a temporary file in the target folder, then ``os.replace``) and
refuses to overwrite an existing file unless ``force=True``.
"""

from __future__ import annotations

import array
import csv
import io
import math
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Generator, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .._json import to_json
from ..exceptions import (
    InvalidValueError,
    MeasurementError,
    PrruWarning,
    UnknownNameError,
    UrdfError,
)
from ..measures import (
    MeasurementKind,
    Measurements,
    detect_kind,
    kinds_description,
    measurement_kind,
    measurement_kinds,
    missing_columns,
)
from ..model import ClosedLoopModel, calibrated_link_name
from ..outputs import write_outputs
from .reduction import (
    REASON_LOCKED,
    close_matches,
    closest_first,
    joint_origin,
    published_origin,
    reapply_held,
    restore_published,
    template_origin,
)
from ..reflectors import ReflectorsMeasurement

if TYPE_CHECKING:
    from _typeshed import WriteableBuffer

_ACTUATOR_COLUMN = re.compile(r"q(\d+)")
# A link's Pinocchio frame that is offset from its parent joint by more than this [m, rad] cannot
# be written: in a URDF, a link's frame is its parent joint's frame.
_FRAME_TOL = 1e-14
# The exported URDF must rebuild the model's placements to this [m, rad] (repr precision gives
# about 1e-16; rpy near pitch = +-pi/2 loses some digits).
_EXPORT_TOL = 1e-9

#: Largest measurement file :func:`read_measurements` reads by default [bytes] (512 MiB, about
#: 6 million pose rows): a bigger file is almost surely not a measurement file.
DEFAULT_MAX_BYTES = 512 * 2**20
# Longest line accepted [characters, line terminator not counted]. A pose row is about 200
# characters; a longer line is a file that is not line-oriented CSV (or has lost its newlines).
# Lines are read with readline(limit), so an endless line costs at most this much memory.
_MAX_LINE = 1 << 20
# Units of the lengths in a file -> factor to metres.
_UNITS = {"m": 1.0, "mm": 1e-3}
# Units of the angles in a file (revolute actuators, roll-pitch-yaw and rotation-vector columns)
# -> factor to radians.
_ANGLES = {"rad": 1.0, "deg": math.pi / 180.0}
# Largest plausible |length| [m] of a measured coordinate: no laser tracker or camera measures a
# robot 100 m away, so a larger value is a file in other units (millimetres, most likely).
PLAUSIBLE_RANGE = 100.0
_MM_HINT = 'the file looks like millimetres: pass units="mm" (--units mm)'
_DEG_HINT = 'the joints look like degrees: pass angles="deg" (--angles deg)'
#: Orientation conventions of a pose's columns (``orientation=``, ``--orientation``).
ORIENTATIONS = ("xyzw", "wxyz", "rpy", "rotvec")
# Orientation columns (components in order) -> the conventions they may hold, the default first.
_ROTATION_SETS: dict[tuple[str, ...], tuple[str, ...]] = {
    ("qx", "qy", "qz", "qw"): ("xyzw", "wxyz"),
    ("phix", "phiy", "phiz"): ("rpy",),  # FIGAROH's files
    ("roll", "pitch", "yaw"): ("rpy",),
    ("rvx", "rvy", "rvz"): ("rotvec",),
    ("rx", "ry", "rz"): ("rpy", "rotvec"),  # a UR controller's rx, ry, rz is a rotation vector
}
_ROTATION_COLUMN = re.compile(
    r"(qx|qy|qz|qw|phix|phiy|phiz|roll|pitch|yaw|rvx|rvy|rvz|rx|ry|rz)(\d*)"
)
_CONVENTIONS = {
    "xyzw": "a unit quaternion, scalar last (qx, qy, qz, qw, read by name)",
    "wxyz": "a unit quaternion, scalar first (the four columns in file order read as w, x, y, z)",
    "rpy": "roll, pitch, yaw as pinocchio.rpy: R = Rz(yaw) Ry(pitch) Rx(roll)",
    "rotvec": "a rotation vector (axis times angle: R = exp3(v))",
}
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


def _where(k: int, line: int) -> str:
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
        line = fh.readline(_MAX_LINE + 2)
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
        if len(line.rstrip("\r\n")) > _MAX_LINE:
            raise MeasurementError(
                source,
                f"file line {number} is longer than {_MAX_LINE} characters (the longest line "
                "accepted; a measurement row has a few hundred): not a line-oriented CSV file, "
                "or its newlines are lost",
            )
        yield line


def _rows(path: Path, source: str, max_bytes: int) -> Generator[tuple[int, list[str]], None, None]:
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


def _header_index(header: list[str], source: str) -> dict[str, int]:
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


def _unit(clm: ClosedLoopModel, joint: str) -> str:
    return "m" if clm.joint_kind(joint) == "prismatic" else "rad"


def _loader_held(clm: ClosedLoopModel) -> dict[str, tuple[float, str]]:
    """The joints the model's loader held: name -> (value [m or rad], why)."""
    return {
        str(name): (float(value), str(why)) for name, value, why in getattr(clm, "held_joints", ())
    }


def _check_hold(hold: object, clm: ClosedLoopModel) -> tuple[dict[str, float], list[str]]:
    """The held values by actuated joint name, each a finite value within its joint's limits;
    and notes. A joint the model's loader held already is left out (the loader applied its
    value: the command's ``--hold``); a different value for it is noted, not applied."""
    if hold is None:
        return {}, []
    if not isinstance(hold, Mapping):
        raise InvalidValueError(
            "hold", hold, "a mapping actuated joint name -> value [m or rad], or None"
        )
    limits = dict(zip(clm.actuated_joints, clm.actuator_limits.tolist(), strict=True))
    loader = _loader_held(clm)
    out: dict[str, float] = {}
    notes = []
    for name, value in hold.items():
        number = isinstance(value, (int, float, np.integer, np.floating))
        number = number and not isinstance(value, bool) and math.isfinite(float(value))
        if name in loader:
            held, why = loader[name]
            if not number:
                raise InvalidValueError(f"--hold {name}", value, "a finite value [m or rad]")
            if float(value) != held:
                notes.append(
                    f"--hold {name}={float(value)!r} is not applied: the model holds {name} at "
                    f"{held!r} ({why}); load the model with that value to change it"
                )
            continue
        if name not in limits:
            known = [*clm.actuated_joints, *loader]
            raise UnknownNameError("joint (--hold)", name, closest_first(name, known))
        lower, upper = limits[name]
        valid = (
            f"a finite value within the limits of actuated joint {name}, "
            f"[{lower!r}, {upper!r}] [{_unit(clm, name)}]"
        )
        if not number or not lower <= float(value) <= upper:
            # NaN fails lower <= v <= upper too
            raise InvalidValueError(f"--hold {name}", value, valid)
        out[name] = float(value)
    return out, notes


def _default_hold(clm: ClosedLoopModel, j: int) -> tuple[float, str]:
    """The value [m or rad] an actuated joint absent from a file is held at, and why: its home
    when within its limits, else the middle of its limits."""
    lower, upper = clm.actuator_limits[j].tolist()
    home = float(clm.q_home[clm.actuated_idx[j]])
    if lower <= home <= upper:
        return home, "the model's home"
    if math.isfinite(lower) and math.isfinite(upper):
        return 0.5 * (lower + upper), "the middle of its limits"
    return min(max(0.0, lower), upper), "0 brought within its limits"


def _actuator_columns(
    index: dict[str, int], clm: ClosedLoopModel, hold: dict[str, float], source: str
) -> tuple[list[tuple[str, int]], tuple[tuple[str, float, str], ...]]:
    """(column name, index in ``clm.actuated_joints``) of the actuator columns, in joint order,
    and the held joints (name, value, why). Numbered style (or no actuator column): all of
    q1..qn, some maybe absent from the file (the caller reports them). A column named as an
    actuated joint is read by its name, even when the name looks like ``q<k>``; an actuated
    joint the model's loader held is never read (its column, if any, is not used)."""
    joints, n_act = clm.actuated_joints, len(clm.actuated_joints)
    loader = _loader_held(clm)
    numbered = []
    for name in index:
        match = _ACTUATOR_COLUMN.fullmatch(name)
        if match and name not in joints:
            if not 1 <= int(match.group(1)) <= n_act:
                raise MeasurementError(
                    source,
                    f"column {name!r} has no actuator: the model has {n_act} actuated joints "
                    f"(q1..q{n_act} = {', '.join(joints)})",
                )
            numbered.append(name)
    named = [j for j in joints if j in index and j not in loader]
    if named and numbered:
        raise MeasurementError(
            source,
            f"the header mixes numbered actuator columns ({', '.join(numbered)}) and URDF names "
            f"of actuated joints ({', '.join(named)}); name every actuator one way: "
            f"q1..q{n_act} (in the order {', '.join(joints)}) or the joint names",
        )
    if not named:
        if numbered and hold:
            raise MeasurementError(
                source,
                f"--hold gives {', '.join(hold)}, but the file numbers its actuators q1..q{n_act}, "
                "which must all be present; hold applies to files that name the actuated "
                "joints by their URDF names and omit some",
            )
        return [(f"q{j + 1}", j) for j in range(n_act)], ()
    listed = [name for name in hold if name in index]
    if listed:
        raise MeasurementError(
            source,
            f"--hold gives {', '.join(listed)}, which the file lists (column "
            f"{', '.join(str(index[n] + 1) for n in listed)}, 1-based): a joint is either "
            "read from the file or held; hold only the actuated joints the file does not list ("
            f"{', '.join(j for j in joints if j not in index) or 'none: it lists them all'}), "
            f"or lock the joint too (--lock {listed[0]}) to hold it and ignore its column",
        )
    held = []
    for j, name in enumerate(joints):
        if name in named:
            continue
        if name in loader:
            value, why = loader[name][0], f"as the model holds it: {loader[name][1]}"
        elif name in hold:
            value, why = hold[name], "given"
        else:
            value, why = _default_hold(clm, j)
        held.append((name, value, why))
    return [(j, joints.index(j)) for j in named], tuple(held)


@dataclass(frozen=True)
class _Rotation:
    """A pose whose orientation columns are converted to the pose kind's quaternion.

    Attributes:
        convention: a key of ``_CONVENTIONS``.
        position: the x, y, z columns.
        angles: the orientation columns, in the order the convention reads them.
    """

    convention: str
    position: tuple[str, ...]
    angles: tuple[str, ...]


def _rotation(
    index: dict[str, int], joints: set[str], orientation: str | None, source: str
) -> _Rotation | None:
    """The pose columns of a header whose orientation the pose kind does not read as they are
    (another convention, numbered columns as FIGAROH's ``x1, .., phiz1``); None: none, or the
    plain ``x, y, z, qx, qy, qz, qw`` (:func:`prru_pin.measures.detect_kind` reads them)."""
    complete: list[tuple[tuple[str, ...], str]] = []
    names = [n for n in index if n not in joints]  # a joint may be named yaw or roll
    for stems in _ROTATION_SETS:
        found = [(m.group(1), m.group(2)) for m in map(_ROTATION_COLUMN.fullmatch, names) if m]
        for suffix in sorted({s for stem, s in found if stem in stems}):
            wanted = [stem + suffix for stem in stems]
            have = [c for c in wanted if c in index]
            if len(have) == len(wanted):
                complete.append((stems, suffix))
            elif stems[0] != "qx" or suffix:  # detect_kind names a partial pose quaternion
                absent = [c for c in wanted if c not in index]
                raise MeasurementError(
                    source,
                    f"only some orientation columns: has {', '.join(have)}, missing "
                    f"{', '.join(absent)}; give all of {', '.join(wanted)} or none",
                )
    fit = [c for c in complete if orientation is None or orientation in _ROTATION_SETS[c[0]]]
    if orientation is not None and not fit:
        valid = "; ".join(", ".join(s) for s, conv in _ROTATION_SETS.items() if orientation in conv)
        if complete:  # the file's own columns: name what would read them
            theirs = "; ".join(", ".join(s + suffix for s in stems) for stems, suffix in complete)
            readers = sorted({c for stems, _ in complete for c in _ROTATION_SETS[stems]})
            # only rx, ry, rz need to be told (rpy or rotvec); a quaternion reads xyzw by name
            told = any(stems == ("rx", "ry", "rz") for stems, _ in complete)
            hint = (
                f"its orientation columns are {theirs}: pass "
                + " or ".join(f"--orientation {c}" for c in readers)
                + ("" if told else ", or leave --orientation out")
            )
        else:
            hint = "it has no orientation columns (a position reading: leave --orientation out)"
        raise MeasurementError(
            source,
            f"orientation={orientation!r} reads {_CONVENTIONS[orientation]}, from columns "
            f"{valid} (with the same number suffix as x, y, z, if any); {hint}; the header "
            f"has {list(index)}",
        )
    if not fit:
        return None
    if len(fit) > 1:
        sets = "; ".join(", ".join(s + suffix for s in stems) for stems, suffix in fit)
        raise MeasurementError(
            source,
            f"the header has {len(fit)} sets of orientation columns ({sets}); one pose per "
            f"row is read: choose the convention with orientation= (--orientation, one of "
            f"{', '.join(ORIENTATIONS)}), or remove the other columns",
        )
    stems, suffix = fit[0]
    columns = tuple(stem + suffix for stem in stems)
    conventions = _ROTATION_SETS[stems]
    if orientation is None and stems[0] != "qx" and len(conventions) > 1:
        raise MeasurementError(
            source,
            f"columns {', '.join(columns)} may hold roll-pitch-yaw angles or a rotation vector "
            "(a UR controller's pose); say which: orientation='rpy' or 'rotvec' (--orientation "
            "rpy, --orientation rotvec)",
        )
    convention = orientation or conventions[0]
    if convention == "wxyz":  # the columns in file order are w, x, y, z
        columns = tuple(sorted(columns, key=index.__getitem__))
    position = tuple(c + suffix for c in "xyz")
    missing = [c for c in position if c not in index]
    if missing:
        raise MeasurementError(
            source,
            f"orientation columns {', '.join(columns)} without their position: missing "
            f"column(s) {', '.join(missing)}; a pose is {', '.join(position + columns)}",
        )
    if convention == "xyzw" and not suffix:
        return None
    return _Rotation(convention, position, columns)


def _quaternion(convention: str, angles: np.ndarray) -> np.ndarray:
    """(4,) the quaternion ``x, y, z, w`` of orientation values in a convention [rad]."""
    if convention in ("xyzw", "wxyz"):
        return angles if convention == "xyzw" else angles[[1, 2, 3, 0]]
    if convention == "rpy":
        rotation = pin.rpy.rpyToMatrix(float(angles[0]), float(angles[1]), float(angles[2]))
    else:
        rotation = pin.exp3(angles)
    return np.array(pin.Quaternion(rotation).coeffs())


@dataclass(frozen=True)
class _Layout:
    """What the used values of a data row are and where they are.

    Attributes:
        names: the used columns, the file's actuators first (in actuated-joint order), then the
            kind's columns (or a converted pose's position and orientation columns).
        positions: their positions in a row (0-based).
        joints: for each actuator column, its index in ``clm.actuated_joints``.
        held: the held joints, their values [m or rad] and why.
        kind: the measurement kind.
        scale: (len(names),) factor to SI units of each used column.
        rotation: the orientation to convert to the pose kind's quaternion, or None.
        units: the unit of the file's lengths (a key of ``_UNITS``).
        angles: the unit of the file's angles (a key of ``_ANGLES``).
    """

    names: tuple[str, ...]
    positions: tuple[int, ...]
    joints: tuple[int, ...]
    held: tuple[tuple[str, float, str], ...]
    kind: MeasurementKind
    scale: np.ndarray
    rotation: _Rotation | None
    units: str
    angles: str


def _check_misspelt(
    index: dict[str, int],
    used: list[str],
    read: list[int],
    clm: ClosedLoopModel,
    hold: dict[str, float],
    source: str,
) -> None:
    """Refuse a column that is no name of the model and whose closest actuated joint the file
    does not list (``elbow`` for ``elbow_joint``): a typo, which would hold that joint instead of
    reading it. A ``hold`` of that joint makes its absence deliberate (the column is then noted
    as not used)."""
    loader = _loader_held(clm)
    joints = clm.actuated_joints
    absent = {joints[j] for j in range(len(joints))} - {joints[j] for j in read}
    absent -= set(loader) | set(hold)
    known = set(clm.model.names) | set(loader) | set(used)
    # the absent joints first: a tie between an absent and a listed joint is the typo
    order = sorted(joints, key=lambda j: j not in absent)
    for column in index:
        if column in known or _ACTUATOR_COLUMN.fullmatch(column):
            continue
        close = close_matches(column, order)
        if close and close[0] in absent:
            joint = close[0]
            raise MeasurementError(
                source,
                f"column {column!r} (column {index[column] + 1}, 1-based) names no joint of the "
                f"model, and its closest actuated joint {joint!r} is not in the file: a "
                f"misspelt actuator column? Rename it {joint!r}, or hold the joint deliberately "
                f"(--hold {joint}=VALUE, hold={{{joint!r}: value}}); actuated joints: "
                f"{', '.join(closest_first(column, order))}",
            )


def _columns(
    header: list[str],
    clm: ClosedLoopModel,
    hold: dict[str, float],
    units: str,
    angles: str,
    orientation: str | None,
    source: str,
) -> _Layout:
    """The layout of the file's rows, from its header."""
    names = [c.strip() for c in header]
    index = _header_index(header, source)
    actuators, held = _actuator_columns(index, clm, hold, source)
    rotation = _rotation(index, set(clm.model.names), orientation, source)
    if rotation is not None:
        kind: MeasurementKind | None = measurement_kind("pose")
        kind_columns = list(rotation.position + rotation.angles)
    else:
        kind = detect_kind(list(index), source)
        kind_columns = list(kind.columns) if kind is not None else []
    present = [(c, j) for c, j in actuators if c in index]
    _check_misspelt(
        index, [c for c, _ in present] + kind_columns, [j for _, j in present], clm, hold, source
    )
    missing = [c for c, _ in actuators if c not in index]
    if kind is None:
        missing += missing_columns(list(index))
    if missing or kind is None:
        hint = ""
        if len(names) == 1 and any(sep in names[0] for sep in ";\t|"):
            hint = "; the header is a single column: the file must be comma-separated"
        numbered = ", ".join(f"q{j}" for j in range(1, len(clm.actuated_joints) + 1))
        joints = ", ".join(clm.actuated_joints)
        raise MeasurementError(
            source,
            f"missing column(s) {', '.join(missing)}; the header has {names}; required: "
            f"{numbered} (actuators {joints} [m or rad]; the actuated joints may also be named "
            f"by their URDF names {joints}, in any order, the unlisted ones then held) "
            f"and the columns of one measurement kind ({kinds_description()}){hint}",
        )
    length, angle = _UNITS[units], _ANGLES[angles]
    scale = [length if _unit(clm, clm.actuated_joints[j]) == "m" else angle for _, j in actuators]
    if rotation is not None:
        turns = rotation.convention in ("rpy", "rotvec")
        scale += [length] * 3 + [angle if turns else 1.0] * len(rotation.angles)
    else:
        scale += [length if u == "m" else 1.0 for u in kind.column_units]
    used = [c for c, _ in actuators] + kind_columns
    return _Layout(
        names=tuple(used),
        positions=tuple(index[c] for c in used),
        joints=tuple(j for _, j in actuators),
        held=held,
        kind=kind,
        scale=np.array(scale),
        rotation=rotation,
        units=units,
        angles=angles,
    )


def _parse_row(
    row: list[str], layout: _Layout, n_fields: int, where: str, source: str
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


def _check_options(
    min_poses: object,
    quaternion_tol: object,
    n_parameters: object,
    units: object,
    max_bytes: object,
    orientation: object,
    angles: object,
) -> None:
    if isinstance(min_poses, bool) or not isinstance(min_poses, (int, np.integer)) or min_poses < 1:
        raise InvalidValueError("min_poses", min_poses, "an integer >= 1")
    if not (isinstance(quaternion_tol, (int, float)) and 0 <= quaternion_tol < 1):
        raise InvalidValueError("quaternion_tol", quaternion_tol, "a number in [0, 1)")
    if n_parameters is not None and (
        isinstance(n_parameters, bool)
        or not isinstance(n_parameters, (int, np.integer))
        or n_parameters < 0
    ):
        raise InvalidValueError("n_parameters", n_parameters, "an integer >= 0 or None")
    if not isinstance(units, str) or units not in _UNITS:
        raise InvalidValueError(
            "units", units, f"one of {', '.join(map(repr, _UNITS))} (the unit of the lengths)"
        )
    if not isinstance(angles, str) or angles not in _ANGLES:
        raise InvalidValueError(
            "angles",
            angles,
            f"one of {', '.join(map(repr, _ANGLES))} (the unit of the revolute joints and of "
            "the roll-pitch-yaw and rotation-vector columns)",
        )
    if orientation is not None and (
        not isinstance(orientation, str) or orientation not in ORIENTATIONS
    ):
        raise InvalidValueError(
            "orientation",
            orientation,
            "None (from the header) or one of "
            + "; ".join(f"{k!r}: {text}" for k, text in _CONVENTIONS.items()),
        )
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, (int, np.integer)) or max_bytes < 1:
        raise InvalidValueError("max_bytes", max_bytes, "an integer >= 1 [bytes]")


def _span(values: np.ndarray, unit: str) -> str:
    return f"{float(values.min()):.6g} .. {float(values.max()):.6g} {unit}"


def _limit_message(
    values: np.ndarray,
    r: int,
    c: int,
    where: str,
    layout: _Layout,
    clm: ClosedLoopModel,
    slack: np.ndarray,
) -> str:
    """The error of an actuator reading far outside its limits, with a hint when the whole
    file read in other units fits (and this column is off by more than the joint's range)."""
    n_file = len(layout.joints)
    joints = [clm.actuated_joints[j] for j in layout.joints]
    lim = clm.actuator_limits[list(layout.joints)]
    value, (lower, upper) = float(values[r, c]), lim[c].tolist()
    unit = _unit(clm, joints[c])
    shown = repr(value)
    if layout.scale[c] != 1.0:
        raw = float(value / layout.scale[c])
        shown += f" (the file's {raw!r} {'mm' if unit == 'm' else 'deg'})"
    message = (
        f"{where}, column {layout.names[c]!r} (actuator {joints[c]}): {shown} is outside its "
        f"limits [{lower!r}, {upper!r}]"
    )
    column = values[:, c]
    alternatives = {"m": ("mm", _UNITS["mm"], layout.units == "m", "m", _MM_HINT)}
    alternatives["rad"] = ("degrees", _ANGLES["deg"], layout.angles == "rad", "rad", _DEG_HINT)
    other, factor, applies, symbol, hint = alternatives[unit]
    same = [k for k in range(n_file) if _unit(clm, joints[k]) == unit]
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


def _length_message(values: np.ndarray, r: int, c: int, where: str, layout: _Layout) -> str:
    """The error of an implausible measured length, with both readings when mm would fit."""
    n_file, mm = len(layout.joints), _UNITS["mm"]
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


def _check_ranges(
    values: np.ndarray, lines: np.ndarray, layout: _Layout, clm: ClosedLoopModel, source: str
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
    units = np.array([_unit(clm, clm.actuated_joints[j]) for j in joints], dtype=object)
    fixed = np.array([LIMIT_SLACK[u] for u in units], dtype=float)
    slack = np.minimum(fixed, LIMIT_SLACK_FRACTION * (upper - lower))
    excess = np.maximum(lower - acts, acts - upper)
    far = excess > slack
    lengths = [n_file + k for k, u in enumerate(layout.kind.column_units) if u == "m"]
    implausible = np.abs(values[:, lengths]) > PLAUSIBLE_RANGE
    bad = far.any(axis=1) | implausible.any(axis=1)
    if bad.any():
        r = int(np.argmax(bad))
        where = _where(r + 1, int(lines[r]))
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
        f"{_where(r + 1, int(lines[r]))}, column {layout.names[c]!r} (actuator {joint}) "
        f"{float(acts[r, c])!r} {unit}, {side} limit {float(limit)!r}, excess "
        f"{float(excess[r, c]):.3g} {unit}"
    )
    out = values.copy()
    out[:, :n_file] = np.clip(acts, lower, upper)
    return out, [warning]


def _parse_data(
    rows: Iterator[tuple[int, list[str]]],
    layout: _Layout,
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
        where = _where(k, line)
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


def _marker_set(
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


def _read_notes(header: list[str], layout: _Layout, clm: ClosedLoopModel) -> list[str]:
    """The notes of a read: columns not used, held joints, the orientation convention."""
    notes = []
    if layout.rotation is not None and layout.rotation.convention != "xyzw":
        conv = layout.rotation.convention
        unit = f" [{layout.angles}]" if conv in ("rpy", "rotvec") else ""
        notes.append(
            f"orientation read from {', '.join(layout.rotation.angles)} as "
            f"{_CONVENTIONS[conv]}{unit}"
        )
    if layout.held:
        held = ", ".join(
            f"{name} at {value!r} {_unit(clm, name)} ({why})" for name, value, why in layout.held
        )
        first = layout.held[0][0]
        notes.append(
            f"actuated joint(s) not in the file, held: {held}; give other values with "
            f"hold={{{first!r}: value}} (--hold {first}=VALUE, once per joint)"
        )
    used = set(layout.names)
    if isinstance(layout.kind, ReflectorsMeasurement):  # its dropped markers are warned about
        used |= set(layout.kind.columns)
    names = [c.strip() for c in header]
    unused = [n for n in names if n and n not in used]
    unnamed = sum(1 for n in names if not n)
    if unused or unnamed:
        loader = _loader_held(clm)
        listed = [f"{n} (a joint the model holds)" if n in loader else n for n in unused]
        if unnamed:
            listed.append(f"{unnamed} unnamed column(s)")
        notes.append(f"columns not used: {', '.join(listed)}")
    return notes


def _regular_file(path: str | Path) -> tuple[Path, str]:
    """(path, its text) of an existing regular file (a FIFO or a folder is refused)."""
    path = Path(path)
    if not path.exists():
        raise MeasurementError(str(path), "no such file")
    if not path.is_file():
        raise MeasurementError(str(path), "not a regular file")
    return path, str(path)


def read_measurements(
    path: str | Path,
    clm: ClosedLoopModel,
    *,
    min_poses: int = 1,
    quaternion_tol: float = 1e-6,
    n_parameters: int | None = None,
    units: str = "m",
    hold: Mapping[str, float] | None = None,
    max_bytes: int = DEFAULT_MAX_BYTES,
    orientation: str | None = None,
    angles: str = "rad",
) -> Measurements:
    """Read and validate a measurement CSV file (opened read-only, read as a stream).

    Args:
        path: the CSV file (format: module docstring).
        clm: the model; gives the names, number, order, kinds and limits of the actuators.
        min_poses: fewest data rows accepted.
        quaternion_tol: largest accepted ``| |q| - 1 |`` of a quaternion; within it, the
            quaternion is normalised.
        n_parameters: number of parameters the measurements will identify, or None; raises the
            required row count to ``ceil(n_parameters / e)`` (``e`` = the kind's residual rows per
            measurement) and explains the requirement in the error message.
        units: unit of the file's lengths, ``"m"`` or ``"mm"``. With ``"mm"`` the kind's length
            columns (``MeasurementKind.column_units`` ``"m"``) and the prismatic actuators are
            multiplied by 1e-3 before any check.
        hold: actuated joint name -> value [m or rad, SI whatever ``units``] for the actuated
            joints a file with URDF-named actuator columns does not list; an unlisted joint
            without a value is held at its home value (``clm.q_home``) when within its limits,
            else at the middle of its limits, with a note. Only for such files; None: nothing
            given. A joint the model's loader held (``clm.held_joints``) is accepted and left
            out (the loader applied its value; a different value is noted, not applied).
        max_bytes: largest file accepted [bytes], checked on its size and while reading.
        orientation: the convention of a pose's orientation columns (:data:`ORIENTATIONS`;
            module docstring); None: from the header. ``"rpy"`` is
            :func:`pinocchio.rpy.rpyToMatrix`, ``R = Rz(yaw) Ry(pitch) Rx(roll)``; ``rx, ry,
            rz`` columns need it given (roll-pitch-yaw or a UR controller's rotation vector).
        angles: unit of the file's angles, ``"rad"`` or ``"deg"``: the revolute actuators and
            the roll-pitch-yaw and rotation-vector columns (``"deg"``: multiplied by pi/180).

    Returns:
        The measurements, SI units: ``actuators`` (m, n_act) [m or rad] in
        ``clm.actuated_joints`` order (a held joint's column is its held value),
        ``values`` (m, kind.width), ``kind`` from the columns, ``source`` the path, ``held``
        ``((name, value), ...)`` the held joints in ``clm.actuated_joints`` order, and
        ``notes``, one line each: the columns not used, the held joints, the orientation
        convention read, and the warnings (also issued as :class:`PrruWarning`): readings
        beyond a limit by less than the end-stop slack (:data:`LIMIT_SLACK_FRACTION` of the
        range, at most :data:`LIMIT_SLACK`) set to the limit, with the worst excess; markers
        of a set repeating another on every row (to :data:`SAME_MARKER_TOL`), dropped; and the
        note of a rigid-body export (inter-marker distances steadier than
        :data:`RIGID_BODY_STD`). A marker set (``x1, y1, z1 .. zk``) is read as
        ``ReflectorsMeasurement(count=k)``: no points, to be identified or given.

    Raises:
        MeasurementError: missing, unreadable, empty or too large (``max_bytes``) file, a line
            longer than 2**20 characters, no data rows, missing columns, a misspelt actuator
            column (module docstring), actuators both numbered
            and named, only some of a kind's (or an orientation's) columns, several orientation
            sets, ``rx, ry, rz`` without ``orientation``, a non-numeric, empty, NaN or inf
            value, a non-unit quaternion, an actuator outside its limits by more than the slack
            (with a hint when the file looks like millimetres or degrees: the whole file fits
            in them and the numbers are off by more than the joint's range), a length beyond
            100 m (with both readings when the file looks like millimetres), a ``hold`` of a
            joint the file lists (or of a numbered file), two identical rows, or too few rows.
            Row numbers in the messages count data rows from 1 (header not counted).
        InvalidValueError: bad ``min_poses``, ``quaternion_tol``, ``n_parameters``, ``units``,
            ``angles``, ``orientation`` or ``max_bytes``; a ``hold`` value that is not finite or
            outside its joint's limits.
        UnknownNameError: a ``hold`` name that is not an actuated joint.
    """
    _check_options(min_poses, quaternion_tol, n_parameters, units, max_bytes, orientation, angles)
    held_values, hold_notes = _check_hold(hold, clm)
    path, source = _regular_file(path)
    rows = _rows(path, source, int(max_bytes))
    try:
        first = next(rows, None)
        if first is None:
            raise MeasurementError(source, "the file is empty (no header row)")
        header = first[1]
        layout = _columns(header, clm, held_values, units, angles, orientation, source)
        locked = {n for n, (_, why) in _loader_held(clm).items() if why == REASON_LOCKED}
        watched = {c.strip(): k for k, c in enumerate(header) if c.strip() in locked}
        values, lines, spans = _parse_data(
            rows, layout, len(header), quaternion_tol, source, watched
        )
    finally:
        rows.close()
    if not len(values):
        raise MeasurementError(
            source, f"no data rows after the header {[c.strip() for c in header]}"
        )
    moving = _moving_locked_joints(spans, clm, source)
    return _measurements(
        values, lines, header, layout, clm, hold_notes + moving, min_poses, n_parameters, source
    )


#: A locked joint's column varying by more than this (in the file's unit) is a moving joint.
_LOCKED_SPAN = 1e-6


def _moving_locked_joints(
    spans: Mapping[str, tuple[float, float]], clm: ClosedLoopModel, source: str
) -> list[str]:
    """Warnings (also returned as notes) for locked joints whose column moves over the rows:
    the model holds them fixed, so their readings are ignored and the model is not the robot
    the file measured."""
    held = _loader_held(clm)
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


def _measurements(
    values, lines, header, layout, clm, hold_notes, min_poses, n_parameters, source
) -> Measurements:
    """The parsed rows checked (ranges, marker sets, count) and turned into measurements."""
    values, warned = _check_ranges(values, lines, layout, clm, source)
    n_file = len(layout.joints)
    values, kind, repeated, rigid = _marker_set(values, n_file, layout.kind)
    _check_count(len(values), kind, min_poses, n_parameters, source)
    actuators = np.empty((len(values), len(clm.actuated_joints)))
    actuators[:, list(layout.joints)] = values[:, :n_file]
    for name, value, _ in layout.held:
        actuators[:, clm.actuated_joints.index(name)] = value
    for text in warned + repeated:
        warnings.warn(PrruWarning(f"{source}: {text}"), stacklevel=3)
    notes = hold_notes + _read_notes(header, layout, clm) + warned + repeated + rigid
    held = tuple((name, value) for name, value, _ in layout.held)
    return Measurements(actuators, values[:, n_file:], kind, source, held, tuple(notes))


def _check_count(
    m: int, kind: MeasurementKind, min_poses: int, n_parameters: int | None, source: str
) -> None:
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


def _format_float(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (repr); -0.0 is written 0.0."""
    return repr(float(value) + 0.0)


def measurements_csv(
    meas: Measurements, *, extra_columns: dict[str, np.ndarray] | None = None
) -> str:
    """The CSV text of measurements, in the format :func:`read_measurements` reads, exactly.

    Args:
        meas: the measurements.
        extra_columns: more columns, after the standard ones: name -> (m,) values (numbers are
            written with full precision, other values with ``str``). Names must not be standard
            column names (``q<k>`` or a measurement kind's columns).

    Raises:
        InvalidValueError: a bad extra column.
    """
    if not isinstance(meas, Measurements):
        raise InvalidValueError("meas", type(meas).__name__, "a Measurements instance")
    header = [f"q{i}" for i in range(1, meas.n_actuators + 1)] + list(meas.kind.columns)
    cells = [[_format_float(v) for v in row] for row in np.hstack([meas.actuators, meas.values])]
    reserved = {c for k in measurement_kinds() for c in measurement_kind(k).columns}
    for name, values in (extra_columns or {}).items():
        if (
            not isinstance(name, str)
            or not name
            or name != name.strip()
            or name in reserved
            or (_ACTUATOR_COLUMN.fullmatch(name))
        ):
            raise InvalidValueError(
                "extra column name",
                name,
                "a non-empty name without surrounding spaces, not q<k> nor a measurement "
                f"column ({', '.join(sorted(reserved))})",
            )
        col = np.asarray(values)
        if col.shape != (meas.n,):
            raise InvalidValueError(
                f"extra column {name!r}", f"shape {col.shape}", f"({meas.n},) values, one per row"
            )
        numeric = np.issubdtype(col.dtype, np.number) or col.dtype == bool
        for row, v in zip(cells, col.tolist(), strict=True):
            row.append(_format_float(v) if numeric else str(v))
        header.append(name)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(cells)
    return buffer.getvalue()


def write_measurements(
    path: str | Path,
    meas: Measurements,
    *,
    force: bool = False,
    extra_columns: dict[str, np.ndarray] | None = None,
) -> Path:
    """Write measurements as CSV (:func:`measurements_csv`), atomically.

    Args:
        path: the output file; its folder must exist.
        meas: the measurements.
        force: overwrite an existing (regular) file.
        extra_columns: see :func:`measurements_csv`.

    Returns:
        The path written.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        OutputPathError: a path that is not a regular file (a device, a folder), or in no
            writable folder.
        InvalidValueError: a bad extra column.
    """
    return _atomic_write(path, measurements_csv(meas, extra_columns=extra_columns), force)


def _atomic_write(path: str | Path, text: str, force: bool) -> Path:
    """Write text through :func:`prru_pin.outputs.write_outputs` (one output): a temporary file
    beside ``path``, then a rename; never onto anything but a regular file.

    Returns:
        ``path`` as given.
    """
    write_outputs({path: text}, force=force)
    return Path(path)


def write_json(path: str | Path, obj: object, *, force: bool = False) -> Path:
    """Write a JSON document (indented, NaN written as null) atomically; see :func:`write_urdf`."""
    return _atomic_write(path, to_json(obj) + "\n", force)


def _parse_template(xml: str, source: str) -> tuple[list[str], ET.Element]:
    """Parse URDF text keeping comments: (comments before the root, root element)."""
    builder = ET.TreeBuilder(insert_comments=True)
    parser = ET.XMLPullParser(events=("start", "comment"), _parser=ET.XMLParser(target=builder))
    prolog: list[str] = []
    root: ET.Element | None = None
    try:
        parser.feed(xml)
        for event, element in parser.read_events():  # type: ignore[misc]  # typeshed: 2-tuples
            if not isinstance(element, ET.Element):  # start and comment events give elements
                continue
            if event == "start" and root is None:
                root = element
            elif event == "comment" and root is None:
                prolog.append(element.text or "")
        parser.close()
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    if root is None or root.tag != "robot":
        raise UrdfError(source, "the URDF template has no <robot> root element")
    return prolog, root


def _body_frame(model: pin.Model, link: str | None, joint: str, source: str) -> pin.Frame:
    if link is None or not model.existFrame(link, pin.FrameType.BODY):
        raise UrdfError(
            source, f"joint {joint!r} names link {link!r}, which is not a link of the model"
        )
    return model.frames[model.getFrameId(link, pin.FrameType.BODY)]


def _set_origin(element: ET.Element, parent_M_child: pin.SE3) -> None:
    origin = element.find("origin")
    if origin is None:
        origin = ET.SubElement(element, "origin")
    rpy = pin.rpy.matrixToRpy(parent_M_child.rotation)
    origin.set("rpy", " ".join(_format_float(v) for v in rpy))
    origin.set("xyz", " ".join(_format_float(v) for v in parent_M_child.translation))


def _joint_origins(
    clm: ClosedLoopModel, root: ET.Element
) -> tuple[dict[str, pin.SE3], pin.SE3 | None]:
    """``parent_M_child`` of every URDF joint of the (reduced) template, from the Pinocchio
    model; and ``link_M_measured``, the measured frame's offset from its link when that link is a
    movable joint's child and the model moves the frame off it (None otherwise)."""
    model, source = clm.model, clm.source
    origins: dict[str, pin.SE3] = {}
    link_M_measured = _measured_offset(clm, root)
    children: set[str] = set()
    movable = []
    for element in root.findall("joint"):  # direct children: <transmission> has <joint> too
        name, jtype = str(element.get("name")), element.get("type")
        parent_el, child_el = element.find("parent"), element.find("child")
        parent = None if parent_el is None else parent_el.get("link")
        child = None if child_el is None else child_el.get("link")
        children.add(str(child))
        parent_frame = _body_frame(model, parent, name, source)
        child_frame = _body_frame(model, child, name, source)
        # the measured link's own frame is its joint's; the model's placement is the measured one
        moved_off = link_M_measured is not None and parent == clm.measured_frame
        j_M_parent = pin.SE3.Identity() if moved_off else parent_frame.placement
        if jtype == "fixed":
            # Pinocchio merged the fixed joint: both links are frames of one supporting joint
            if parent_frame.parentJoint != child_frame.parentJoint:
                raise UrdfError(
                    source,
                    f"fixed joint {name!r}: links {parent!r} and {child!r} hang from different "
                    "Pinocchio joints; the model was not built from this URDF",
                )
            origins[name] = j_M_parent.actInv(child_frame.placement)
            continue
        if not model.existJointName(name):
            raise UrdfError(
                source,
                f"URDF joint {name!r} ({jtype}) is not a joint of the Pinocchio model; "
                f"its joints: {', '.join(list(model.names)[1:])}",
            )
        jid = model.getJointId(name)
        movable.append(name)
        if model.parents[jid] != parent_frame.parentJoint:
            raise UrdfError(
                source,
                f"joint {name!r}: its parent link {parent!r} is not on its Pinocchio "
                "parent joint; the model was not built from this URDF",
            )
        offset = np.max(np.abs(child_frame.placement.homogeneous - np.eye(4)))
        moved = link_M_measured is not None and child == clm.measured_frame
        if child_frame.parentJoint != jid or (offset > _FRAME_TOL and not moved):
            raise UrdfError(
                source,
                f"link {child!r} is offset from its parent joint {name!r} (by up to {offset:.3g} "
                "in its placement) in the Pinocchio model; a URDF link frame is its parent "
                "joint's frame, so this model cannot be exported (perturb the joint placement "
                "instead of the link's frame)",
            )
        # Pinocchio: jointPlacements[J] = j_M_parent * origin_J
        origins[name] = j_M_parent.actInv(model.jointPlacements[jid])
    missing = sorted(set(list(model.names)[1:]) - set(movable))
    if missing:
        raise UrdfError(
            source,
            f"Pinocchio joints {', '.join(missing)} have no movable <joint> in the URDF "
            "template; the model was not built from it",
        )
    for link in root.findall("link"):
        name = str(link.get("name"))
        if name in children:
            continue
        frame = _body_frame(model, name, "(root)", source)
        offset = np.max(np.abs(frame.placement.homogeneous - np.eye(4)))
        if frame.parentJoint != 0 or offset > _FRAME_TOL:
            raise UrdfError(
                source,
                f"root link {name!r} is moved from the world origin (by up to "
                f"{offset:.3g}) in the Pinocchio model; a URDF cannot express that",
            )
    return origins, link_M_measured


def _measured_offset(clm: ClosedLoopModel, root: ET.Element) -> pin.SE3 | None:
    """``link_M_measured`` when the measured link is a movable joint's child in ``root`` and the
    model moves the measured frame off that joint's frame (None otherwise)."""
    frame = clm.model.frames[clm.measured_frame_id]
    for element in root.findall("joint"):
        child = element.find("child")
        if child is None or child.get("link") != clm.measured_frame:
            continue
        offset = np.max(np.abs(frame.placement.homogeneous - np.eye(4)))
        if element.get("type") != "fixed" and offset > _FRAME_TOL:
            return frame.placement
    return None


def _check_export(clm: ClosedLoopModel, xml: str, renamed: Mapping[str, str]) -> None:
    """Rebuild the model from the exported text, its held joints held again, and compare every
    placement with ``clm.model``; ``renamed`` maps a link of the model to the exported link that
    carries its frame (a calibrated measured frame)."""
    model = clm.model
    try:
        rebuilt = pin.buildModelFromXML(reapply_held(xml, clm.held_joints, source=clm.source))
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(clm.source, f"the exported URDF does not load in Pinocchio: {exc}") from exc
    worst, what = 0.0, ""
    for jid in range(1, model.njoints):
        other = rebuilt.getJointId(model.names[jid])
        diff = np.max(
            np.abs(
                model.jointPlacements[jid].homogeneous - rebuilt.jointPlacements[other].homogeneous
            )
        )
        if diff > worst:
            worst, what = diff, f"joint {model.names[jid]!r}"
    for frame in model.frames:
        if frame.type != pin.FrameType.BODY:
            continue
        name = renamed.get(frame.name, frame.name)
        other = rebuilt.frames[rebuilt.getFrameId(name, pin.FrameType.BODY)]
        same_joint = model.names[frame.parentJoint] == rebuilt.names[other.parentJoint]
        diff = np.max(np.abs(frame.placement.homogeneous - other.placement.homogeneous))
        if not same_joint or diff > worst:
            worst, what = (math.inf if not same_joint else diff), f"link {frame.name!r}"
    if worst > _EXPORT_TOL:
        raise UrdfError(
            clm.source,
            f"the exported URDF rebuilds {what} with an error of {worst:.3g} "
            f"(tolerance {_EXPORT_TOL:g})",
        )


def _comment_text(text: str) -> str:
    # "--" may not appear inside an XML comment
    return text.replace("--", "- -")


def urdf_string(clm: ClosedLoopModel) -> str:
    """The URDF text of a (nominal or calibrated) model.

    ``clm.urdf_xml`` is the template: every ``<joint>``'s ``<origin xyz rpy>`` is rewritten so the
    URDF describes ``clm.model`` (joint placements and link frames, e.g. after
    :meth:`ErrorModel.apply`), to 17 significant digits; everything else is kept. It is the
    published file: the joints the model held (:attr:`ClosedLoopModel.held_joints`) get back
    their type, their origin (at the held value), ``<mimic>`` and transmissions, continuous
    joints their type and limits, and dropped closures return (:mod:`prru_pin.reduction`).
    A measured frame moved off its link, when that link is a movable joint's child (a URDF link
    frame is its parent joint's frame), becomes a new link ``<link>_calibrated`` on a fixed joint
    ``<link>_calibrated_joint``, declared as the measured frame. The measured frame is declared
    with ``<measured_frame>`` when it differs from the template's.

    Args:
        clm: the model.

    Returns:
        The URDF text, with a comment saying prru_pin wrote it and whether it is calibrated
        (some origin differs from the template's by more than 1e-12 m or rad).

    Raises:
        UrdfError: ``clm.model`` has a link frame that a URDF cannot express (a link other than
            the measured frame offset from its parent joint, a moved root link), or was not built
            from ``clm.urdf_xml``.
    """
    from .._version import __version__

    prolog, root = _parse_template(clm.urdf_xml, clm.source)
    origins, link_M_measured = _joint_origins(clm, root)
    changed = []
    for element in root.findall("joint"):
        name = str(element.get("name"))
        template_M = joint_origin(element, clm.source, template_origin(element))
        origins[name] = published_origin(element, origins[name])
        if not template_M.isApprox(origins[name], 1e-12):
            changed.append(name)
        _set_origin(element, origins[name])
    restore_published(root)

    measured, renamed = clm.measured_frame, {}
    if link_M_measured is not None:
        measured = _calibrated_measured_link(root, clm, link_M_measured)
        renamed = {clm.measured_frame: measured}
    declared = root.find("measured_frame")
    declared_link = "platform" if declared is None else declared.get("link")
    if declared_link != measured:
        if declared is None:
            declared = ET.SubElement(root, "measured_frame")
        declared.set("link", measured)

    if changed or renamed:
        state = (
            f"calibrated model: {len(changed)} of {len(origins)} joint origins differ from the "
            f"template {clm.source}"
        )
        if renamed:
            state += (
                f"; the measured frame, moved off link {clm.measured_frame!r}, is the added link "
                f"{measured!r} (fixed joint {measured + '_joint'!r})"
            )
    else:
        state = f"nominal model: joint origins as in the template {clm.source}"
    header = [
        f" Written by prru_pin {__version__}: {state}. Joint origins are computed from the "
        "Pinocchio model (repr precision); every other element is the template's. ",
    ]
    if prolog:
        header.append(" The template's leading comments follow. ")
    comments = "\n".join(f"<!--{_comment_text(c)}-->" for c in header + prolog)
    text = f'<?xml version="1.0" ?>\n{comments}\n{ET.tostring(root, encoding="unicode")}\n'
    _check_export(clm, text, renamed)
    return text


def _calibrated_measured_link(
    root: ET.Element, clm: ClosedLoopModel, link_M_measured: pin.SE3
) -> str:
    """Add the link ``<measured>_calibrated`` on a fixed joint at ``link_M_measured`` from the
    measured link; returns its name."""
    name = calibrated_link_name(clm.measured_frame)
    taken = {str(el.get("name")) for el in root if el.tag in ("link", "joint")}
    if name in taken or f"{name}_joint" in taken:
        raise UrdfError(
            clm.source,
            f"the calibrated measured frame would be link {name!r} on joint {name + '_joint'!r}, "
            "but the template already has that name; rename it",
        )
    link = ET.Element("link", {"name": name})
    joint = ET.Element("joint", {"name": f"{name}_joint", "type": "fixed"})
    ET.SubElement(joint, "parent", {"link": clm.measured_frame})
    ET.SubElement(joint, "child", {"link": name})
    _set_origin(joint, link_M_measured)
    # beside the measured link's own element, so the file reads in tree order
    index = next(
        (
            k
            for k, el in enumerate(root)
            if el.tag == "link" and el.get("name") == clm.measured_frame
        ),
        len(root) - 1,
    )
    root.insert(index + 1, joint)
    root.insert(index + 1, link)
    return name


def write_urdf(clm: ClosedLoopModel, path: str | Path, *, force: bool = False) -> Path:
    """Write the URDF of a (nominal or calibrated) model; see :func:`urdf_string`.

    Args:
        clm: the model.
        path: the output file; its folder must exist.
        force: overwrite an existing file.

    Returns:
        The path written.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        UrdfError: the model cannot be expressed as a URDF (see :func:`urdf_string`).
        InvalidValueError: a path that cannot be written.
    """
    return _atomic_write(path, urdf_string(clm), force)


__all__ = [
    "DEFAULT_MAX_BYTES",
    "PLAUSIBLE_RANGE",
    "read_measurements",
    "urdf_string",
    "write_json",
    "write_measurements",
    "write_urdf",
]
