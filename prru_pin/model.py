"""The closed-loop model: a Pinocchio tree plus its closed-loop declarations, read from URDF text.

Declarations read from the file (never from Python):

- actuated joints: the joints named in standard ``<transmission>`` elements;
- passive joints: every other movable joint;
- loop closures: ``<loop_closure name=".." type="6d" frame_a="LINK" frame_b="LINK"/>`` extension
  elements (ignored by standard parsers); frame_a and frame_b coincide when assembled. The types
  are those registered in :mod:`prru_pin.closures`;
- the measured frame: the link named by ``<measured_frame link=".."/>``, else the link ``platform``.

The Pinocchio model holds the kinematic tree (one joint per movable URDF joint; fixed joints are
merged into frames). Its configuration ``q`` has one coordinate per joint, in Pinocchio's order.

A published description (continuous, floating, planar and mimic joints, grippers, a second arm)
is first reduced to what moves the measured frame by :mod:`prru_pin.formats.reduction` (one layer
down, text to text); the model lists what that held (``held_joints``, ``notes``).

This module only describes: it parses and validates, and it never solves. Assembling the home
configuration needs the kinematics, so :func:`prru_pin.loading.load_model` (one layer up) builds
the model here and then closes its loops.
"""

from __future__ import annotations

import functools
import importlib.resources
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

# the document's checks and the declarations' readers are private siblings; this module joins them
from ._model_declarations import (
    CALIBRATED_SUFFIX,
    build_tree,
    calibrated_link_name,
    ik_task_components,
    is_calibrated_link,
    joint_model_axis,
    joint_model_kind,
    loop_closures,
    measured_frame_element,
    transmission_joints,
)
from ._model_xml import MAX_ORIGIN, check_actuator_limits, parse_root
from .closures import LoopClosure
from .exceptions import ActuatorLimitError, InvalidValueError, UnknownNameError, UrdfError
from .formats.reduction import close_matches, reduction_record

#: Kinds of :attr:`ClosedLoopModel.cautions` (the first words of each line).
CAUTION_INCONSISTENT = "inconsistent loops"
CAUTION_SINGULAR = "singular closures"


def locate_urdf(name: str = "prru.urdf") -> Path:
    """Path of a robot description shipped with the package.

    Args:
        name: file name inside the package's ``urdf`` data folder (``prru.urdf``,
            ``prru.urdf.xacro``, ``prru_params.yaml``).

    Returns:
        The absolute path of the file, wherever the package is installed.

    Raises:
        UnknownNameError: no such file is shipped.
    """
    folder = importlib.resources.files("prru_pin.urdf")
    shipped = sorted(p.name for p in folder.iterdir() if not p.name.startswith("_"))
    if name not in shipped:
        raise UnknownNameError("shipped robot description", name, shipped)
    return Path(str(folder / name))


def locate_example_robot(relative: str) -> Path:
    """Path of a robot description installed by ``example-robot-data`` (it has no Python module).

    Args:
        relative: path under its ``robots`` folder, e.g.
            ``"ur_description/urdf/ur5_joint_limited_robot.urdf"``.

    Raises:
        UrdfError: example-robot-data is not installed or has no such file.
    """
    for key in ("purelib", "platlib"):
        robots = Path(sysconfig.get_paths()[key]) / "cmeel.prefix/share/example-robot-data/robots"
        if (robots / relative).is_file():
            return robots / relative
    raise UrdfError(
        relative, "not found under site-packages/cmeel.prefix/share/example-robot-data/robots"
    )


