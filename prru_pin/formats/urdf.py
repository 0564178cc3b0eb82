"""URDF export of a nominal or calibrated model.

URDF export: the model's URDF text is the template; every ``<joint>``'s ``<origin>`` is rewritten
from the Pinocchio model (so a calibrated model is exported with its identified geometry), every
other element (limits, axes, transmissions, ``<loop_closure>``, ``<measured_frame>``, comments) is
kept.

The writer writes atomically (a temporary file in the target folder, then ``os.replace``) and
refuses to overwrite an existing file unless ``force=True``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..exceptions import UrdfError
from ..model import ClosedLoopModel, calibrated_link_name
from ._files import atomic_write, format_float
from .reduction import (
    joint_origin,
    published_origin,
    reapply_held,
    restore_published,
    template_origin,
)

# A link's Pinocchio frame that is offset from its parent joint by more than this [m, rad] cannot
# be written: in a URDF, a link's frame is its parent joint's frame.
_FRAME_TOL = 1e-14
# The exported URDF must rebuild the model's placements to this [m, rad] (repr precision gives
# about 1e-16; rpy near pitch = +-pi/2 loses some digits).
_EXPORT_TOL = 1e-9


def _parse_template(xml: str, source: str) -> tuple[list[str], ET.Element]:
    """Parse URDF text keeping comments: (comments before the root, root element)."""
    builder = ET.TreeBuilder(insert_comments=True)
    parser = ET.XMLPullParser(events=("start", "comment"), _parser=ET.XMLParser(target=builder))
    prolog: list[str] = []
    root: ET.Element | None = None
    try:
        parser.feed(xml)
        for event, element in parser.read_events():  # type: ignore[misc]  # typeshed: 2-tuples
            if not isinstance(element, ET.Element):  # start and comment events give elements
                continue
            if event == "start" and root is None:
                root = element
            elif event == "comment" and root is None:
                prolog.append(element.text or "")
        parser.close()
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    if root is None or root.tag != "robot":
        raise UrdfError(source, "the URDF template has no <robot> root element")
    return prolog, root


def _body_frame(model: pin.Model, link: str | None, joint: str, source: str) -> pin.Frame:
    if link is None or not model.existFrame(link, pin.FrameType.BODY):
        raise UrdfError(
            source, f"joint {joint!r} names link {link!r}, which is not a link of the model"
        )
    return model.frames[model.getFrameId(link, pin.FrameType.BODY)]


def _set_origin(element: ET.Element, parent_M_child: pin.SE3) -> None:
    origin = element.find("origin")
    if origin is None:
        origin = ET.SubElement(element, "origin")
    rpy = pin.rpy.matrixToRpy(parent_M_child.rotation)
    origin.set("rpy", " ".join(format_float(v) for v in rpy))
    origin.set("xyz", " ".join(format_float(v) for v in parent_M_child.translation))


def _joint_origins(
    clm: ClosedLoopModel, root: ET.Element
) -> tuple[dict[str, pin.SE3], pin.SE3 | None]:
    """``parent_M_child`` of every URDF joint of the (reduced) template, from the Pinocchio
    model; and ``link_M_measured``, the measured frame's offset from its link when that link is a
    movable joint's child and the model moves the frame off it (None otherwise)."""
    model, source = clm.model, clm.source
    origins: dict[str, pin.SE3] = {}
    link_M_measured = _measured_offset(clm, root)
    children: set[str] = set()
    movable = []
    for element in root.findall("joint"):  # direct children: <transmission> has <joint> too
        name, jtype = str(element.get("name")), element.get("type")
        parent_el, child_el = element.find("parent"), element.find("child")
        parent = None if parent_el is None else parent_el.get("link")
        child = None if child_el is None else child_el.get("link")
        children.add(str(child))
        parent_frame = _body_frame(model, parent, name, source)
        child_frame = _body_frame(model, child, name, source)
        # the measured link's own frame is its joint's; the model's placement is the measured one
        moved_off = link_M_measured is not None and parent == clm.measured_frame
        j_M_parent = pin.SE3.Identity() if moved_off else parent_frame.placement
        if jtype == "fixed":
            # Pinocchio merged the fixed joint: both links are frames of one supporting joint
            if parent_frame.parentJoint != child_frame.parentJoint:
                raise UrdfError(
                    source,
                    f"fixed joint {name!r}: links {parent!r} and {child!r} hang from different "
                    "Pinocchio joints; the model was not built from this URDF",
                )
            origins[name] = j_M_parent.actInv(child_frame.placement)
            continue
        if not model.existJointName(name):
            raise UrdfError(
                source,
                f"URDF joint {name!r} ({jtype}) is not a joint of the Pinocchio model; "
                f"its joints: {', '.join(list(model.names)[1:])}",
            )
        jid = model.getJointId(name)
        movable.append(name)
        if model.parents[jid] != parent_frame.parentJoint:
            raise UrdfError(
                source,
                f"joint {name!r}: its parent link {parent!r} is not on its Pinocchio "
                "parent joint; the model was not built from this URDF",
            )
        offset = np.max(np.abs(child_frame.placement.homogeneous - np.eye(4)))
        moved = link_M_measured is not None and child == clm.measured_frame
        if child_frame.parentJoint != jid or (offset > _FRAME_TOL and not moved):
            raise UrdfError(
                source,
                f"link {child!r} is offset from its parent joint {name!r} (by up to {offset:.3g} "
                "in its placement) in the Pinocchio model; a URDF link frame is its parent "
                "joint's frame, so this model cannot be exported (perturb the joint placement "
                "instead of the link's frame)",
            )
        # Pinocchio: jointPlacements[J] = j_M_parent * origin_J
        origins[name] = j_M_parent.actInv(model.jointPlacements[jid])
    missing = sorted(set(list(model.names)[1:]) - set(movable))
    if missing:
        raise UrdfError(
            source,
            f"Pinocchio joints {', '.join(missing)} have no movable <joint> in the URDF "
            "template; the model was not built from it",
        )
    for link in root.findall("link"):
        name = str(link.get("name"))
        if name in children:
            continue
        frame = _body_frame(model, name, "(root)", source)
        offset = np.max(np.abs(frame.placement.homogeneous - np.eye(4)))
        if frame.parentJoint != 0 or offset > _FRAME_TOL:
            raise UrdfError(
                source,
                f"root link {name!r} is moved from the world origin (by up to "
                f"{offset:.3g}) in the Pinocchio model; a URDF cannot express that",
            )
    return origins, link_M_measured


