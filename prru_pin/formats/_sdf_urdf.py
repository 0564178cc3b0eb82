"""The URDF text of an SDF model's tree: links, joints in frames along their axes, closures.

Part of :mod:`prru_pin.formats.sdf` (its module docstring describes what is written).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np
import pinocchio as pin

from ..exceptions import UnknownNameError, UrdfError
from ._sdf_parse import MIN_AXIS, Axis, Edge, Joint, Link
from .reduction import transmission_element, urdf_document


def _numbers(*values: float) -> str:
    return " ".join(repr(float(v) + 0.0) for v in values)  # shortest exact; + 0.0: no "-0"


def _origin(parent: ET.Element, aMb: pin.SE3) -> None:
    rpy = pin.rpy.matrixToRpy(aMb.rotation)
    ET.SubElement(parent, "origin", xyz=_numbers(*aMb.translation), rpy=_numbers(*rpy))


def _z_along(axis: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation that turns z onto the unit ``axis``."""
    z = np.array([0.0, 0.0, 1.0])
    normal = np.cross(z, axis)
    sine, cosine = float(np.linalg.norm(normal)), float(z @ axis)
    if sine < 1e-15:  # along z: no turn, or a half turn about x
        return np.eye(3) if cosine > 0 else np.diag([1.0, -1.0, -1.0])
    return pin.exp3(normal / sine * math.atan2(sine, cosine))


class Robot:
    """The URDF under construction; every SDF link keeps its SDF frame."""

    def __init__(self, name: str, links: Mapping[str, Link], source: str):
        self.source = source
        self.root = ET.Element("robot", name=name)
        self.link_names: set[str] = set()
        self.joint_names: set[str] = set()
        self.oM: dict[str, pin.SE3] = {}
        self.tail: list[ET.Element] = []  # declarations, written after the tree
        for link in links.values():
            self._link(link)

    def _link(self, link: Link) -> None:
        if link.name in self.link_names:
            raise UrdfError(self.source, f"generated link name {link.name!r} exists already")
        self.link_names.add(link.name)
        self.oM[link.name] = link.oMl
        el = ET.SubElement(self.root, "link", name=link.name)
        if link.frame_only:
            return
        mass, lMi, inertia = link.inertial or (1.0, pin.SE3.Identity(), (1, 0, 0, 1, 0, 1))
        inertial = ET.SubElement(el, "inertial")
        _origin(inertial, lMi)
        ET.SubElement(inertial, "mass", value=_numbers(mass))
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        ET.SubElement(
            inertial, "inertia", {k: _numbers(v) for k, v in zip(keys, inertia, strict=True)}
        )

    def _frame(self, name: str, oMl: pin.SE3) -> None:
        self._link(Link(name, oMl, None, frame_only=True))

    def _joint(
        self,
        name: str,
        jtype: str,
        parent: str,
        child: str,
        origin: pin.SE3,
        axis: Axis | None = None,
    ) -> None:
        if name in self.joint_names:
            raise UrdfError(self.source, f"generated joint name {name!r} exists already")
        self.joint_names.add(name)
        el = ET.SubElement(self.root, "joint", name=name, type=jtype)
        _origin(el, origin)
        ET.SubElement(el, "parent", link=parent)
        ET.SubElement(el, "child", link=child)
        if axis is None:
            return
        ET.SubElement(el, "axis", xyz=_numbers(*axis.xyz))
        limits = (axis.lower, axis.upper, axis.effort, axis.velocity)
        keys = ("lower", "upper", "effort", "velocity")
        ET.SubElement(el, "limit", {k: _numbers(v) for k, v in zip(keys, limits, strict=True)})

    def add_edge(self, edge: Edge) -> None:
        """The URDF joints of a tree edge: one per primitive, each in a frame at the joint whose z
        is its axis, then a fixed joint to the child link's own frame (unless it is the last
        primitive's frame to rounding)."""
        oMj = edge.joint.oMj
        jMc = oMj.inverse() * self.oM[edge.child]
        name = edge.joint.name
        if not edge.axes:
            pMc = self.oM[edge.parent].inverse() * self.oM[edge.child]
            self._joint(name, "fixed", edge.parent, edge.child, pMc)
            return
        frames = [pin.SE3(_z_along(axis.xyz), np.zeros(3)) for _, axis in edge.axes]
        offset = frames[-1].inverse() * jMc
        fold = bool(np.abs(offset.homogeneous - np.eye(4)).max() < MIN_AXIS)
        n = len(edge.axes)
        parent, parent_M_j = edge.parent, self.oM[edge.parent].inverse() * oMj
        for k, ((kind, axis), jMk) in enumerate(zip(edge.axes, frames, strict=True), start=1):
            last = k == n
            child = edge.child if last and fold else f"{name}_link{k}"
            if child != edge.child:
                self._frame(child, oMj * jMk)
            z = replace(axis, xyz=np.array([0.0, 0.0, 1.0]))
            origin = parent_M_j * jMk * (offset if last and fold else pin.SE3.Identity())
            self._joint(name if n == 1 else f"{name}_{k}", kind, parent, child, origin, z)
            parent, parent_M_j = child, jMk.inverse()
        if not fold:
            self._joint(f"{name}_offset", "fixed", parent, edge.child, offset)

    def add_closure(self, joint: Joint, ctype: str) -> None:
        """Frames ``<joint>_a`` (on the parent link) and ``_b`` (on the child) and the closure."""
        if joint.axes:
            oMk = joint.oMj * pin.SE3(_z_along(joint.axes[0].xyz), np.zeros(3))
        elif joint.type == "ball":  # no axis: the model's axes (a planar loop's plane is one)
            oMk = pin.SE3(np.eye(3), joint.oMj.translation)
        else:
            oMk = joint.oMj
        for side, link in (("a", joint.parent), ("b", joint.child)):
            frame = f"{joint.name}_{side}"
            self._frame(frame, oMk)
            self._joint(f"{frame}_fixed", "fixed", link, frame, self.oM[link].inverse() * oMk)
        self.tail.append(
            ET.Element(
                "loop_closure",
                name=joint.name,
                type=ctype,
                frame_a=f"{joint.name}_a",
                frame_b=f"{joint.name}_b",
            )
        )

    def add_declarations(
        self, actuated: Sequence[str], measured_frame: str | None, ik_task: Sequence[str]
    ) -> None:
        """Transmissions of the actuated joints, the measured frame, the inverse-kinematics task
        (the model validates the task's names)."""
        for name in actuated:
            self.tail.append(transmission_element(name))
        if measured_frame is not None:
            if measured_frame not in self.link_names:
                raise UnknownNameError(
                    "link (measured frame)", measured_frame, sorted(self.link_names)
                )
            self.tail.append(ET.Element("measured_frame", link=measured_frame))
        if ik_task:
            self.tail.append(ET.Element("ik_task", components=" ".join(ik_task)))

    def text(self, notes: Sequence[str], version: tuple) -> str:
        """The URDF text, a comment with the notes first."""
        header = (
            f"Generated by prru_pin.sdf from {self.source} (SDF {'.'.join(map(str, version))}):"
        )
        return urdf_document(self.root, self.tail, header, notes)
