"""A calibrated model in the form another stack reads, each file reloaded and checked.

Kinds (:data:`EXPORT_KINDS`):

- ``"urdf"``: the calibrated URDF (:func:`prru_pin.io.urdf_string`: closures and transmissions
  kept), reloaded with :func:`prru_pin.loading.load_model`;
- ``"xacro-yaml"``: for a robot loaded from a xacro that reads a calibration overlay (the shipped
  ``prru.urdf.xacro`` does, through ``urdf/calibration.xacro``), a YAML file of per-joint placement
  corrections ``nominal_M_calibrated`` that the same xacro composes onto each joint origin
  (``xacro prru.urdf.xacro calibration:=FILE.yaml``); reloaded by running the ``xacro`` package on
  the robot's xacro with the overlay (:func:`prru_pin.loading.load_model`, its bounded child);
- ``"ur-kinematics"``: UR's kinematics YAML, the ``kinematics_parameters_file`` of
  ``ur_description`` (``kinematics:`` with ``shoulder``, ``upper_arm``, ``forearm``,
  ``wrist_1``, ``wrist_2``, ``wrist_3``, each ``x y z roll pitch yaw``, and ``hash``), for a
  6-revolute serial arm; the frames are re-expressed so that every joint turns about its local
  z, as ``ur_description``'s do. Reloaded by a forward kinematics written from the YAML's
  definition alone: ``base_link_M_wrist_3(q) = Rz(pi) prod_i origin_i Rz(q_i)`` (``Rz(pi)``:
  ``ur_description``'s fixed ``base_link -> base_link_inertia``), then the fixed
  ``wrist_3_M_measured`` that the file's comments and :attr:`ExportCheck.notes` state;
- ``"mjcf"``: an MJCF of the closed-loop robot (:mod:`prru_pin.mjcf_export`), reloaded through
  its MJCF reader.

Every writer compares the forward kinematics of the measured frame of the reloaded file with the
calibrated model over a seeded sample of assembled poses (:func:`prru_pin.kinematics.
sample_workspace`, the same actuators solved on the reloaded model from the calibrated
configuration) and fails, leaving no file, when the largest difference exceeds
:data:`EXPORT_TOL` (1e-12 m and rad). The text is written (:func:`prru_pin.outputs.write_outputs`)
into a private folder beside the target, reloaded from there, and renamed onto the target only
once it passed: the file at the target is byte for byte the one checked. (A run killed during
the check can leave that folder, ``.NAME.<random>.check``, behind; it is never an output.)

:func:`model_record` and :func:`apply_record` carry a calibrated model through a JSON report (the
calibrate report's ``calibrated_model``): every placement the URDF writer and the forward
kinematics read, so that ``prru-pin export REPORT.json`` rebuilds the model without refitting.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import yaml

from .._boundary import signals_raise
from .._version import __version__
from ..exceptions import ExportCheckError, InvalidValueError, PrruError, UrdfError
from .measurements import urdf_string
from ..kinematics import (
    WorkspaceSamples,
    assemble_home,
    measured_pose,
    sample_workspace,
    solve_forward_kinematics,
)
from ..loading import load_model
from ..model import ClosedLoopModel, locate_urdf
from ..outputs import check_outputs, write_outputs
from .reduction import (
    REASON_BASE,
    REASON_LOCKED,
    joint_origin,
    template_origin,
)

#: The export kinds, in the order the CLI lists them.
EXPORT_KINDS = ("urdf", "xacro-yaml", "ur-kinematics", "mjcf")
#: Largest forward-kinematics difference [m and rad] of the measured frame between a reloaded
#: export and the calibrated model (the issue's figure): 17-digit numbers and a Newton solve from
#: the calibrated configuration leave ~1e-15, a wrong digit in the file far more.
EXPORT_TOL = 1e-12
#: ``format`` and ``version`` of :func:`model_record`'s dictionary.
RECORD_FORMAT = "prru_pin.model_record"
RECORD_VERSION = 1
#: A joint's overlay correction is written when it moves the origin by more than this [m or rad
#: per entry of the homogeneous matrix]: Pinocchio's URDF parser and the xacro's numbers differ by
#: rounding (~1e-16) on every joint, which the overlay would otherwise list as corrections.
OVERLAY_ZERO = 1e-15
#: A rotation in a record is orthonormal to this [-] (17 digits leave ~1e-16).
_ORTHONORMAL_TOL = 1e-9
#: Closure residual [m and rad] the reloaded model's configurations are polished to, the level
#: of :func:`prru_pin.kinematics.sample_workspace`'s samples.
_POLISH_TOL = 1e-14
#: The six segments of UR's kinematics YAML, joint 1 to 6.
UR_SEGMENTS = ("shoulder", "upper_arm", "forearm", "wrist_1", "wrist_2", "wrist_3")
#: ``ur_description``'s fixed ``base_link -> base_link_inertia`` (REP-103 base_link, the
#: controller's frames turned by pi about z): the parent frame of the ``shoulder`` entry.
UR_BASE_LINK_M_INERTIA = pin.SE3(pin.utils.rotate("z", math.pi), np.zeros(3))
#: The xacro argument of the calibration overlay (``urdf/calibration.xacro``).
OVERLAY_ARG = "calibration"
#: The macro a xacro writes each joint origin with to read the overlay.
OVERLAY_MACRO = "calibrated_origin"


@dataclass(frozen=True)
class ExportCheck:
    """What an export wrote and how closely the reloaded file reproduces the calibrated model.

    Attributes:
        kind: one of :data:`EXPORT_KINDS`.
        path: the file written.
        poses: the number of assembled poses compared (seeded sample of the workspace).
        max_position: the largest position difference of the measured frame [m].
        max_orientation: the largest rotation angle between the two orientations [rad].
        tolerance: the largest difference allowed [m and rad] (:data:`EXPORT_TOL`).
        measured_frame: the calibrated model's measured frame compared.
        reloaded_by: how the file was read back.
        seed: the seed of the pose sample.
        notes: what a user of the file must know (UR: the fixed transform from the YAML's
            wrist_3 frame to the measured frame; xacro: the command line that expands it).
    """

    kind: str
    path: str
    poses: int
    max_position: float
    max_orientation: float
    tolerance: float
    measured_frame: str
    reloaded_by: str
    seed: int = 0
    notes: tuple[str, ...] = field(default=())

    def to_dict(self) -> dict:
        """JSON-safe summary (the report's ``exports`` entries)."""
        return {
            "kind": self.kind,
            "path": self.path,
            "poses": self.poses,
            "seed": self.seed,
            "max_position_m": self.max_position,
            "max_orientation_rad": self.max_orientation,
            "tolerance": self.tolerance,
            "measured_frame": self.measured_frame,
            "reloaded_by": self.reloaded_by,
            "notes": list(self.notes),
        }

    def summary(self) -> str:
        """One line: the kind, the file and the largest differences."""
        return (
            f"{self.kind} {self.path}: reloaded ({self.reloaded_by}), measured frame "
            f"{self.measured_frame!r} within {self.max_position:.1e} m and "
            f"{self.max_orientation:.1e} rad of the calibrated model over {self.poses} poses "
            f"(tolerance {self.tolerance:g})"
        )


# ----------------------------------------------------------------------------- numbers and SE3


def _yaml_float(value: float) -> str:
    """Shortest text that reads back as exactly ``value``, also for PyYAML (YAML 1.1 reads
    ``1e-05`` as a string: its floats need a dot)."""
    text = repr(float(value) + 0.0)
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        text = f"{mantissa}.0e{exponent}"
    return text


def _placement_dict(placement: pin.SE3) -> dict[str, list]:
    return {
        "translation": [float(v) for v in placement.translation],
        "rotation": [[float(v) for v in row] for row in placement.rotation],
    }


def _placement_of(entry: object, what: str) -> pin.SE3:
    """The SE3 of a record entry ``{"translation": [3], "rotation": [[3] x 3]}``."""
    expected = '{"translation": [x, y, z], "rotation": [[3 numbers] x 3]}'
    if not isinstance(entry, Mapping):
        raise InvalidValueError(what, entry, expected)
    try:
        t = np.asarray(entry["translation"], dtype=np.float64)
        r = np.asarray(entry["rotation"], dtype=np.float64)
    except (TypeError, KeyError, ValueError) as exc:
        raise InvalidValueError(what, entry, expected) from exc
    if t.shape != (3,) or r.shape != (3, 3) or not (np.isfinite(t).all() and np.isfinite(r).all()):
        raise InvalidValueError(what, entry, "a finite translation (3,) [m] and rotation (3, 3)")
    if np.max(np.abs(r.T @ r - np.eye(3))) > _ORTHONORMAL_TOL or np.linalg.det(r) < 0:
        raise InvalidValueError(
            what, r.tolist(), f"a rotation matrix (orthonormal to {_ORTHONORMAL_TOL:g}, det +1)"
        )
    return pin.SE3(r, t)


def _pose_difference(a: pin.SE3, b: pin.SE3) -> tuple[float, float]:
    """Position distance [m] and rotation angle [rad] between two poses."""
    position = float(np.linalg.norm(a.translation - b.translation))
    orientation = float(np.linalg.norm(pin.log3(a.rotation.T @ b.rotation)))
    return position, orientation


# ------------------------------------------------------------------------------- model record


def _template_model(clm: ClosedLoopModel) -> pin.Model:
    """The Pinocchio tree of the model's own URDF text (its nominal placements)."""
    try:
        return pin.buildModelFromXML(clm.urdf_xml)
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(clm.source, f"Pinocchio could not rebuild the template: {exc}") from exc


def model_record(clm: ClosedLoopModel) -> dict:
    """Every placement of a (calibrated) model that its URDF and its forward kinematics read.

    Args:
        clm: the model (typically ``CalibrationResult.model``).

    Returns:
        A JSON-safe dictionary (numbers as Python floats, written by ``json`` to 17 significant
        digits, so they read back exactly): ``format``, ``version``, ``source``,
        ``template_sha256`` (of ``clm.urdf_xml``), ``measured_frame``, ``actuated_joints``,
        ``joints`` (every movable joint's placement in its parent joint, by joint name:
        ``{"translation": (3,) [m], "rotation": (3, 3)}``), ``frames`` (the body frames'
        placements in their joints: the measured frame, every closure's two frames, and each
        other link whose placement differs from the template's), ``closures`` (name, type,
        frame_a, frame_b) and ``q_home`` ((nq,) [m or rad]).
    """
    model = clm.model
    template = _template_model(clm)
    joints = {
        model.names[j]: _placement_dict(model.jointPlacements[j]) for j in range(1, model.njoints)
    }
    always = (
        {clm.measured_frame} | {c.frame_a for c in clm.closures} | {c.frame_b for c in clm.closures}
    )
    frames = {}
    for frame in model.frames:
        if frame.type != pin.FrameType.BODY:
            continue
        moved = True
        if template.existFrame(frame.name, pin.FrameType.BODY):
            nominal = template.frames[template.getFrameId(frame.name, pin.FrameType.BODY)]
            moved = not np.array_equal(nominal.placement.homogeneous, frame.placement.homogeneous)
        if moved or frame.name in always:
            frames[frame.name] = _placement_dict(frame.placement)
    return {
        "format": RECORD_FORMAT,
        "version": RECORD_VERSION,
        "source": clm.source,
        "template_sha256": hashlib.sha256(clm.urdf_xml.encode("utf-8")).hexdigest(),
        "measured_frame": clm.measured_frame,
        "actuated_joints": list(clm.actuated_joints),
        "joints": joints,
        "frames": frames,
        "closures": [
            {"name": c.name, "type": type(c).__name__, "frame_a": c.frame_a, "frame_b": c.frame_b}
            for c in clm.closures
        ],
        "q_home": [float(v) for v in clm.q_home],
    }


def _record_field(record: Mapping, key: str, kind: type) -> Any:
    value = record.get(key) if isinstance(record, Mapping) else None
    if not isinstance(value, kind):
        raise InvalidValueError(
            f"model record {key!r}", value, f"a {kind.__name__} (written by model_record)"
        )
    return value


def apply_record(nominal: ClosedLoopModel, record: Mapping) -> ClosedLoopModel:
    """The nominal model with the placements of a :func:`model_record` set, its home assembled.

    Args:
        nominal: the robot loaded the same way as the model the record was made from (same
            file, measured frame and load options).
        record: :func:`model_record`'s dictionary (e.g. read back from a report's JSON).

    Returns:
        A new model: ``nominal`` with every recorded joint and frame placement, its home closed
        from the recorded ``q_home``.

    Raises:
        InvalidValueError: not a record of this format and version, a placement that is not a
            finite rigid transform, or a ``q_home`` of another size.
        UrdfError: the record's joints, actuated joints, measured frame or frames are not the
            nominal model's (each difference named).
        ConvergenceError: the loops do not close on the recorded geometry.
    """
    fmt = record.get("format") if isinstance(record, Mapping) else None
    if fmt != RECORD_FORMAT or record.get("version") != RECORD_VERSION:
        raise InvalidValueError(
            "model record format",
            f"{fmt!r} version {record.get('version') if isinstance(record, Mapping) else None!r}",
            f"{RECORD_FORMAT!r} version {RECORD_VERSION} (written by prru_pin.model_record)",
        )
    model = pin.Model(nominal.model)
    joints = _record_field(record, "joints", Mapping)
    names = list(model.names)[1:]
    missing = [n for n in names if n not in joints]
    extra = [str(n) for n in joints if n not in names]
    if missing or extra:
        raise UrdfError(
            nominal.source,
            f"the record's joints are not this model's: missing {missing or 'none'}, not in the "
            f"model {extra or 'none'} (record of {record.get('source')!r}; load the robot it "
            "was calibrated from, with the same options)",
        )
    actuated = record.get("actuated_joints")
    if list(actuated or ()) != list(nominal.actuated_joints):
        raise UrdfError(
            nominal.source,
            f"the record's actuated joints {actuated} are not this model's "
            f"{list(nominal.actuated_joints)}",
        )
    if record.get("measured_frame") != nominal.measured_frame:
        raise UrdfError(
            nominal.source,
            f"the record's measured frame {record.get('measured_frame')!r} is not this model's "
            f"{nominal.measured_frame!r} (load it with measured_frame="
            f"{record.get('measured_frame')!r})",
        )
    for name in names:
        model.jointPlacements[model.getJointId(name)] = _placement_of(
            joints[name], f"record joint {name!r}"
        )
    frames = _record_field(record, "frames", Mapping)
    for name, entry in frames.items():
        if not model.existFrame(str(name), pin.FrameType.BODY):
            links = sorted(f.name for f in model.frames if f.type == pin.FrameType.BODY)
            raise UrdfError(
                nominal.source,
                f"the record's frame {name!r} is not a link of this model; links: "
                f"{', '.join(links)}",
            )
        fid = model.getFrameId(str(name), pin.FrameType.BODY)
        frame = model.frames[fid]
        frame.placement = _placement_of(entry, f"record frame {name!r}")
        model.frames[fid] = frame
    q_home = np.asarray(_record_field(record, "q_home", list), dtype=float)
    if q_home.shape != (nominal.nq,) or not np.isfinite(q_home).all():
        raise InvalidValueError("record q_home", q_home.tolist(), f"{nominal.nq} finite values")
    return assemble_home(replace(nominal, model=model), q_home)


# ------------------------------------------------------------------------ comparison with FK


def _reload_options(clm: ClosedLoopModel) -> dict:
    """load_model options that hold the joints the model held (locked ones at their values)."""
    held = clm.held_joints
    return {
        "locked": [n for n, _, reason in held if reason == REASON_LOCKED],
        "hold": {n: v for n, v, reason in held if reason != REASON_BASE},
    }


def _fk_difference(
    clm: ClosedLoopModel, reloaded: ClosedLoopModel, samples: WorkspaceSamples, kind: str, path: str
) -> tuple[float, float]:
    """Largest (position [m], orientation [rad]) difference of the measured frame between the
    calibrated model's samples and the reloaded model's FK at the same actuators."""
    names = list(clm.model.names)[1:]
    other = list(reloaded.model.names)[1:]
    if sorted(names) != sorted(other) or reloaded.actuated_joints != clm.actuated_joints:
        raise ExportCheckError(
            kind,
            path,
            f"the reloaded file has joints {other} (actuated {list(reloaded.actuated_joints)}), "
            f"the calibrated model {names} (actuated {list(clm.actuated_joints)})",
        )
    src = [int(clm.model.idx_qs[clm.model.getJointId(n)]) for n in names]
    dst = [int(reloaded.model.idx_qs[reloaded.model.getJointId(n)]) for n in names]
    position = orientation = 0.0
    for a, q in zip(samples.actuators, samples.q, strict=True):
        guess = np.array(reloaded.q_home, dtype=float)
        guess[dst] = q[src]
        try:
            fk = solve_forward_kinematics(reloaded, a, guess, tol=_POLISH_TOL)
        except PrruError as exc:
            raise ExportCheckError(
                kind,
                path,
                f"the reloaded file's forward kinematics fails at actuators {a.tolist()}: {exc}",
            ) from exc
        expected = measured_pose(clm, q)
        p, o = _pose_difference(expected, fk.oMplatform)
        position, orientation = max(position, p), max(orientation, o)
    return position, orientation


def _worst_placement(clm: ClosedLoopModel, reloaded: ClosedLoopModel) -> str:
    """Where the reloaded tree differs most from the calibrated one (for a failure message)."""
    worst, where = 0.0, "no joint placement"
    for j in range(1, clm.model.njoints):
        name = clm.model.names[j]
        if not reloaded.model.existJointName(name):
            continue
        other = reloaded.model.jointPlacements[reloaded.model.getJointId(name)]
        diff = float(np.max(np.abs(clm.model.jointPlacements[j].homogeneous - other.homogeneous)))
        if diff > worst:
            worst, where = diff, f"joint {name!r} placement by {diff:.3g}"
    for frame in clm.model.frames:
        if frame.type != pin.FrameType.BODY:
            continue
        if not reloaded.model.existFrame(frame.name, pin.FrameType.BODY):
            continue  # the measured link a calibrated URDF renames
        other = reloaded.model.frames[reloaded.model.getFrameId(frame.name, pin.FrameType.BODY)]
        diff = float(np.max(np.abs(frame.placement.homogeneous - other.placement.homogeneous)))
        if diff > worst:
            worst, where = diff, f"link {frame.name!r} frame by {diff:.3g}"
    return where


# ----------------------------------------------------------------------------------- writers


def _urdf_writer(clm: ClosedLoopModel, kind: str, path: str) -> tuple[str, Callable, str, tuple]:
    text = urdf_string(clm)

    def reload(staged: Path, samples: WorkspaceSamples) -> tuple[float, float]:
        reloaded = load_model(staged, **_reload_options(clm))
        return _checked(clm, reloaded, samples, kind, path)

    return text, reload, "prru_pin.load_model (Pinocchio's URDF parser)", ()


def _checked(
    clm: ClosedLoopModel,
    reloaded: ClosedLoopModel,
    samples: WorkspaceSamples,
    kind: str,
    path: str,
    hint: str = "",
) -> tuple[float, float]:
    position, orientation = _fk_difference(clm, reloaded, samples, kind, path)
    if max(position, orientation) > EXPORT_TOL:
        raise ExportCheckError(
            kind,
            path,
            f"the reloaded file's measured frame {clm.measured_frame!r} differs from the "
            f"calibrated model's by up to {position:.3g} m and {orientation:.3g} rad over "
            f"{len(samples.q)} poses (tolerance {EXPORT_TOL:g}); the largest placement "
            f"difference: {_worst_placement(clm, reloaded)}{hint}; nothing was written",
        )
    return position, orientation


def _overlay_refusal(clm: ClosedLoopModel) -> str:
    return (
        f"{clm.source} is not a xacro that reads a calibration overlay; the shipped "
        f"{locate_urdf('prru.urdf.xacro')} does; to give your own xacro one, add "
        f'<xacro:include filename="{locate_urdf("calibration.xacro")}"/> and write each joint\'s '
        f'<origin xyz=".." rpy=".."/> as <xacro:{OVERLAY_MACRO} joint="NAME" xyz=".." rpy=".."/>, '
        "then export a model loaded from that xacro (apply_record carries a calibration over "
        "to it), or export --as urdf"
    )


def _written_origins(clm: ClosedLoopModel) -> dict[str, pin.SE3]:
    """``parent_M_child`` of every joint of the model's URDF (:func:`urdf_string`: the published
    joints, their origins from the Pinocchio model, checked there)."""
    root = ET.fromstring(urdf_string(clm))
    return {str(j.get("name")): joint_origin(j, clm.source) for j in root.findall("joint")}


def _joint_corrections(
    clm: ClosedLoopModel, nominal: ClosedLoopModel | None, kind: str, path: str
) -> dict[str, pin.SE3]:
    """``nominal_M_calibrated`` of every URDF joint origin that the calibration moved."""
    template = ET.fromstring(clm.urdf_xml).findall("joint")
    origins = _written_origins(clm)
    added = sorted(set(origins) - {str(j.get("name")) for j in template})
    if added:
        raise ExportCheckError(
            kind,
            path,
            f"the calibration moved the measured frame off link {clm.measured_frame!r}, which is "
            f"a movable joint's child (the URDF adds joint {added[0]!r} for it); a joint-origin "
            "overlay cannot express that: export --as urdf",
        )
    if nominal is None:  # the template's origins: what the xacro writes without the overlay
        reference = {
            str(j.get("name")): joint_origin(j, clm.source, template_origin(j)) for j in template
        }
    else:
        reference = _written_origins(nominal)
    if sorted(reference) != sorted(origins):
        raise ExportCheckError(
            kind,
            path,
            f"the nominal model {getattr(nominal, 'source', clm.source)} has joints "
            f"{sorted(reference)}, the calibrated one {sorted(origins)}: give the nominal robot "
            "it was calibrated from",
        )
    corrections = {}
    for name, calibrated in origins.items():
        correction = reference[name].actInv(calibrated)
        if np.max(np.abs(correction.homogeneous - np.eye(4))) > OVERLAY_ZERO:
            corrections[name] = correction
    return corrections


def overlay_text(
    clm: ClosedLoopModel,
    *,
    nominal: ClosedLoopModel | None = None,
    xacro_args: Mapping[str, str] | None = None,
) -> str:
    """The calibration overlay YAML of a model loaded from an overlay-reading xacro.

    Args:
        clm: the calibrated model.
        nominal: the nominal model the corrections are relative to; None: the origins of the
            model's own template text (what the xacro writes without the overlay).
        xacro_args: the xacro arguments the model was loaded with (recorded in the comments).

    Returns:
        YAML text: ``joint_corrections: {joint: {xyz: [3] [m], rpy: [3] [rad]}}``, the
        ``nominal_M_calibrated`` of each joint origin moved by more than :data:`OVERLAY_ZERO`.

    Raises:
        ExportCheckError: the model was not loaded from such a xacro (the line says which
            xacros read the overlay and what to add to one's own), or its measured frame was
            moved off a movable joint's child link.
    """
    return _overlay_text(clm, nominal, dict(xacro_args or {}), "xacro-yaml", "<text>")


def _overlay_source(clm: ClosedLoopModel, kind: str, path: str) -> Path:
    source = Path(clm.source)
    try:
        readable = source.name.endswith(".xacro") and OVERLAY_MACRO in source.read_text("utf-8")
    except (OSError, UnicodeDecodeError):
        readable = False
    if not readable:
        raise ExportCheckError(kind, path, _overlay_refusal(clm))
    return source


def _overlay_text(
    clm: ClosedLoopModel,
    nominal: ClosedLoopModel | None,
    xacro_args: dict[str, str],
    kind: str,
    path: str,
) -> str:
    source = _overlay_source(clm, kind, path)
    corrections = _joint_corrections(clm, nominal, kind, path)
    args = " ".join(f"{k}:={v}" for k, v in sorted(xacro_args.items()) if k != OVERLAY_ARG)
    lines = [
        f"# Calibration overlay of {source}, written by prru_pin {__version__}.",
        f"# Expand it with: xacro {source} {args + ' ' if args else ''}{OVERLAY_ARG}:=THIS_FILE",
        "# joint_corrections: per joint, nominal_M_calibrated of its <origin> (xyz [m], rpy [rad],",
        "# URDF roll-pitch-yaw), composed onto the nominal origin by calibration.xacro's",
        f"# {OVERLAY_MACRO} macro: origin_calibrated = origin_nominal * correction. Joints not",
        f"# listed keep their nominal origin ({len(corrections)} corrected).",
        "prru_pin_overlay: 1",
        f"measured_frame: {clm.measured_frame}",
        "joint_corrections:" + ("" if corrections else " {}"),
    ]
    for name, correction in corrections.items():
        xyz = ", ".join(_yaml_float(v) for v in correction.translation)
        rpy = ", ".join(_yaml_float(v) for v in pin.rpy.matrixToRpy(correction.rotation))
        lines += [f"  {name}:", f"    xyz: [{xyz}]", f"    rpy: [{rpy}]"]
    return "\n".join(lines) + "\n"


def _xacro_writer(
    clm: ClosedLoopModel,
    nominal: ClosedLoopModel | None,
    xacro_args: dict[str, str],
    kind: str,
    path: str,
) -> tuple[str, Callable, str, tuple]:
    text = _overlay_text(clm, nominal, xacro_args, kind, path)
    source = Path(clm.source)

    def reload(staged: Path, samples: WorkspaceSamples) -> tuple[float, float]:
        args = {**xacro_args, OVERLAY_ARG: str(staged)}
        reloaded = load_model(
            source, xacro_args=args, measured_frame=clm.measured_frame, **_reload_options(clm)
        )
        hint = (
            f" (was the robot loaded with other xacro arguments than {xacro_args}? pass them as "
            "xacro_args; does every joint's origin go through the "
            f"{OVERLAY_MACRO} macro?)"
        )
        return _checked(clm, reloaded, samples, kind, path, hint)

    args = " ".join(f"{k}:={v}" for k, v in sorted(xacro_args.items()))
    note = f"expand with: xacro {source} {args + ' ' if args else ''}{OVERLAY_ARG}:={path}"
    return text, reload, "the xacro package on the robot's xacro with the overlay", (note,)


# --------------------------------------------------------------------------- UR kinematics


def _z_onto(axis: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking z onto the unit ``axis``."""
    a = axis / np.linalg.norm(axis)
    v = np.cross([0.0, 0.0, 1.0], a)
    s = float(np.linalg.norm(v))
    if s < 1e-15:
        return np.eye(3) if a[2] > 0 else pin.utils.rotate("x", math.pi)
    return pin.exp3(v / s * math.atan2(s, float(a[2])))


def ur_chain(clm: ClosedLoopModel) -> tuple[list[pin.SE3], pin.SE3]:
    """The six joint origins of a UR-like arm with every joint turning about its local z.

    Joint i's frame is turned by ``R_i`` (``R_i z = axis_i``; joint 1 also by pi about its axis,
    so that ``ur_description``'s ``base_link_inertia`` flip is undone, and joint 6 about its axis
    so that its frame is nearest the measured frame): ``origin_1 = Rz(pi)^-1 M_1 R_1``,
    ``origin_i = R_{i-1}^-1 M_i R_i``, with ``M_i`` the model's joint placements, so that
    ``Rz(pi) prod_i origin_i Rz(q_i) wrist_3_M_measured`` is the model's measured frame at ``q``.

    Args:
        clm: a 6-revolute serial arm (no closures), its measured frame on the sixth joint.

    Returns:
        ``(origins, wrist_3_M_measured)``: the six ``parent_M_joint`` (in ``base_link_inertia``
        for the shoulder), and the fixed placement of the measured frame in the wrist_3 frame.

    Raises:
        InvalidValueError: the model is not such an arm (the reason named).
    """
    model = clm.model
    why = None
    if clm.closures:
        why = f"it has {len(clm.closures)} loop closures (a UR arm is a serial chain)"
    elif model.njoints - 1 != len(UR_SEGMENTS):
        why = f"it has {model.njoints - 1} movable joints, a UR arm 6"
    else:
        for j in range(1, model.njoints):
            if clm.joint_kind(model.names[j]) != "revolute":
                why = f"joint {model.names[j]!r} is {clm.joint_kind(model.names[j])}, not revolute"
            elif model.parents[j] != j - 1:
                why = (
                    f"joint {model.names[j]!r} hangs from {model.names[model.parents[j]]!r}, not "
                    f"from the joint before it (not one serial chain)"
                )
            if why:
                break
        frame = model.frames[clm.measured_frame_id]
        if why is None and frame.parentJoint != len(UR_SEGMENTS):
            why = (
                f"its measured frame {clm.measured_frame!r} moves with joint "
                f"{model.names[frame.parentJoint]!r}, not with the sixth joint"
            )
    if why:
        raise InvalidValueError(
            "model for ur-kinematics", clm.source, f"a 6-revolute serial UR-like arm: {why}"
        )
    names = list(model.names)[1:]
    turns = [_z_onto(clm.joint_axis(n)) for n in names]
    turns[0] = turns[0] @ pin.utils.rotate("z", math.pi)
    j6_M_measured = model.frames[clm.measured_frame_id].placement
    b = turns[-1].T @ j6_M_measured.rotation
    turns[-1] = turns[-1] @ pin.utils.rotate("z", math.atan2(b[1, 0], b[0, 0]))
    origins = []
    parent = UR_BASE_LINK_M_INERTIA.rotation
    for j, turn in enumerate(turns, start=1):
        placement = model.jointPlacements[j]
        origins.append(
            pin.SE3(parent.T @ placement.rotation @ turn, parent.T @ placement.translation)
        )
        parent = turn
    wrist_3_M_measured = pin.SE3(
        parent.T @ j6_M_measured.rotation, parent.T @ j6_M_measured.translation
    )
    return origins, wrist_3_M_measured


def _se3_text(placement: pin.SE3) -> str:
    xyz = " ".join(_yaml_float(v) for v in placement.translation)
    rpy = " ".join(_yaml_float(v) for v in pin.rpy.matrixToRpy(placement.rotation))
    return f'xyz="{xyz}" rpy="{rpy}"'


def ur_kinematics_text(clm: ClosedLoopModel) -> tuple[str, pin.SE3]:
    """UR's kinematics YAML of a UR-like arm (see :func:`ur_chain`) and ``wrist_3_M_measured``.

    Raises:
        InvalidValueError: not a 6-revolute serial arm with its measured frame on joint 6.
    """
    origins, wrist_3_M_measured = ur_chain(clm)
    entries = []
    for segment, origin in zip(UR_SEGMENTS, origins, strict=True):
        rpy = pin.rpy.matrixToRpy(origin.rotation)
        values = [*origin.translation, *rpy]
        entries.append(
            (segment, dict(zip(("x", "y", "z", "roll", "pitch", "yaw"), values, strict=True)))
        )
    body = "".join(
        f"  {segment}:\n" + "".join(f"    {k}: {_yaml_float(v)}\n" for k, v in values.items())
        for segment, values in entries
    )
    digest = hashlib.sha256(body.encode("utf-8")).digest()
    names = ", ".join(list(clm.model.names)[1:])
    header = [
        "# UR kinematics parameters (ur_description's kinematics_parameters_file), written by",
        f"# prru_pin {__version__} from the calibrated model of {clm.source}.",
        f"# Joints 1-6: {names}; each turns about its local z, the joint angles as in that model.",
        "# Each entry is a joint's origin in its parent link: x y z [m], roll pitch yaw [rad].",
        "# Chain: base_link -> base_link_inertia (fixed, yaw pi) -> shoulder ... wrist_3;",
        "# base_link is the calibrated model's root frame.",
        f"# The measured frame {clm.measured_frame!r} in wrist_3_link (fixed; ur_description's",
        f"# tool0 is wrist_3_link itself): {_se3_text(wrist_3_M_measured)}",
        "# hash: prru_pin's digest of these values, not the controller's calibration checksum",
        "# (ur_robot_driver compares the two and warns when they differ).",
    ]
    text = (
        "\n".join(header)
        + "\nkinematics:\n"
        + body
        + f"  hash: calib_{int.from_bytes(digest[:8], 'big')}\n"
    )
    return text, wrist_3_M_measured


def ur_kinematics_fk(text: str, q: np.ndarray, wrist_3_M_measured: pin.SE3) -> pin.SE3:
    """The measured frame in base_link at joint angles ``q`` (6,) [rad], from a UR kinematics
    YAML's definition: ``Rz(pi) prod_i origin(x, y, z, roll, pitch, yaw)_i Rz(q_i)`` then
    ``wrist_3_M_measured``.

    Raises:
        InvalidValueError: the text is not such a YAML (the missing key named).
    """
    try:
        kin = yaml.safe_load(text)["kinematics"]
        values = [
            [float(kin[s][k]) for k in ("x", "y", "z", "roll", "pitch", "yaw")] for s in UR_SEGMENTS
        ]
    except (yaml.YAMLError, TypeError, KeyError, ValueError) as exc:
        raise InvalidValueError(
            "UR kinematics YAML",
            type(exc).__name__ + f": {exc}",
            f"kinematics: with {', '.join(UR_SEGMENTS)}, each x y z roll pitch yaw (numbers)",
        ) from exc
    pose = UR_BASE_LINK_M_INERTIA
    for v, angle in zip(values, np.asarray(q, dtype=float), strict=True):
        origin = pin.SE3(pin.rpy.rpyToMatrix(*v[3:]), np.array(v[:3]))
        pose = pose * origin * pin.SE3(pin.utils.rotate("z", float(angle)), np.zeros(3))
    return pose * wrist_3_M_measured


def _ur_writer(clm: ClosedLoopModel, kind: str, path: str) -> tuple[str, Callable, str, tuple]:
    try:
        text, wrist_3_M_measured = ur_kinematics_text(clm)
    except InvalidValueError as exc:
        raise ExportCheckError(kind, path, str(exc)) from exc

    def reload(staged: Path, samples: WorkspaceSamples) -> tuple[float, float]:
        written = staged.read_text(encoding="utf-8")
        idx = [int(clm.model.idx_qs[j]) for j in range(1, clm.model.njoints)]
        position = orientation = 0.0
        for q in samples.q:
            try:
                pose = ur_kinematics_fk(written, q[idx], wrist_3_M_measured)
            except InvalidValueError as exc:
                raise ExportCheckError(
                    kind, path, f"the written YAML does not read back: {exc}"
                ) from exc
            p, o = _pose_difference(measured_pose(clm, q), pose)
            position, orientation = max(position, p), max(orientation, o)
        if max(position, orientation) > EXPORT_TOL:
            raise ExportCheckError(
                kind,
                path,
                f"the YAML's forward kinematics differs from the calibrated model's by up to "
                f"{position:.3g} m and {orientation:.3g} rad over {len(samples.q)} poses "
                f"(tolerance {EXPORT_TOL:g}); nothing was written",
            )
        return position, orientation

    note = (
        f"wrist_3_link -> measured frame {clm.measured_frame!r} (fixed, not in the file): "
        f"{_se3_text(wrist_3_M_measured)}; base_link is the calibrated model's root frame"
    )
    return text, reload, "a forward kinematics from the YAML's definition", (note,)


def _mjcf_writer(clm: ClosedLoopModel, kind: str, path: str) -> tuple[str, Callable, str, tuple]:
    from .mjcf_export import mjcf_fk_difference, mjcf_string

    text = mjcf_string(clm)

    def reload(staged: Path, samples: WorkspaceSamples) -> tuple[float, float]:
        written = staged.read_text(encoding="utf-8")
        try:
            position, orientation = mjcf_fk_difference(clm, written, samples.actuators)
        except PrruError as exc:
            raise ExportCheckError(kind, path, f"the written MJCF does not reload: {exc}") from exc
        if max(position, orientation) > EXPORT_TOL:
            raise ExportCheckError(
                kind,
                path,
                f"the reloaded MJCF's measured frame differs from the calibrated model's by up to "
                f"{position:.3g} m and {orientation:.3g} rad over {len(samples.q)} poses "
                f"(tolerance {EXPORT_TOL:g}); nothing was written",
            )
        return position, orientation

    return text, reload, "prru_pin's MJCF reader (Pinocchio's MJCF parser)", ()


# ---------------------------------------------------------------------------------- export


def export_model(
    calibrated: ClosedLoopModel,
    kind: str,
    path: str | os.PathLike[str],
    *,
    nominal: ClosedLoopModel | None = None,
    force: bool = False,
    poses: int = 20,
    seed: int = 0,
    xacro_args: Mapping[str, str] | None = None,
) -> ExportCheck:
    """Write a calibrated model as ``kind``, reload the file and check its forward kinematics.

    Args:
        calibrated: the calibrated model (``CalibrationResult.model``, or :func:`apply_record`).
        kind: one of :data:`EXPORT_KINDS`.
        path: the output file; its folder must exist.
        nominal: the nominal model the xacro overlay's corrections are relative to (None: the
            calibrated model's template origins, the same numbers); other kinds ignore it.
        force: replace an existing file.
        poses: the number of assembled poses compared (>= 1).
        seed: the seed of the pose sample (:func:`prru_pin.kinematics.sample_workspace`).
        xacro_args: the xacro arguments the robot was loaded with (``"xacro-yaml"``: the reload
            expands the xacro with them and the overlay).

    Returns:
        What was written and the largest differences found.

    Raises:
        InvalidValueError: an unknown kind (the valid ones listed), ``poses`` < 1, or a bad path.
        OutputExistsError: the file exists and ``force`` is false (checked before any work).
        OutputPathError: a path that cannot be written, or the model's own source file.
        ExportCheckError: the model has no such form (the reason named), or the reloaded file
            differs by more than :data:`EXPORT_TOL`; no file is left behind.
    """
    if kind not in EXPORT_KINDS:
        raise InvalidValueError("export kind", kind, f"one of {', '.join(EXPORT_KINDS)}")
    if isinstance(poses, bool) or not isinstance(poses, int) or poses < 1:
        raise InvalidValueError("poses", poses, "an integer >= 1")
    given = os.fspath(path)
    source = calibrated.source if Path(calibrated.source).is_file() else None
    [target] = check_outputs([given], force=force, inputs=[source])
    if kind == "urdf":
        text, reload, reloaded_by, notes = _urdf_writer(calibrated, kind, given)
    elif kind == "xacro-yaml":
        args = dict(xacro_args or {})
        text, reload, reloaded_by, notes = _xacro_writer(calibrated, nominal, args, kind, given)
    elif kind == "ur-kinematics":
        text, reload, reloaded_by, notes = _ur_writer(calibrated, kind, given)
    else:
        text, reload, reloaded_by, notes = _mjcf_writer(calibrated, kind, given)
    samples = sample_workspace(calibrated, poses, seed=seed)
    with signals_raise():  # a SIGTERM unwinds through the finally: no staging folder is left
        staging = Path(
            tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".check", dir=target.parent)
        )
        try:
            staged = staging / target.name
            write_outputs({staged: text}, force=False)
            position, orientation = reload(staged, samples)
            check_outputs([given], force=force, inputs=[source])  # again: the target may change
            os.replace(staged, target)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return ExportCheck(
        kind=kind,
        path=given,
        poses=poses,
        max_position=position,
        max_orientation=orientation,
        tolerance=EXPORT_TOL,
        measured_frame=calibrated.measured_frame,
        reloaded_by=reloaded_by,
        seed=seed,
        notes=notes,
    )


__all__ = [
    "EXPORT_KINDS",
    "EXPORT_TOL",
    "ExportCheck",
    "apply_record",
    "export_model",
    "model_record",
    "overlay_text",
    "ur_chain",
    "ur_kinematics_fk",
    "ur_kinematics_text",
]
