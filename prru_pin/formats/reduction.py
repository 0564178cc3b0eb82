"""Reducing a published robot description to the model prru_pin solves (URDF text -> URDF text).

A robot's own URDF (a mobile manipulator, a humanoid) holds much that a calibration of one
measured frame cannot use, and joints prru_pin does not model (one coordinate per joint). Before
Pinocchio builds the tree, :func:`reduce_description` rewrites the URDF:

- ``continuous`` joints on the kept set become revolute joints with limits
  :data:`CONTINUOUS_RANGE` (-2 pi .. 2 pi rad: one coordinate, multi-turn readings of a wrist
  within one turn either way);
- ``floating`` and ``planar`` joints (a mobile base) are held at their file pose (identity);
- joints matching a ``locked`` pattern are held;
- by default (``prune``), every movable joint that cannot move the measured frame is held: the
  joints on the path from the root link to the measured frame stay, and so does every loop that
  acts on them (a closure's loop joints are the symmetric difference of its two frames' root
  paths; a loop meeting the kept set adds its joints, to a fixpoint); loop closures whose loop is
  entirely outside are dropped;
- ``mimic`` joints are held when off the kept set (grippers, fingers); one on it is refused
  (prru_pin models no coupling between coordinates);
- a ``<transmission>`` naming a held joint is ignored for that joint (a note, never an error);
- a serial chain (no loop closure kept) whose kept joints lack a ``<transmission>`` gets one for
  each: with no closure to determine it, a joint can only be actuated.

A held joint becomes ``fixed`` with its origin composed with ``exp(value * axis)``; the value is
the ``hold`` one, else 0 when inside its limits, else the midpoint of its limits. Every change is
recorded on the XML itself (``prru_*`` attributes and renamed elements, ignored by URDF parsers),
so the reduced text is self-describing: :func:`reduction_record` reads back what was held, a
reduced text reduces to itself, and :func:`restore_published` undoes the changes for an export
(the user's published file with calibrated origins).

The URDF elements the converters share (:func:`parse_urdf`, :func:`joint_origin`,
:func:`transmission_element`, :func:`urdf_document`) are built in :mod:`._urdf_xml`, the name
suggestions of messages (:func:`close_matches`, :func:`closest_first`) in :mod:`._suggestions`;
both are exported here.
"""

from __future__ import annotations

import fnmatch
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin

from ..exceptions import InvalidValueError, UnknownNameError, UrdfError
from ._suggestions import close_matches, closest_first
from ._urdf_xml import joint_origin, parse_urdf, transmission_element, urdf_document

#: Limits [rad] given to a kept ``continuous`` joint (a revolute without limits in URDF).
CONTINUOUS_RANGE = (-2.0 * math.pi, 2.0 * math.pi)
#: URDF joint types with one coordinate that prru_pin keeps movable.
ONE_COORDINATE = ("revolute", "prismatic", "continuous")
#: URDF joint types of a mobile base: always held at the file pose.
BASE_TYPES = ("floating", "planar")
#: Reasons recorded for a held joint.
REASON_LOCKED = "locked"
REASON_PRUNED = "does not move the measured frame"
REASON_BASE = "mobile base, held at its file pose"

# Annotations on the reduced XML (unknown to URDF parsers, so Pinocchio ignores them).
_TYPE = "prru_type"  # joint attribute: the published type, when changed
_HELD = "prru_held"  # joint attribute: the value held [m or rad]
_REASON = "prru_reason"  # joint attribute: why it is held
_ORIGIN = "prru_origin"  # joint child: the published <origin> of a joint held away from 0
_LIMIT = "prru_limit"  # joint child: the published <limit> of a continuous joint made revolute
_MIMIC = "prru_mimic"  # joint child: the published <mimic> of a held joint
_TRANS_JOINT = "prru_joint"  # transmission child: a held joint's entry
_ADDED = "prru_added"  # transmission attribute: added for a serial chain's joint
_CLOSURE = "prru_loop_closure"  # a dropped <loop_closure>


