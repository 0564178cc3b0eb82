"""A calibrated model as a JSON record (the calibrate report's ``calibrated_model``) and back.

Part of :mod:`prru_pin.formats.export`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidValueError, UrdfError
from ..kinematics import assemble_home
from ..model import ClosedLoopModel

#: ``format`` and ``version`` of :func:`model_record`'s dictionary.
RECORD_FORMAT = "prru_pin.model_record"
RECORD_VERSION = 1


#: A rotation in a record is orthonormal to this [-] (17 digits leave ~1e-16).
_ORTHONORMAL_TOL = 1e-9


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
