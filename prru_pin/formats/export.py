"""A calibrated model in the form another stack reads, each file reloaded and checked.

Kinds (:data:`EXPORT_KINDS`):

- ``"urdf"``: the calibrated URDF (:func:`prru_pin.formats.urdf.urdf_string`: closures and
  transmissions kept), reloaded with :func:`prru_pin.loading.load_model`;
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
- ``"mjcf"``: an MJCF of the closed-loop robot (:mod:`prru_pin.formats.mjcf_export`), reloaded
  through its MJCF reader.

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

import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from .._boundary import signals_raise
from ..exceptions import ExportCheckError, InvalidValueError, PrruError
from ..kinematics import WorkspaceSamples, measured_pose, sample_workspace, solve_forward_kinematics
from ..loading import load_model
from ..model import ClosedLoopModel
from ..outputs import check_outputs, write_outputs
from ._export_record import apply_record, model_record
from ._export_ur import se3_text, ur_chain, ur_kinematics_fk, ur_kinematics_text
from ._export_xacro import OVERLAY_ARG, OVERLAY_MACRO, overlay_text, overlay_yaml
from .reduction import REASON_BASE, REASON_LOCKED
from .urdf import urdf_string

#: The export kinds, in the order the CLI lists them.
EXPORT_KINDS = ("urdf", "xacro-yaml", "ur-kinematics", "mjcf")
#: Largest forward-kinematics difference [m and rad] of the measured frame between a reloaded
#: export and the calibrated model (the issue's figure): 17-digit numbers and a Newton solve from
#: the calibrated configuration leave ~1e-15, a wrong digit in the file far more.
EXPORT_TOL = 1e-12


#: Closure residual [m and rad] the reloaded model's configurations are polished to, the level
#: of :func:`prru_pin.kinematics.sample_workspace`'s samples.
_POLISH_TOL = 1e-14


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


def _pose_difference(a: pin.SE3, b: pin.SE3) -> tuple[float, float]:
    """Position distance [m] and rotation angle [rad] between two poses."""
    position = float(np.linalg.norm(a.translation - b.translation))
    orientation = float(np.linalg.norm(pin.log3(a.rotation.T @ b.rotation)))
    return position, orientation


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


def _xacro_writer(
    clm: ClosedLoopModel,
    nominal: ClosedLoopModel | None,
    xacro_args: dict[str, str],
    kind: str,
    path: str,
) -> tuple[str, Callable, str, tuple]:
    text = overlay_yaml(clm, nominal, xacro_args, kind, path)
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
        f"{se3_text(wrist_3_M_measured)}; base_link is the calibrated model's root frame"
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