def reduce_description(
    xml: str,
    *,
    source: str = "<string>",
    measured_frame: str | None = None,
    locked: Sequence[str] = (),
    hold: Mapping[str, float] | None = None,
    prune: bool = True,
) -> str:
    """The URDF text reduced to what prru_pin models of the measured frame (see the module).

    Args:
        xml: URDF text (with ``<loop_closure>`` declarations, if any).
        source: where it was read from (messages).
        measured_frame: the measured link (default: the file's ``<measured_frame>``, else
            ``platform``).
        locked: joint names or ``fnmatch`` patterns of joints held; each must match a joint that
            is not fixed.
        hold: ``{joint: value [m or rad]}`` of held joints; other names are not used here (the
            measurement reader reads the kept joints' values and refuses unknown names).
        prune: hold every joint that cannot move the measured frame (False: keep them all).

    Returns:
        The reduced text (``xml`` itself when nothing changes, or when it is no URDF: the model
        then says what is wrong).

    Raises:
        UnknownNameError: a ``locked`` pattern that matches no movable joint.
        InvalidValueError: a ``hold`` value outside its joint's limits, or for a mobile base.
        UrdfError: a ``mimic`` joint that moves the measured frame.
    """
    if isinstance(locked, str):  # a str is a Sequence[str] of its characters
        raise InvalidValueError("locked", locked, "a sequence of names, e.g. [name]")
    try:
        root = _parse(xml)
    except ET.ParseError:
        return xml
    if root.tag != "robot":
        return xml
    joints = {str(j.get("name")): j for j in root.findall("joint")}
    movable = [n for n, j in joints.items() if j.get("type", "fixed") != "fixed"]
    held = _held_by_request(joints, movable, locked, hold or {})
    kept, closures = _relevant(root, joints, movable, measured_frame) if prune else (None, [])
    for name in movable:
        jtype = joints[name].get("type")
        if name in held:
            continue
        if jtype in BASE_TYPES:
            held[name] = (_default_value(joints[name], hold or {}), REASON_BASE)
        elif kept is not None and name not in kept:
            held[name] = (_default_value(joints[name], hold or {}), REASON_PRUNED)
    for name in movable:
        mimic = joints[name].find("mimic")
        if name not in held and mimic is not None:
            raise UrdfError(
                source,
                f"joint {name!r} mimics joint {mimic.get('joint')!r} and moves the measured "
                "frame; prru_pin models one coordinate per joint and no coupling: lock it "
                f"(--lock {name} with --hold {name}=VALUE) or remove its <mimic>",
            )
    continuous = any(joints[n].get("type") == "continuous" for n in movable)
    if not (held or continuous or closures or _serial_needs_transmissions(root, movable)):
        return xml  # the text as given: a mechanism of the library loads byte for byte
    _apply(root, joints, held, source)
    _drop_closures(root, closures)
    _add_serial_transmissions(root, joints)
    return _prolog(xml) + ET.tostring(root, encoding="unicode")


def reapply_held(xml: str, held: Sequence[tuple[str, float, str]], *, source: str) -> str:
    """A published URDF text with the given joints held again, continuous ones on the kept set
    made revolute (what an exported model's reload is compared with).

    Args:
        xml: URDF text (a published file, or :func:`restore_published`'s output).
        held: ``(joint, value [m or rad], reason)`` of each held joint
            (:attr:`ClosedLoopModel.held_joints`).
        source: where it was read from (messages).

    Raises:
        UrdfError: malformed XML, or a held joint that the text does not have.
    """
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    joints = {str(j.get("name")): j for j in root.findall("joint")}
    missing = [n for n, _, _ in held if n not in joints]
    if missing:
        raise UrdfError(source, f"held joints {missing} are not joints of the text")
    _apply(root, joints, {n: (v, r) for n, v, r in held}, source)
    return ET.tostring(root, encoding="unicode")


#: A note lists this many names at most (the model's ``held_joints`` keeps them all).
_NOTE_NAMES = 12


def _listing(names: Sequence[str]) -> str:
    """The names of a note, the first :data:`_NOTE_NAMES` and how many more."""
    shown = ", ".join(names[:_NOTE_NAMES])
    more = len(names) - _NOTE_NAMES
    return shown + (
        f" and {more} more (ClosedLoopModel.held_joints, the report)" if more > 0 else ""
    )


