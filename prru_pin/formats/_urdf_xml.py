"""URDF elements that the converters and the reduction read and write: the ``<robot>`` root of a
text, a joint's ``<origin>``, a ``<transmission>``, and a converter's finished document."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..exceptions import UrdfError


def joint_origin(joint: ET.Element, source: str, origin: ET.Element | None = None) -> pin.SE3:
    """``parent_M_child`` of a URDF joint's ``<origin>`` (identity when absent), or of the
    ``origin`` element given for it (a published origin kept beside a held joint).

    Raises:
        UrdfError: an ``<origin>`` whose ``xyz`` or ``rpy`` is not 3 numbers.
    """
    origin = joint.find("origin") if origin is None else origin
    attrs = {} if origin is None else origin.attrib
    try:
        xyz = np.array([float(v) for v in attrs.get("xyz", "0 0 0").split()])
        rpy = np.array([float(v) for v in attrs.get("rpy", "0 0 0").split()])
    except ValueError as exc:
        raise UrdfError(source, f"joint {joint.get('name')!r}: bad <origin> {attrs}") from exc
    if xyz.shape != (3,) or rpy.shape != (3,):
        raise UrdfError(source, f"joint {joint.get('name')!r}: bad <origin> {attrs}")
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)


def parse_urdf(urdf_text: str, source: str) -> ET.Element:
    """The root ``<robot>`` element of URDF text.

    Raises:
        UrdfError: the text is not well-formed XML, or its root is not ``<robot>``.
    """
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as exc:
        raise UrdfError(source, f"not well-formed XML: {exc}") from None
    if root.tag != "robot":
        raise UrdfError(source, f"root element is <{root.tag}>; a URDF's is <robot>")
    return root


def transmission_element(joint: str) -> ET.Element:
    """A standard ``<transmission>`` declaring ``joint`` actuated (a simple transmission, one
    motor, reduction 1), as the converters write them."""
    trans = ET.Element("transmission", name=f"{joint}_transmission")
    ET.SubElement(trans, "type").text = "transmission_interface/SimpleTransmission"
    element = ET.SubElement(trans, "joint", name=joint)
    ET.SubElement(element, "hardwareInterface").text = "hardware_interface/PositionJointInterface"
    actuator = ET.SubElement(trans, "actuator", name=f"{joint}_motor")
    ET.SubElement(actuator, "mechanicalReduction").text = "1"
    return trans


def urdf_document(
    root: ET.Element, tail: Sequence[ET.Element], header: str, notes: Sequence[str]
) -> str:
    """The URDF text of a converter's tree: a comment (``header``, then one line per note) first,
    the declarations ``tail`` after the tree, indented as the converters write them."""
    lines = [header, *(f"- {note}" for note in notes)]
    comment = "\n  ".join(lines).replace("--", "- -")  # "--" may not appear in a comment
    root.insert(0, ET.Comment(" " + comment + " "))
    root.extend(tail)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


__all__ = ["joint_origin", "parse_urdf", "transmission_element", "urdf_document"]