def _measured_offset(clm: ClosedLoopModel, root: ET.Element) -> pin.SE3 | None:
    """``link_M_measured`` when the measured link is a movable joint's child in ``root`` and the
    model moves the measured frame off that joint's frame (None otherwise)."""
    frame = clm.model.frames[clm.measured_frame_id]
    for element in root.findall("joint"):
        child = element.find("child")
        if child is None or child.get("link") != clm.measured_frame:
            continue
        offset = np.max(np.abs(frame.placement.homogeneous - np.eye(4)))
        if element.get("type") != "fixed" and offset > _FRAME_TOL:
            return frame.placement
    return None


def _check_export(clm: ClosedLoopModel, xml: str, renamed: Mapping[str, str]) -> None:
    """Rebuild the model from the exported text, its held joints held again, and compare every
    placement with ``clm.model``; ``renamed`` maps a link of the model to the exported link that
    carries its frame (a calibrated measured frame)."""
    model = clm.model
    try:
        rebuilt = pin.buildModelFromXML(reapply_held(xml, clm.held_joints, source=clm.source))
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(clm.source, f"the exported URDF does not load in Pinocchio: {exc}") from exc
    worst, what = 0.0, ""
    for jid in range(1, model.njoints):
        other = rebuilt.getJointId(model.names[jid])
        diff = np.max(
            np.abs(
                model.jointPlacements[jid].homogeneous - rebuilt.jointPlacements[other].homogeneous
            )
        )
        if diff > worst:
            worst, what = diff, f"joint {model.names[jid]!r}"
    for frame in model.frames:
        if frame.type != pin.FrameType.BODY:
            continue
        name = renamed.get(frame.name, frame.name)
        other = rebuilt.frames[rebuilt.getFrameId(name, pin.FrameType.BODY)]
        same_joint = model.names[frame.parentJoint] == rebuilt.names[other.parentJoint]
        diff = np.max(np.abs(frame.placement.homogeneous - other.placement.homogeneous))
        if not same_joint or diff > worst:
            worst, what = (math.inf if not same_joint else diff), f"link {frame.name!r}"
    if worst > _EXPORT_TOL:
        raise UrdfError(
            clm.source,
            f"the exported URDF rebuilds {what} with an error of {worst:.3g} "
            f"(tolerance {_EXPORT_TOL:g})",
        )


def _comment_text(text: str) -> str:
    # "--" may not appear inside an XML comment
    return text.replace("--", "- -")