def _read_only(values: ArrayLike, dtype: type = float) -> np.ndarray:
    arr: np.ndarray = np.array(values, dtype=dtype)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class ClosedLoopModel:
    """A Pinocchio kinematic tree plus its closed-loop description (immutable).

    ``eq=False``: models compare (and hash) by identity, so solver workspaces can be keyed on them.
    A perturbed or calibrated robot is a new model (``dataclasses.replace``).

    Attributes:
        model: the Pinocchio model (never mutated by prru_pin).
        source: where it was read from (path, or ``"<string>"``).
        urdf_xml: the URDF text it was built from (xacro already expanded).
        actuated_joints: names of the actuated joints, in the order of actuator vectors.
        passive_joints: names of the passive joints, in Pinocchio's order.
        closures: the loop closures.
        measured_frame: the name of the measured frame (a link).
        q_home: (nq,) [m or rad] the home configuration (assembled: see
            :func:`prru_pin.loading.load_model`), read-only.
        task: the pose components an inverse-kinematics target prescribes by default, as declared
            by ``<ik_task components="z rx ry"/>`` (empty: none declared).
        held_joints: ``(joint, value [m or rad], reason)`` of each joint of the published file
            that the model holds fixed (locked, a mobile base, or one that does not move the
            measured frame: :mod:`prru_pin.formats.reduction`), in file order.
        notes: one line per change from the published file (joints held, continuous joints made
            revolute, transmissions ignored, closures dropped, limits defaulted).
        cautions: one line per defect found when the model was loaded (loops inconsistent at
            rounding level: :data:`CAUTION_INCONSISTENT`; a singular closure system:
            :data:`CAUTION_SINGULAR`), each starting with its kind; solver errors name them as
            the likely cause (:meth:`caution_hint`).
    """

    model: pin.Model
    source: str
    urdf_xml: str = field(repr=False)
    actuated_joints: tuple[str, ...]
    passive_joints: tuple[str, ...]
    closures: tuple[LoopClosure, ...]
    measured_frame: str
    q_home: np.ndarray = field(repr=False)
    task: tuple[str, ...] = ()
    held_joints: tuple[tuple[str, float, str], ...] = ()
    notes: tuple[str, ...] = ()
    cautions: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        # frozen: object.__setattr__ is the documented way to normalise a field
        object.__setattr__(self, "q_home", _read_only(self.q_home))

    # Derived, read-only, computed on first use: a perturbed copy (dataclasses.replace, every
    # step of a calibration) costs only what it uses.
    @functools.cached_property
    def actuated_idx(self) -> np.ndarray:
        """(n_act,) indices of the actuated joints in ``q``."""
        idx_qs = list(self.model.idx_qs)  # one conversion of Pinocchio's vector, not one per joint
        return _read_only([idx_qs[self._joint_id(n)] for n in self.actuated_joints], int)

    @functools.cached_property
    def passive_idx(self) -> np.ndarray:
        """(n_pas,) indices of the passive joints in ``q``."""
        idx_qs = list(self.model.idx_qs)
        return _read_only([idx_qs[self._joint_id(n)] for n in self.passive_joints], int)

    @functools.cached_property
    def measured_frame_id(self) -> int:
        """Pinocchio frame index of the measured frame."""
        return int(self.model.getFrameId(self.measured_frame, pin.FrameType.BODY))

    @functools.cached_property
    def actuator_limits(self) -> np.ndarray:
        """(n_act, 2) [m or rad] lower and upper limit of each actuated joint."""
        idx = self.actuated_idx
        lower, upper = self.model.lowerPositionLimit[idx], self.model.upperPositionLimit[idx]
        return _read_only(np.column_stack([lower, upper]))

    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
        return int(self.model.nq)

    @property
    def n_constraints(self) -> int:
        """Number of scalar closure equations (the sum of the closures' dimensions)."""
        return sum(c.dim for c in self.closures)

    @functools.cached_property
    def constraint_rows(self) -> tuple[slice, ...]:
        """The rows of each closure in the stacked closure residual."""
        rows, start = [], 0
        for c in self.closures:
            rows.append(slice(start, start + c.dim))
            start += c.dim
        return tuple(rows)

    def joint_kind(self, joint: str) -> str:
        """``"revolute"`` or ``"prismatic"``."""
        return joint_model_kind(self.model.joints[self._joint_id(joint)])

    def joint_axis(self, joint: str) -> np.ndarray:
        """(3,) unit axis of a joint in its own (local) frame."""
        return joint_model_axis(self.model.joints[self._joint_id(joint)])

    def check_actuators(self, actuators: ArrayLike) -> np.ndarray:
        """Validate actuator positions against shape and limits.

        Args:
            actuators: (n_act,) [m or rad].

        Returns:
            The actuators as a float array.

        Raises:
            InvalidValueError: wrong shape or not finite.
            ActuatorLimitError: a value outside its limits.
        """
        a = np.asarray(actuators, dtype=float).reshape(-1)
        if a.shape != self.actuated_idx.shape or not np.isfinite(a).all():
            raise InvalidValueError(
                "actuators",
                a.tolist(),
                f"{len(self.actuated_joints)} finite values for {', '.join(self.actuated_joints)}",
            )
        lim = self.actuator_limits
        if (a < lim[:, 0]).any() or (a > lim[:, 1]).any():
            k = int(np.argmax((a < lim[:, 0]) | (a > lim[:, 1])))
            raise ActuatorLimitError(self.actuated_joints[k], a[k], *lim[k])
        return a

    def caution_hint(self) -> str:
        """The model's cautions as the tail of an error message (``""`` when it has none)."""
        if not self.cautions:
            return ""
        return "; the model was loaded with a warning: " + "; ".join(self.cautions)

    def check_configuration(self, q: ArrayLike) -> np.ndarray:
        """Validate a configuration's shape and finiteness; returns it as a float array (nq,)."""
        arr = np.asarray(q, dtype=float).reshape(-1)
        if arr.shape != (self.nq,) or not np.all(np.isfinite(arr)):
            raise InvalidValueError("q", arr.tolist(), f"{self.nq} finite values")
        return arr

    def _joint_id(self, joint: str) -> int:
        if not self.model.existJointName(joint):
            raise UnknownNameError("joint", joint, list(self.model.names)[1:])
        return int(self.model.getJointId(joint))