def reduction_record(
    root: ET.Element,
) -> tuple[tuple[tuple[str, float, str], ...], tuple[str, ...]]:
    """What a reduced URDF holds, read from its annotations.

    Args:
        root: the ``<robot>`` element of a (reduced or published) URDF.

    Returns:
        ``(held, notes)``: ``(joint, value [m or rad], reason)`` of each held joint in file order,
        and one line per kind of change (empty for a published file).
    """
    held: list[tuple[str, float, str]] = []
    made_revolute = []
    for joint in root.findall("joint"):
        name = str(joint.get("name"))
        if joint.get(_HELD) is not None:
            held.append((name, float(joint.get(_HELD, "0")), str(joint.get(_REASON))))
        elif joint.get(_TYPE) == "continuous":
            made_revolute.append(name)
    notes = []
    if made_revolute:
        lo, hi = CONTINUOUS_RANGE
        notes.append(
            f"continuous joints made revolute with limits [{lo:.4g}, {hi:.4g}] rad (+-2 pi): "
            + ", ".join(made_revolute)
        )
    for reason in dict.fromkeys(r for _, _, r in held):
        group = [f"{n}={v:.6g}" for n, v, r in held if r == reason]
        joints = "joint" if len(group) == 1 else "joints"
        notes.append(f"{len(group)} {joints} held ({reason}): {_listing(group)}")
    ignored = [
        f"{t.get('name')} ({j.get('name')})"
        for t in root.iter("transmission")
        for j in t.iter(_TRANS_JOINT)
    ]
    if ignored:
        notes.append(f"{len(ignored)} transmission(s) of held joints ignored: {_listing(ignored)}")
    dropped = [str(c.get("name")) for c in root.iter(_CLOSURE)]
    if dropped:
        notes.append(
            "loop closures that do not act on the measured frame dropped: " + ", ".join(dropped)
        )
    added = [
        str(j.get("name"))
        for t in root.iter("transmission")
        if t.get(_ADDED)
        for j in t.iter("joint")
    ]
    if added:
        notes.append(
            "serial chain (no loop closure): joints without a <transmission> taken as actuated: "
            + ", ".join(added)
        )
    return tuple(held), tuple(notes)


def published_origin(joint: ET.Element, parent_M_child: pin.SE3) -> pin.SE3:
    """The published ``<origin>`` of a reduced joint whose reduced origin is ``parent_M_child``.

    A held joint's reduced origin is its published origin composed with ``exp(value * axis)``;
    any other joint's is its published origin.

    Args:
        joint: the joint element of the reduced URDF.
        parent_M_child: its origin in the reduced URDF (as a model gives it, e.g. calibrated).
    """
    value = joint.get(_HELD)
    if value is None:
        return parent_M_child
    return parent_M_child * _motion(joint, float(value), str(joint.get(_TYPE))).inverse()


def template_origin(joint: ET.Element) -> ET.Element | None:
    """The published ``<origin>`` element of a reduced joint (None when it has none)."""
    saved = joint.find(_ORIGIN)
    return saved if saved is not None else joint.find("origin")


def restore_published(root: ET.Element) -> None:
    """Undo a reduction in place (types, limits, mimics, transmissions, closures), except the
    joints' ``<origin>`` (the caller writes those, see :func:`published_origin`).

    Args:
        root: the ``<robot>`` element of a reduced URDF.
    """
    for joint in root.findall("joint"):
        published = joint.get(_TYPE)
        if published is None:
            continue
        held = joint.get(_HELD) is not None
        joint.set("type", published)
        for attr in (_TYPE, _HELD, _REASON):
            joint.attrib.pop(attr, None)
        for child in joint.findall(_ORIGIN):
            joint.remove(child)
        for child in joint.findall(_MIMIC):
            child.tag = "mimic"
        if published == "continuous" and not held:
            for child in joint.findall("limit"):
                joint.remove(child)
            for child in joint.findall(_LIMIT):
                child.tag = "limit"
    for trans in list(root.iter("transmission")):
        if trans.get(_ADDED):
            root.remove(trans)
            continue
        for child in trans.iter(_TRANS_JOINT):
            child.tag = "joint"
    for closure in root.iter(_CLOSURE):
        closure.tag = "loop_closure"


# ----------------------------------------------------------------------------------------------