def urdf_string(clm: ClosedLoopModel) -> str:
    """The URDF text of a (nominal or calibrated) model.

    ``clm.urdf_xml`` is the template: every ``<joint>``'s ``<origin xyz rpy>`` is rewritten so the
    URDF describes ``clm.model`` (joint placements and link frames, e.g. after
    :meth:`ErrorModel.apply`), to 17 significant digits; everything else is kept. It is the
    published file: the joints the model held (:attr:`ClosedLoopModel.held_joints`) get back
    their type, their origin (at the held value), ``<mimic>`` and transmissions, continuous
    joints their type and limits, and dropped closures return (:mod:`prru_pin.formats.reduction`).
    A measured frame moved off its link, when that link is a movable joint's child (a URDF link
    frame is its parent joint's frame), becomes a new link ``<link>_calibrated`` on a fixed joint
    ``<link>_calibrated_joint``, declared as the measured frame. The measured frame is declared
    with ``<measured_frame>`` when it differs from the template's.

    Args:
        clm: the model.

    Returns:
        The URDF text, with a comment saying prru_pin wrote it and whether it is calibrated
        (some origin differs from the template's by more than 1e-12 m or rad).

    Raises:
        UrdfError: ``clm.model`` has a link frame that a URDF cannot express (a link other than
            the measured frame offset from its parent joint, a moved root link), or was not built
            from ``clm.urdf_xml``.
    """
    from .._version import __version__

    prolog, root = _parse_template(clm.urdf_xml, clm.source)
    origins, link_M_measured = _joint_origins(clm, root)
    changed = []
    for element in root.findall("joint"):
        name = str(element.get("name"))
        template_M = joint_origin(element, clm.source, template_origin(element))
        origins[name] = published_origin(element, origins[name])
        if not template_M.isApprox(origins[name], 1e-12):
            changed.append(name)
        _set_origin(element, origins[name])
    restore_published(root)

    measured, renamed = clm.measured_frame, {}
    if link_M_measured is not None:
        measured = _calibrated_measured_link(root, clm, link_M_measured)
        renamed = {clm.measured_frame: measured}
    declared = root.find("measured_frame")
    declared_link = "platform" if declared is None else declared.get("link")
    if declared_link != measured:
        if declared is None:
            declared = ET.SubElement(root, "measured_frame")
        declared.set("link", measured)

    if changed or renamed:
        state = (
            f"calibrated model: {len(changed)} of {len(origins)} joint origins differ from the "
            f"template {clm.source}"
        )
        if renamed:
            state += (
                f"; the measured frame, moved off link {clm.measured_frame!r}, is the added link "
                f"{measured!r} (fixed joint {measured + '_joint'!r})"
            )
    else:
        state = f"nominal model: joint origins as in the template {clm.source}"
    header = [
        f" Written by prru_pin {__version__}: {state}. Joint origins are computed from the "
        "Pinocchio model (repr precision); every other element is the template's. ",
    ]
    if prolog:
        header.append(" The template's leading comments follow. ")
    comments = "\n".join(f"<!--{_comment_text(c)}-->" for c in header + prolog)
    text = f'<?xml version="1.0" ?>\n{comments}\n{ET.tostring(root, encoding="unicode")}\n'
    _check_export(clm, text, renamed)
    return text


def _calibrated_measured_link(
    root: ET.Element, clm: ClosedLoopModel, link_M_measured: pin.SE3
) -> str:
    """Add the link ``<measured>_calibrated`` on a fixed joint at ``link_M_measured`` from the
    measured link; returns its name."""
    name = calibrated_link_name(clm.measured_frame)
    taken = {str(el.get("name")) for el in root if el.tag in ("link", "joint")}
    if name in taken or f"{name}_joint" in taken:
        raise UrdfError(
            clm.source,
            f"the calibrated measured frame would be link {name!r} on joint {name + '_joint'!r}, "
            "but the template already has that name; rename it",
        )
    link = ET.Element("link", {"name": name})
    joint = ET.Element("joint", {"name": f"{name}_joint", "type": "fixed"})
    ET.SubElement(joint, "parent", {"link": clm.measured_frame})
    ET.SubElement(joint, "child", {"link": name})
    _set_origin(joint, link_M_measured)
    # beside the measured link's own element, so the file reads in tree order
    index = next(
        (
            k
            for k, el in enumerate(root)
            if el.tag == "link" and el.get("name") == clm.measured_frame
        ),
        len(root) - 1,
    )
    root.insert(index + 1, joint)
    root.insert(index + 1, link)
    return name


def write_urdf(clm: ClosedLoopModel, path: str | Path, *, force: bool = False) -> Path:
    """Write the URDF of a (nominal or calibrated) model; see :func:`urdf_string`.

    Args:
        clm: the model.
        path: the output file; its folder must exist.
        force: overwrite an existing file.

    Returns:
        The path written.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        UrdfError: the model cannot be expressed as a URDF (see :func:`urdf_string`).
        InvalidValueError: a path that cannot be written.
    """
    return atomic_write(path, urdf_string(clm), force)
