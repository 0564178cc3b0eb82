"""The URDF text of an MJCF model: its tree from Pinocchio's model, its connect and weld
equalities as loop closures, its actuated joints as transmissions.

Part of :mod:`prru_pin.formats.mjcf` (its module docstring describes what is written).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..closures import Closure3D, Closure6D
from ..exceptions import UrdfError
from ._mjcf_parse import ROOT_LINK, SITE_EQUALITY_KINDS, attributes, equality_elements, floats
from .reduction import transmission_element, urdf_document

#: Written for a limit the MJCF does not give (SDF's sentinel, as :mod:`prru_pin.formats.sdf`
#: writes).
_UNLIMITED = 1e16
#: A joint frame this close to its body's frame [m, rad] is the body's frame (no offset link).
_SAME_FRAME = 1e-12


#: Pinocchio's one-coordinate joints: URDF type and axis (None: the joint's own ``axis``).
_JOINTS = {
    "JointModelRX": ("revolute", (1.0, 0.0, 0.0)),
    "JointModelRY": ("revolute", (0.0, 1.0, 0.0)),
    "JointModelRZ": ("revolute", (0.0, 0.0, 1.0)),
    "JointModelRevoluteUnaligned": ("revolute", None),
    "JointModelPX": ("prismatic", (1.0, 0.0, 0.0)),
    "JointModelPY": ("prismatic", (0.0, 1.0, 0.0)),
    "JointModelPZ": ("prismatic", (0.0, 0.0, 1.0)),
    "JointModelPrismaticUnaligned": ("prismatic", None),
}


@dataclass(frozen=True)
class Equality:
    """A connect or weld as written (MuJoCo's XML reference, ``equality/connect``, ``weld``).

    Attributes:
        name: the closure's name: the element's, else ``<tag><k>`` (k: position in the file).
        tag: ``connect`` or ``weld``.
        sites: its two sites, or None when given by bodies.
        bodies: body1 and body2 (``world`` when body2 is not given), when given by bodies.
        anchor: (3,) [m] the point held: in body1's frame for a connect, body2's for a weld.
        relpose: for a weld that gives one, body1's point (position) and body2's orientation in
            body1's frame (MuJoCo 4.2 holds ``body1 * relpose.pos`` on ``body2 * anchor``, and
            ``body1.R * relpose.R`` on ``body2.R``: measured, ``efc_pos``); None: the file's.
    """

    name: str
    tag: str
    sites: tuple[str, str] | None = None
    bodies: tuple[str, str] = (ROOT_LINK, ROOT_LINK)
    anchor: tuple[float, ...] = (0.0, 0.0, 0.0)
    relpose: pin.SE3 | None = None


def equality_list(original: ET.Element, source: str) -> list[Equality]:
    """The connects and welds of the file, in file order."""
    found = []
    for k, el in enumerate(equality_elements(original), start=1):
        name = el.get("name") or f"{el.tag}{k}"
        site1, site2 = el.get("site1"), el.get("site2")
        if site1 is not None and site2 is not None:
            found.append(Equality(name, el.tag, sites=(site1, site2)))
            continue
        body1 = el.get("body1")
        if body1 is None:
            raise UrdfError(
                source,
                f"<{el.tag} {attributes(el)}> names one site or no body1; MuJoCo needs site1 "
                "and site2, or body1 (and body2, default the world)",
            )
        anchor = floats(el, "anchor", "0 0 0", 3, source)
        relpose = None
        if el.get("relpose") is not None:
            pose = floats(el, "relpose", "", 7, source)
            if any(pose[3:]):  # a zero quaternion: MuJoCo's "the file's pose"
                quaternion = pin.Quaternion(pose[3], pose[4], pose[5], pose[6]).normalized()
                relpose = pin.SE3(quaternion.matrix(), np.array(pose[:3]))
        bodies = (body1, el.get("body2", ROOT_LINK))
        found.append(Equality(name, el.tag, bodies=bodies, anchor=anchor, relpose=relpose))
    return found


def unmodelled_equalities(original: ET.Element) -> list[str]:
    """The note listing the equalities that close no loop (``joint``, ``tendon``)."""
    kept = [
        f"<{el.tag} {attributes(el)}>"
        for block in original.findall("equality")
        for el in block
        if el.tag not in SITE_EQUALITY_KINDS
    ]
    return [f"equalities that close no loop, not modelled: {kept}"] if kept else []


def actuated_joints(original: ET.Element) -> tuple[list[str], list[str]]:
    """The joints the ``<actuator>`` elements drive, in file order, and notes."""
    tendons = {
        t.get("name"): [j.get("joint", "") for j in t.findall("joint")]
        for block in original.findall("tendon")
        for t in block.findall("fixed")
    }
    actuated: list[str] = []
    ignored = []
    for block in original.findall("actuator"):
        for el in block:
            joint, tendon = el.get("joint"), el.get("tendon")
            if joint is not None:
                joints = [joint]
            elif tendon in tendons:
                joints = tendons[tendon]
            else:
                ignored.append(el.get("name") or el.tag)
                continue
            actuated += [j for j in joints if j not in actuated]
    notes = [f"actuated joints (<actuator>): {actuated}"] if actuated else []
    if ignored:
        notes.append(f"actuators on no joint or fixed tendon, ignored: {ignored}")
    return actuated, notes


def _numbers(*values: float) -> str:
    return " ".join(repr(float(v) + 0.0) for v in values)  # shortest exact; + 0.0: no "-0"


def _origin(parent: ET.Element, aMb: pin.SE3) -> None:
    rpy = pin.rpy.matrixToRpy(aMb.rotation)
    ET.SubElement(parent, "origin", xyz=_numbers(*aMb.translation), rpy=_numbers(*rpy))


def _limit(value: float) -> float:
    return float(np.clip(value, -_UNLIMITED, _UNLIMITED))


class Urdf:
    """The URDF under construction from Pinocchio's model of the MJCF."""

    def __init__(self, name: str, model: pin.Model, source: str):
        self.model = model
        self.source = source
        self.root = ET.Element("robot", name=name)
        self.names: set[str] = set()  # links and joints: Pinocchio's frames share one namespace
        #: link -> (Pinocchio joint, the link's placement in that joint's frame)
        self.pose: dict[str, tuple[int, pin.SE3]] = {}
        self.joint_link: dict[int, str] = {0: ROOT_LINK}  # the link at each joint's frame
        self.tail: list[ET.Element] = []  # declarations, written after the tree
        self.home = model.createData()
        pin.forwardKinematics(model, self.home, pin.neutral(model))
        self._link(ROOT_LINK, 0, pin.SE3.Identity())

    def _name(self, name: str) -> None:
        if name in self.names:
            raise UrdfError(self.source, f"name {name!r} is used twice in the written URDF")
        self.names.add(name)

    def _link(self, name: str, joint: int, placement: pin.SE3) -> ET.Element:
        self._name(name)
        self.pose[name] = (joint, placement)
        return ET.SubElement(self.root, "link", name=name)

    def _fixed(self, name: str, parent: str, child: str, joint: int, placement: pin.SE3) -> None:
        """A fixed joint and the child link at ``placement`` in Pinocchio joint ``joint``."""
        parent_joint, parent_placement = self.pose[parent]
        if parent_joint != joint:
            raise UrdfError(self.source, f"{child!r} is not rigidly attached to {parent!r}")
        self._link(child, joint, placement)
        self._joint(name, "fixed", parent, child, parent_placement.inverse() * placement)

    def _joint(self, name: str, kind: str, parent: str, child: str, origin: pin.SE3) -> ET.Element:
        self._name(name)
        el = ET.SubElement(self.root, "joint", name=name, type=kind)
        _origin(el, origin)
        ET.SubElement(el, "parent", link=parent)
        ET.SubElement(el, "child", link=child)
        return el

    def add_tree(self) -> None:
        """A link per body (sites are bodies here), a joint per Pinocchio joint, a fixed joint
        per body without joint; Pinocchio's frames come parents first."""
        model = self.model
        frame_link = {0: ROOT_LINK}
        for index, frame in enumerate(model.frames):
            if index == 0 or frame.type in (pin.JOINT, pin.FIXED_JOINT):
                frame_link[index] = frame_link.get(frame.parentFrame, ROOT_LINK)
                continue
            if frame.name == ROOT_LINK and frame.type == pin.BODY:
                frame_link[index] = ROOT_LINK  # the world body of _wrap_world: the root link
                continue
            if frame.type != pin.BODY:
                continue
            frame_link[index] = frame.name
            parent = model.frames[frame.parentFrame]
            if parent.type == pin.JOINT:
                self._movable(frame, frame_link[parent.parentFrame])
            else:
                fixed = parent.name if parent.type == pin.FIXED_JOINT else f"{frame.name}_fixed"
                link = frame_link[frame.parentFrame]
                self._fixed(fixed, link, frame.name, frame.parentJoint, frame.placement)

    def _movable(self, body: pin.Frame, parent: str) -> None:
        """The joint that moves ``body`` (at the joint's frame), its link, offset and inertia."""
        model, j = self.model, body.parentJoint
        name = model.names[j]
        parent_joint, parent_placement = self.pose[parent]
        if parent_joint != model.parents[j]:
            raise UrdfError(self.source, f"joint {name!r} does not hang from {parent!r}")
        kind, axis = self._axis(j)
        same = np.abs(body.placement.homogeneous - np.eye(4)).max() < _SAME_FRAME
        child = body.name if same else f"{name}_link"
        link = self._link(child, j, pin.SE3.Identity())
        self.joint_link[j] = child
        inertia = model.inertias[j]
        if inertia.mass > 0:
            inertial = ET.SubElement(link, "inertial")
            _origin(inertial, pin.SE3(np.eye(3), inertia.lever))
            ET.SubElement(inertial, "mass", value=_numbers(inertia.mass))
            (ixx, ixy, ixz), (_, iyy, iyz), (_, _, izz) = inertia.inertia  # about the centre
            values = {"ixx": ixx, "ixy": ixy, "ixz": ixz, "iyy": iyy, "iyz": iyz, "izz": izz}
            ET.SubElement(inertial, "inertia", {k: _numbers(v) for k, v in values.items()})
        lower = model.lowerPositionLimit[model.idx_qs[j]]
        upper = model.upperPositionLimit[model.idx_qs[j]]
        if kind == "revolute" and not (np.isfinite(lower) and np.isfinite(upper)):
            kind = "continuous"
        el = self._joint(
            name, kind, parent, child, parent_placement.inverse() * model.jointPlacements[j]
        )
        ET.SubElement(el, "axis", xyz=_numbers(*axis))
        limits = {
            "lower": _limit(lower),
            "upper": _limit(upper),
            "effort": _limit(model.effortLimit[model.idx_vs[j]]),
            "velocity": _limit(model.velocityLimit[model.idx_vs[j]]),
        }
        ET.SubElement(el, "limit", {k: _numbers(v) for k, v in limits.items()})
        if not same:
            self._fixed(f"{name}_offset", child, body.name, j, body.placement)

    def _axis(self, j: int) -> tuple[str, np.ndarray]:
        joint = self.model.joints[j]
        if joint.shortname() not in _JOINTS:
            raise UrdfError(
                self.source,
                f"joint {self.model.names[j]!r} is Pinocchio's {joint.shortname()}; "
                f"hinge and slide joints are read ({sorted(_JOINTS)})",
            )
        kind, axis = _JOINTS[joint.shortname()]
        if axis is None:
            axis = joint.extract().axis
        return kind, np.asarray(axis, dtype=float)

    def _home(self, link: str) -> pin.SE3:
        """A link's placement in the world at the file's pose (every joint at 0)."""
        joint, placement = self.pose[link]
        return self.home.oMi[joint] * placement

    def add_closure(self, equality: Equality) -> None:
        """Frames ``<name>_a`` / ``_b`` at the constraint's anchor in each body (at the sites for
        sites) and the ``<loop_closure>``."""
        name, identity = equality.name, pin.SE3.Identity()
        links = equality.sites or equality.bodies
        for link in links:
            if link not in self.pose:
                kind = "site" if equality.sites else "body"
                raise UrdfError(self.source, f"<{equality.tag}> {name!r}: no {kind} {link!r}")
        anchors = (identity, identity)
        if equality.sites is None:
            oM1, oM2 = self._home(links[0]), self._home(links[1])
            point = pin.SE3(np.eye(3), np.array(equality.anchor))
            if equality.tag == "connect":  # body1's point, where it lies in body2 at home
                anchors = (point, oM2.inverse() * oM1 * point)
            elif equality.relpose is None:  # body2's point, and where it lies in body1 at home
                anchors = (oM1.inverse() * oM2 * point, point)
            else:  # MuJoCo holds body1's point relpose.pos on body2's, turned by relpose.quat
                anchors = (equality.relpose, point)
        for side, link, anchor in zip("ab", links, anchors, strict=True):
            joint, placement = self.pose[link]
            self._fixed(f"{name}_{side}_fixed", link, f"{name}_{side}", joint, placement * anchor)
        closure = Closure3D if equality.tag == "connect" else Closure6D
        self.tail.append(
            ET.Element(
                "loop_closure",
                name=name,
                type=closure.type,
                frame_a=f"{name}_a",
                frame_b=f"{name}_b",
            )
        )

    def add_transmissions(self, actuated: Sequence[str]) -> None:
        """A ``<transmission>`` per actuated joint, in actuator order."""
        joints = {self.model.names[j] for j in range(1, self.model.njoints)}
        for name in actuated:
            if name not in joints:
                raise UrdfError(
                    self.source,
                    f"an actuator drives {name!r}, which is no joint; joints: {sorted(joints)}",
                )
            self.tail.append(transmission_element(name))

    def text(self, notes: Sequence[str]) -> str:
        """The URDF text, a comment with the notes first."""
        header = f"Generated by prru_pin.mjcf from {self.source} (Pinocchio's MJCF parser):"
        return urdf_document(self.root, self.tail, header, notes)