def _parse(xml: str) -> ET.Element:
    """The root element, comments kept (the export writes the published file's comments)."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    parser.feed(xml)
    return parser.close()


def _prolog(xml: str) -> str:
    """The text before the root element (declaration, leading comments)."""
    for match in re.finditer(r"<!--.*?-->|<robot[\s>/]", xml, flags=re.S):
        if not match.group().startswith("<!--"):
            return xml[: match.start()]
    return ""


def _held_by_request(
    joints: dict[str, ET.Element],
    movable: list[str],
    locked: Sequence[str],
    hold: Mapping[str, float],
) -> dict[str, tuple[float, str]]:
    """The locked joints with their values; every pattern checked."""
    held: dict[str, tuple[float, str]] = {}
    for pattern in locked:
        matched = fnmatch.filter(movable, pattern)
        if not matched:
            raise UnknownNameError(
                "joint (--lock pattern)", pattern, closest_first(pattern, movable)
            )
        for name in matched:
            held[name] = (_default_value(joints[name], hold), REASON_LOCKED)
    return held


def _limits(joint: ET.Element) -> tuple[float, float] | None:
    """``(lower, upper)`` of a limited joint (None: continuous, or no bounds given)."""
    limit = joint.find("limit")
    if joint.get("type") not in ("revolute", "prismatic") or limit is None:
        return None
    try:
        lower, upper = float(limit.get("lower", "0")), float(limit.get("upper", "0"))
    except ValueError:
        return None  # the model reports the bad number
    if lower == upper == 0.0:  # URDF's default: no bounds written
        return None
    return lower, upper


def _default_value(joint: ET.Element, hold: Mapping[str, float]) -> float:
    """The value a held joint is held at: ``hold``'s, else 0 within limits, else the midpoint."""
    name = str(joint.get("name"))
    jtype = joint.get("type")
    limits = _limits(joint)
    if name in hold:
        value = float(hold[name])
        if jtype in BASE_TYPES:
            raise InvalidValueError(
                f"--hold {name}",
                value,
                f"no value: a {jtype} joint (mobile base) is held at its file pose; hold only "
                "revolute, prismatic or continuous joints",
            )
        if not math.isfinite(value) or (limits is not None and not limits[0] <= value <= limits[1]):
            unit = "m" if jtype == "prismatic" else "rad"
            valid = (
                f"a finite value [{unit}]"
                if limits is None
                else f"within its limits [{limits[0]}, {limits[1]}] [{unit}]"
            )
            raise InvalidValueError(f"--hold {name}", value, valid)
        return value
    if limits is None or limits[0] <= 0.0 <= limits[1]:
        return 0.0
    return 0.5 * (limits[0] + limits[1])


def _root_path(link: str, parent_joint: dict[str, ET.Element]) -> list[str]:
    """Names of the joints from the root link down to ``link``."""
    path: list[str] = []
    seen = {link}
    while link in parent_joint:
        joint = parent_joint[link]
        path.append(str(joint.get("name")))
        parent = joint.find("parent")
        link = str(parent.get("link")) if parent is not None else ""
        if link in seen:  # a cycle of joints: the model refuses the tree
            break
        seen.add(link)
    return path[::-1]


def _relevant(
    root: ET.Element, joints: dict[str, ET.Element], movable: list[str], measured_frame: str | None
) -> tuple[set[str] | None, list[ET.Element]]:
    """(the movable joints that can move the measured frame, the closures to drop); None when
    the measured frame is not a link (the model reports it)."""
    declared = root.findall("measured_frame")
    frame = measured_frame or (declared[0].get("link") if len(declared) == 1 else "platform")
    links = {el.get("name") for el in root.findall("link")}
    if frame not in links:
        return None, []
    parent_joint: dict[str, ET.Element] = {}
    for joint in joints.values():
        child = joint.find("child")
        if child is not None:
            parent_joint[str(child.get("link"))] = joint
    one = {n for n in movable if joints[n].get("type") in ONE_COORDINATE}
    kept = set(_root_path(str(frame), parent_joint)) & one
    loops = []
    for closure in root.findall("loop_closure"):
        a, b = (str(closure.get(k)) for k in ("frame_a", "frame_b"))
        if a not in links or b not in links:
            return None, []  # the model names the bad frame
        loop = (set(_root_path(a, parent_joint)) ^ set(_root_path(b, parent_joint))) & one
        if not loop:
            return None, []  # a closure no joint can violate: the model refuses it, as given
        loops.append((closure, loop))
    active: set[int] = set()
    grown = True
    while grown:  # a loop meeting the kept set adds its joints, until none does
        grown = False
        for k, (_, loop) in enumerate(loops):
            if k not in active and loop & kept:
                active.add(k)
                kept |= loop
                grown = True
    return kept, [c for k, (c, _) in enumerate(loops) if k not in active]