def build_model(
    xml: str, *, source: str = "<string>", measured_frame: str | None = None
) -> ClosedLoopModel:
    """Parse URDF text and its declarations into a model whose home is the zero configuration.

    The home is not assembled here (that needs the kinematics): use
    :func:`prru_pin.loading.load_model_from_string`, which reduces a published description
    (:func:`prru_pin.formats.reduction.reduce_description`: continuous, floating, planar and mimic
    joints, joints that do not move the measured frame), calls this and closes the loops. The held
    joints and notes are read from the text's reduction annotations. A ``measured_frame`` given
    overrides the file's ``<measured_frame>`` (noted), except the link of a calibrated file's
    declared ``<link>_calibrated`` (its measured frame moved off the link,
    :func:`prru_pin.formats.urdf.urdf_string`): that one is used, with a note. An ``<ik_task>`` that
    names one component per actuator of the published file is not used when held joints leave
    another count (noted).

    Raises:
        UrdfError: malformed XML, duplicate link or joint names, joints that make no tree (a
            joint from a link to itself, a link with two parents, several roots), an origin
            farther than :data:`MAX_ORIGIN` [m], a tree Pinocchio cannot build, unsupported
            joints, or declarations that do not fit the tree.
    """
    root = parse_root(xml, source)
    held, notes = reduction_record(root)
    model = build_tree(xml, root, source)
    movable = list(model.names)[1:]
    actuated = transmission_joints(root, movable, source)
    links = {f.name for f in model.frames if f.type == pin.FrameType.BODY}
    closures = loop_closures(root, model, links, source)
    passive = [n for n in movable if n not in actuated]
    n_eq = sum(c.dim for c in closures)
    # more equations than passive joints is an overconstrained (redundant) closure system, solved
    # in least squares; the rank of the closure Jacobian is checked where the home is assembled
    if n_eq < len(passive):
        raise UrdfError(
            source,
            f"{len(closures)} closures give {n_eq} equations for {len(passive)} passive joints; "
            "the passive joints are under-determined: actuate more joints (<transmission>) or "
            "close more loops",
        )
    check_actuator_limits(root, actuated, source)
    declared = measured_frame_element(root, source)
    declared_link = None if declared is None else str(declared.get("link"))
    frame = measured_frame or declared_link or "platform"
    if frame not in links:
        close = ", ".join(close_matches(frame, sorted(links)))
        close = f" (closest: {close})" if close and (measured_frame or declared_link) else ""
        if measured_frame:
            where = ""
        elif declared_link:
            where = " (the file's <measured_frame>)"
        else:  # the 3-PRRU's name: another robot's file must be told its measured link
            where = " (the default: the file declares no <measured_frame>; pass --measured-frame)"
        raise UrdfError(
            source,
            f"measured frame {frame!r} is not a link{where}{close}; links: "
            f"{', '.join(sorted(links))}",
        )
    if measured_frame is not None and declared_link not in (None, measured_frame):
        if declared_link == calibrated_link_name(measured_frame) and is_calibrated_link(
            root, measured_frame
        ):
            # the file is a calibration of the given link's measured frame: its calibrated
            # placement, not the link's nominal frame, is what the readings see
            frame = declared_link
            notes = (
                *notes,
                f"measured frame {measured_frame!r}: the file declares {declared_link!r}, the "
                "calibrated placement of the frame measured on that link (written by prru-pin "
                f"calibrate); {declared_link!r} is used",
            )
        else:
            notes = (
                *notes,
                f"measured frame {measured_frame!r} (given) overrides the file's "
                f'<measured_frame link="{declared_link}"/>',
            )
    task = ik_task_components(root, len(actuated), source, bool(held))
    declared_task = root.find("ik_task")
    if held and not task and declared_task is not None:
        notes = (
            *notes,
            f"<ik_task components={declared_task.get('components')!r}> not used: it names one "
            f"component per actuator of the published file, and the joints held leave "
            f"{len(actuated)} actuated; give ik --task",
        )
    return ClosedLoopModel(
        model=model,
        source=source,
        urdf_xml=xml,
        actuated_joints=tuple(actuated),
        passive_joints=tuple(passive),
        closures=tuple(closures),
        measured_frame=str(frame),
        q_home=pin.neutral(model),
        task=task,
        held_joints=held,
        notes=notes,
    )


def nominal_measured_link(clm: ClosedLoopModel) -> str:
    """The link a model's measured frame was calibrated from: ``X`` for the link
    ``X_calibrated`` a calibrated URDF adds for ``X``'s moved measured frame, else the measured
    frame itself (what a nominal model of the same robot measures)."""
    frame = clm.measured_frame
    if frame.endswith(CALIBRATED_SUFFIX):
        link = frame[: -len(CALIBRATED_SUFFIX)]
        if is_calibrated_link(parse_root(clm.urdf_xml, clm.source), link):
            return link
    return frame


__all__ = [
    "CAUTION_INCONSISTENT",
    "CAUTION_SINGULAR",
    "MAX_ORIGIN",
    "ClosedLoopModel",
    "build_model",
    "calibrated_link_name",
    "locate_example_robot",
    "locate_urdf",
    "nominal_measured_link",
]
