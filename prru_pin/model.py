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
import math
import sysconfig
import xml.etree.ElementTree as ET
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .closures import LoopClosure, closure_class, closure_types
from .conventions import POSE_COMPONENTS
from .exceptions import ActuatorLimitError, InvalidValueError, UnknownNameError, UrdfError
from .formats.reduction import close_matches, reduction_record

#: Pinocchio joint models with one coordinate that prru_pin handles, by their shortname prefix.
_SUPPORTED_JOINTS = {"JointModelR": "revolute", "JointModelP": "prismatic"}
#: A movable joint's ``<axis xyz>`` shorter than this is zero to rounding: Pinocchio normalises the
#: axis, and a zero one becomes NaN (and one below ~1e-154 too: its squared norm underflows).
_MIN_AXIS_NORM = 1e-12
#: Numeric attributes of URDF elements that prru_pin checks before Pinocchio parses them (urdfdom
#: refuses bad ones only with lines on stderr and a generic error): attribute -> count.
_VECTOR = 3
_LIMIT_ATTRIBUTES = ("lower", "upper", "effort", "velocity")
#: Largest ``|x|``, ``|y|`` or ``|z|`` [m] of an ``<origin xyz>``: no robot has a joint or a body
#: 100 m from the frame it is given in, so more is a file in other units (millimetres, most
#: likely) or a corrupt number (1e300: the loops cannot be closed at home). The bound of a measured
#: coordinate too (:data:`prru_pin.formats.measurements.PLAUSIBLE_RANGE`).
MAX_ORIGIN = 100.0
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
        return _joint_kind(self.model.joints[self._joint_id(joint)])

    def joint_axis(self, joint: str) -> np.ndarray:
        """(3,) unit axis of a joint in its own (local) frame."""
        return _joint_axis(self.model.joints[self._joint_id(joint)])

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


def _joint_kind(jmodel) -> str:
    short = jmodel.shortname()
    for prefix, kind in _SUPPORTED_JOINTS.items():
        if short.startswith(prefix) and jmodel.nq == 1 and jmodel.nv == 1:
            return kind
    raise InvalidValueError("joint type", short, "revolute or prismatic joints (one coordinate)")