def _axis(joint: ET.Element, source: str) -> np.ndarray:
    """The unit ``<axis>`` of a joint (URDF's default 1 0 0 when absent)."""
    axis = joint.find("axis")
    text = "1 0 0" if axis is None else axis.get("xyz", "1 0 0")
    try:
        xyz = np.array([float(v) for v in text.split()])
    except ValueError:
        xyz = np.zeros(0)
    norm = float(np.linalg.norm(xyz)) if xyz.shape == (3,) else 0.0
    if not (np.isfinite(norm) and norm > 1e-12):  # the model's rule for a movable joint's axis
        raise UrdfError(
            source,
            f"joint {joint.get('name')!r} <axis> xyz={text!r}: a held joint needs 3 finite "
            "numbers of non-zero length (its value moves its child along or about the axis)",
        )
    return xyz / norm


def _motion(joint: ET.Element, value: float, jtype: str, source: str = "<string>") -> pin.SE3:
    """``exp(value * axis)`` of a one-coordinate joint (identity for a mobile base)."""
    if jtype in BASE_TYPES or value == 0.0:
        return pin.SE3.Identity()
    axis = _axis(joint, source)
    if jtype == "prismatic":
        return pin.SE3(np.eye(3), value * axis)
    return pin.SE3(pin.AngleAxis(value, axis).matrix(), np.zeros(3))


def _apply(
    root: ET.Element, joints: dict[str, ET.Element], held: dict[str, tuple[float, str]], source: str
) -> None:
    """Hold the joints of ``held`` and make the other continuous joints revolute, annotated."""
    for name, joint in joints.items():
        jtype = str(joint.get("type"))
        if name in held:
            value, reason = held[name]
            if value != 0.0 and jtype not in BASE_TYPES:
                moved = joint_origin(joint, source) * _motion(joint, value, jtype, source)
                origin = joint.find("origin")
                # the published origin (none: identity), to undo the move exactly on export
                ET.SubElement(joint, _ORIGIN, {} if origin is None else dict(origin.attrib))
                if origin is None:
                    origin = ET.SubElement(joint, "origin")
                rpy = pin.rpy.matrixToRpy(moved.rotation)
                origin.set("xyz", " ".join(repr(float(v)) for v in moved.translation))
                origin.set("rpy", " ".join(repr(float(v)) for v in rpy))
            joint.set(_TYPE, jtype)
            joint.set("type", "fixed")
            joint.set(_HELD, repr(float(value)))
            joint.set(_REASON, reason)
            for child in joint.findall("mimic"):
                child.tag = _MIMIC
        elif jtype == "continuous":
            joint.set(_TYPE, jtype)
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is not None:
                ET.SubElement(joint, _LIMIT, dict(limit.attrib))
            else:
                limit = ET.SubElement(joint, "limit")
            lo, hi = CONTINUOUS_RANGE
            limit.set("lower", repr(lo))
            limit.set("upper", repr(hi))
            limit.attrib.setdefault("effort", "0")  # urdfdom requires both on a revolute
            limit.attrib.setdefault("velocity", "0")
    for trans in root.iter("transmission"):
        for child in trans.iter("joint"):
            if child.get("name") in held:
                child.tag = _TRANS_JOINT


def _drop_closures(root: ET.Element, closures: list[ET.Element]) -> None:
    for closure in closures:
        closure.tag = _CLOSURE


def _kept_joints(joints: dict[str, ET.Element]) -> list[str]:
    return [n for n, j in joints.items() if j.get("type", "fixed") != "fixed"]


def _serial_needs_transmissions(root: ET.Element, movable: list[str]) -> bool:
    """A tree with no closure some of whose movable joints lack a transmission."""
    if root.findall("loop_closure"):
        return False
    declared = {j.get("name") for t in root.iter("transmission") for j in t.iter("joint")}
    return any(n not in declared for n in movable)


def _add_serial_transmissions(root: ET.Element, joints: dict[str, ET.Element]) -> None:
    """A transmission for each kept joint of a serial chain (no closure kept) that has none."""
    if root.findall("loop_closure"):
        return
    declared = {j.get("name") for t in root.iter("transmission") for j in t.iter("joint")}
    for name in _kept_joints(joints):
        if name not in declared:
            trans = ET.SubElement(root, "transmission", {"name": f"{name}_transmission"})
            trans.set(_ADDED, "1")
            ET.SubElement(trans, "joint", {"name": name})


__all__ = [
    "BASE_TYPES",
    "CONTINUOUS_RANGE",
    "REASON_BASE",
    "REASON_LOCKED",
    "REASON_PRUNED",
    "close_matches",
    "closest_first",
    "joint_origin",
    "parse_urdf",
    "published_origin",
    "reapply_held",
    "reduce_description",
    "reduction_record",
    "restore_published",
    "template_origin",
    "transmission_element",
    "urdf_document",
]
