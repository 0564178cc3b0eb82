"""The measurement CSV's header: actuator columns, held joints, the kind's and the orientation's
columns, units and options.

Part of :mod:`prru_pin.formats.measurements` (its module docstring describes the format).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..exceptions import InvalidValueError, MeasurementError, UnknownNameError
from ..measures import (
    MeasurementKind,
    detect_kind,
    kinds_description,
    measurement_kind,
    missing_columns,
)
from ..model import ClosedLoopModel
from ..reflectors import ReflectorsMeasurement
from ._csv_stream import header_index
from .reduction import close_matches, closest_first

ACTUATOR_COLUMN = re.compile(r"q(\d+)")


# Units of the lengths in a file -> factor to metres.
UNITS = {"m": 1.0, "mm": 1e-3}
# Units of the angles in a file (revolute actuators, roll-pitch-yaw and rotation-vector columns)
# -> factor to radians.
ANGLES = {"rad": 1.0, "deg": math.pi / 180.0}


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


def joint_unit(clm: ClosedLoopModel, joint: str) -> str:
    """The unit of an actuated joint: ``"m"`` (prismatic) or ``"rad"``."""
    return "m" if clm.joint_kind(joint) == "prismatic" else "rad"


def loader_held(clm: ClosedLoopModel) -> dict[str, tuple[float, str]]:
    """The joints the model's loader held: name -> (value [m or rad], why)."""
    return {
        str(name): (float(value), str(why)) for name, value, why in getattr(clm, "held_joints", ())
    }


def check_hold(hold: object, clm: ClosedLoopModel) -> tuple[dict[str, float], list[str]]:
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
    loader = loader_held(clm)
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
            f"[{lower!r}, {upper!r}] [{joint_unit(clm, name)}]"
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
    loader = loader_held(clm)
    numbered = []
    for name in index:
        match = ACTUATOR_COLUMN.fullmatch(name)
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


@dataclass(frozen=True)
class Layout:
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
    loader = loader_held(clm)
    joints = clm.actuated_joints
    absent = {joints[j] for j in range(len(joints))} - {joints[j] for j in read}
    absent -= set(loader) | set(hold)
    known = set(clm.model.names) | set(loader) | set(used)
    # the absent joints first: a tie between an absent and a listed joint is the typo
    order = sorted(joints, key=lambda j: j not in absent)
    for column in index:
        if column in known or ACTUATOR_COLUMN.fullmatch(column):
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


def column_layout(
    header: list[str],
    clm: ClosedLoopModel,
    hold: dict[str, float],
    units: str,
    angles: str,
    orientation: str | None,
    source: str,
) -> Layout:
    """The layout of the file's rows, from its header."""
    names = [c.strip() for c in header]
    index = header_index(header, source)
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
    length, angle = UNITS[units], ANGLES[angles]
    scale = [
        length if joint_unit(clm, clm.actuated_joints[j]) == "m" else angle for _, j in actuators
    ]
    if rotation is not None:
        turns = rotation.convention in ("rpy", "rotvec")
        scale += [length] * 3 + [angle if turns else 1.0] * len(rotation.angles)
    else:
        scale += [length if u == "m" else 1.0 for u in kind.column_units]
    used = [c for c, _ in actuators] + kind_columns
    return Layout(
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


def check_options(
    min_poses: object,
    quaternion_tol: object,
    n_parameters: object,
    units: object,
    max_bytes: object,
    orientation: object,
    angles: object,
) -> None:
    """Refuse a bad option of :func:`~prru_pin.formats.measurements.read_measurements`."""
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
    if not isinstance(units, str) or units not in UNITS:
        raise InvalidValueError(
            "units", units, f"one of {', '.join(map(repr, UNITS))} (the unit of the lengths)"
        )
    if not isinstance(angles, str) or angles not in ANGLES:
        raise InvalidValueError(
            "angles",
            angles,
            f"one of {', '.join(map(repr, ANGLES))} (the unit of the revolute joints and of "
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


def read_notes(header: list[str], layout: Layout, clm: ClosedLoopModel) -> list[str]:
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
            f"{name} at {value!r} {joint_unit(clm, name)} ({why})"
            for name, value, why in layout.held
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
        loader = loader_held(clm)
        listed = [f"{n} (a joint the model holds)" if n in loader else n for n in unused]
        if unnamed:
            listed.append(f"{unnamed} unnamed column(s)")
        notes.append(f"columns not used: {', '.join(listed)}")
    return notes