def _joint_axis(jmodel) -> np.ndarray:
    """Unit axis of a 1-dof joint in its local frame, read from its motion subspace."""
    motion = np.asarray(jmodel.createData().S).reshape(6, -1)[:, 0]  # linear then angular
    axis = motion[:3] if _joint_kind(jmodel) == "prismatic" else motion[3:]
    return axis / np.linalg.norm(axis)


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
    root = _parse_root(xml, source)
    held, notes = reduction_record(root)
    model = _build_tree(xml, root, source)
    movable = list(model.names)[1:]
    actuated = _actuated_joints(root, movable, source)
    links = {f.name for f in model.frames if f.type == pin.FrameType.BODY}
    closures = _closures(root, model, links, source)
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
    _check_actuator_limits(root, actuated, source)
    declared = _measured_frame_element(root, source)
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
        if declared_link == calibrated_link_name(measured_frame) and _is_calibrated_link(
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
    task = _ik_task(root, len(actuated), source, bool(held))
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


def _ik_task(root: ET.Element, n_actuated: int, source: str, held: bool) -> tuple[str, ...]:
    """The ``<ik_task components="..">`` declaration: one distinct pose component per actuator;
    none when joints are ``held`` and the declaration counts the published file's actuators."""
    declared = root.findall("ik_task")
    if not declared:
        return ()
    if len(declared) > 1:
        raise UrdfError(source, f"{len(declared)} <ik_task> elements; declare one")
    names = tuple((declared[0].get("components") or "").split())
    bad = [n for n in names if n not in POSE_COMPONENTS]
    if held and not bad and len(set(names)) == len(names) != n_actuated:
        return ()  # the published robot's task; the joints held leave another count (noted)
    if bad or len(set(names)) != len(names) or len(names) != n_actuated:
        raise UrdfError(
            source,
            f"<ik_task components={' '.join(names)!r}>: expected {n_actuated} distinct names "
            f"(one per actuated joint) among {', '.join(POSE_COMPONENTS)}",
        )
    return names


def _parse_root(xml: str, source: str) -> ET.Element:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    if root.tag != "robot":
        raise UrdfError(source, f"root element is <{root.tag}>, expected <robot>")
    _check_tree(root, source)
    _check_joint_numbers(root, source)
    _check_link_origins(root, source)
    return root


def _numbers(el: ET.Element, attr: str, what: str, source: str, n: int) -> list[float] | None:
    """The ``n`` finite numbers of an attribute (None when it is absent)."""
    text = el.get(attr)
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != n:
        count = "a number" if n == 1 else f"{n} numbers"
        raise UrdfError(source, f"{what}: {attr}={text!r} is not {count}")
    if not all(map(math.isfinite, values)):
        raise UrdfError(source, f"{what}: {attr}={text!r} is not finite (NaN or inf)")
    return values


def _check_joint_numbers(root: ET.Element, source: str) -> None:
    """Every joint's ``<origin>``, ``<axis>`` and ``<limit>`` numbers are finite; a movable
    joint's axis has a length (a missing ``<axis>`` is the URDF default 1 0 0)."""
    for joint in root.findall("joint"):  # direct children: <transmission> has <joint> too
        what = f"joint {joint.get('name')!r}"
        origin = joint.find("origin")
        if origin is not None:
            _check_origin(origin, f"{what} <origin>", source)
        limit = joint.find("limit")
        if limit is not None:
            for attr in _LIMIT_ATTRIBUTES:
                _numbers(limit, attr, f"{what} <limit>", source, 1)
        axis = joint.find("axis")
        if axis is None:
            continue
        xyz = _numbers(axis, "xyz", f"{what} <axis>", source, _VECTOR)
        if joint.get("type") == "fixed":
            continue
        if xyz is None:
            raise UrdfError(
                source,
                f"{what} <axis> has no xyz attribute (Pinocchio reads a zero axis); give xyz, "
                "or leave <axis> out for the URDF default 1 0 0",
            )
        if math.hypot(*xyz) < _MIN_AXIS_NORM:
            raise UrdfError(
                source,
                f"{what} <axis> xyz={axis.get('xyz')!r} has zero length (norm "
                f"{math.hypot(*xyz):.3g} < {_MIN_AXIS_NORM:g}); a movable joint needs a direction",
            )


def _check_link_origins(root: ET.Element, source: str) -> None:
    """The ``<origin>`` numbers of every link's inertial, visual and collision are finite."""
    for link in root.findall("link"):
        for child in link:
            origin = child.find("origin")
            if origin is not None:
                _check_origin(origin, f"link {link.get('name')!r} <{child.tag}> <origin>", source)


def _check_origin(origin: ET.Element, what: str, source: str) -> None:
    """An ``<origin>``'s xyz and rpy are finite, and xyz within :data:`MAX_ORIGIN` [m]."""
    _numbers(origin, "rpy", what, source, _VECTOR)
    xyz = _numbers(origin, "xyz", what, source, _VECTOR)
    far = [v for v in xyz or () if abs(v) > MAX_ORIGIN]
    if far:
        raise UrdfError(
            source,
            f"{what}: xyz={origin.get('xyz')!r} is {abs(far[0])!r} m along an axis of its parent "
            f"frame, beyond {MAX_ORIGIN:g} m (each of |x|, |y|, |z| at most {MAX_ORIGIN:g} m): no "
            "robot is that large (lengths in millimetres? URDF lengths are metres)",
        )


def _check_actuator_limits(root: ET.Element, actuated: list[str], source: str) -> None:
    """An actuated joint's ``<limit>`` has lower <= upper."""
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name in actuated:
        limit = joints[name].find("limit") if name in joints else None
        if limit is None:
            continue
        lower = _numbers(limit, "lower", "", source, 1)
        upper = _numbers(limit, "upper", "", source, 1)
        if lower is not None and upper is not None and lower[0] > upper[0]:
            raise UrdfError(
                source,
                f"actuated joint {name!r} <limit>: lower={limit.get('lower')!r} is above "
                f"upper={limit.get('upper')!r}",
            )


#: Suffix of the link :func:`prru_pin.formats.urdf.urdf_string` adds for a measured frame moved off
#: its link (on the fixed joint ``<link>_calibrated_joint``).
CALIBRATED_SUFFIX = "_calibrated"


def calibrated_link_name(link: str) -> str:
    """The link a calibrated URDF adds for ``link``'s measured frame moved off it."""
    return f"{link}{CALIBRATED_SUFFIX}"


def _is_calibrated_link(root: ET.Element, link: str) -> bool:
    """Whether ``root`` has ``link``'s calibrated measured link on its fixed joint from ``link``."""
    name = calibrated_link_name(link)
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if (
            joint.get("name") == f"{name}_joint"
            and joint.get("type") == "fixed"
            and parent is not None
            and parent.get("link") == link
            and child is not None
            and child.get("link") == name
        ):
            return True
    return False


def nominal_measured_link(clm: ClosedLoopModel) -> str:
    """The link a model's measured frame was calibrated from: ``X`` for the link
    ``X_calibrated`` a calibrated URDF adds for ``X``'s moved measured frame, else the measured
    frame itself (what a nominal model of the same robot measures)."""
    frame = clm.measured_frame
    if frame.endswith(CALIBRATED_SUFFIX):
        link = frame[: -len(CALIBRATED_SUFFIX)]
        if _is_calibrated_link(_parse_root(clm.urdf_xml, clm.source), link):
            return link
    return frame


def _measured_frame_element(root: ET.Element, source: str) -> ET.Element | None:
    """The one ``<measured_frame>`` declaration (None when there is none)."""
    declared = root.findall("measured_frame")
    if len(declared) > 1:
        raise UrdfError(source, f"{len(declared)} <measured_frame> elements; at most one")
    if declared and declared[0].get("link") is None:
        raise UrdfError(
            source,
            f"<measured_frame> has no link attribute (attributes: {declared[0].attrib}); "
            'write <measured_frame link="LINK"/>',
        )
    return declared[0] if declared else None


def _build_tree(xml: str, root: ET.Element, source: str) -> pin.Model:
    """The Pinocchio tree of the URDF, every movable joint a supported one."""
    try:
        model = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(source, f"Pinocchio could not build the model: {exc}") from exc
    # URDF types of the robot's joints (direct children only: <transmission> also holds <joint>)
    urdf_types = {j.get("name"): j.get("type") for j in root.findall("joint")}
    for name in list(model.names)[1:]:
        try:
            _joint_kind(model.joints[model.getJointId(name)])
        except InvalidValueError as exc:
            raise UrdfError(
                source,
                f"joint {name!r} has URDF type {urdf_types.get(name)!r}: {exc} (load it with "
                "prru_pin.load_model, which makes continuous joints revolute and holds floating "
                "and planar ones)",
            ) from exc
    return model


def _actuated_joints(root: ET.Element, movable: list[str], source: str) -> list[str]:
    """The joints named by ``<transmission>`` elements, in order of appearance."""
    actuated: list[str] = []
    for trans in root.iter("transmission"):
        for joint in trans.iter("joint"):
            name = joint.get("name")
            if name not in movable:
                raise UrdfError(
                    source,
                    f"transmission {trans.get('name')!r} names joint {name!r}, which is not a "
                    f"movable joint; movable joints: {', '.join(movable)}",
                )
            if name not in actuated:
                actuated.append(name)
    if not actuated:
        raise UrdfError(source, "no <transmission> declares an actuated joint")
    return actuated


def _closures(root: ET.Element, model: pin.Model, links: set[str], source: str) -> list:
    """The ``<loop_closure>`` declarations, each as an instance of its registered type."""
    closures = []
    for el in root.iter("loop_closure"):
        name, ctype = el.get("name"), el.get("type", "6d")
        if ctype not in closure_types():
            raise UrdfError(
                source,
                f"loop_closure {name!r} has type {ctype!r}; valid: {', '.join(closure_types())}",
            )
        ids = []
        for key in ("frame_a", "frame_b"):
            frame = el.get(key)
            if frame not in links:
                raise UrdfError(
                    source,
                    f"loop_closure {name!r}: {key}={frame!r} is not a link of the model; "
                    f"links: {', '.join(sorted(links))}",
                )
            ids.append(int(model.getFrameId(frame, pin.FrameType.BODY)))
        _check_closure_frames(el, model, ids, source)
        cls = closure_class(ctype)
        closures.append(cls(str(name), str(el.get("frame_a")), str(el.get("frame_b")), *ids))
    return closures


def _check_closure_frames(el: ET.Element, model: pin.Model, ids: list[int], source: str) -> None:
    """A closure joins two frames on different rigid bodies (else it can never be violated)."""
    name, frame_a, frame_b = el.get("name"), el.get("frame_a"), el.get("frame_b")
    if frame_a == frame_b:
        raise UrdfError(
            source,
            f"loop_closure {name!r}: frame_a and frame_b are both {frame_a!r}; a frame closed to "
            "itself is no closure",
        )
    joint_a, joint_b = (model.frames[i].parentJoint for i in ids)
    if joint_a == joint_b:
        raise UrdfError(
            source,
            f"loop_closure {name!r}: frame_a {frame_a!r} and frame_b {frame_b!r} are on the same "
            f"rigid body (both move with Pinocchio joint {model.names[joint_a]!r}); the closure "
            "can never be violated, so it is no closure",
        )


def _check_tree(root: ET.Element, source: str) -> None:
    """Names are unique, and the joints make one tree of the links (urdfdom reports these only on
    stderr, and Pinocchio then says it could not build the model, or drops the joint)."""
    for tag in ("link", "joint"):
        names = Counter(str(el.get("name")) for el in root.findall(tag))
        twice = sorted(n for n, count in names.items() if count > 1)
        if twice:
            raise UrdfError(
                source,
                f"{tag} name {twice[0]!r} is used by {names[twice[0]]} <{tag}> elements"
                f"{' (also: ' + ', '.join(twice[1:]) + ')' if twice[1:] else ''}; each <{tag}> "
                "needs its own name",
            )
    links = {el.get("name") for el in root.findall("link")}
    parent_of: dict[str, str] = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        ends = []
        for key in ("parent", "child"):
            el = joint.find(key)
            link = None if el is None else el.get("link")
            if link not in links:
                raise UrdfError(
                    source,
                    f"joint {name!r}: {key} link {link!r} does not exist; links: "
                    f"{', '.join(sorted(n for n in links if n))}",
                )
            ends.append(str(link))
        if ends[0] == ends[1]:
            raise UrdfError(
                source,
                f"joint {name!r}: parent and child are both link {ends[0]!r}; a joint joins two "
                "different links",
            )
        if ends[1] in parent_of:
            raise UrdfError(
                source,
                f"link {ends[1]!r} is the child of joints {parent_of[ends[1]]!r} and {name!r}; "
                "in a URDF each link has one parent joint (declare a loop with <loop_closure>)",
            )
        parent_of[ends[1]] = str(name)
    roots = sorted(str(n) for n in links if n not in parent_of)
    if len(roots) != 1:
        listed = ", ".join(roots) or "none: a cycle of joints"
        raise UrdfError(
            source,
            f"the joints leave {len(roots)} root links ({listed}); a URDF is one tree: every "
            "link but its root is one joint's child",
        )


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
