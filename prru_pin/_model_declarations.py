"""prru_pin's declarations read against the tree Pinocchio builds from a URDF: the supported
joints, the actuated joints (``<transmission>``), the loop closures (``<loop_closure>``), the
measured frame (``<measured_frame>``, a calibrated file's ``<link>_calibrated``) and the
inverse-kinematics task (``<ik_task>``); :func:`prru_pin.model.build_model` joins them.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from .closures import closure_class, closure_types
from .conventions import POSE_COMPONENTS
from .exceptions import InvalidValueError, UrdfError

#: Pinocchio joint models with one coordinate that prru_pin handles, by their shortname prefix.
_SUPPORTED_JOINTS = {"JointModelR": "revolute", "JointModelP": "prismatic"}


def joint_model_kind(jmodel) -> str:
    """``"revolute"`` or ``"prismatic"``: the kind of a Pinocchio joint model prru_pin handles."""
    short = jmodel.shortname()
    for prefix, kind in _SUPPORTED_JOINTS.items():
        if short.startswith(prefix) and jmodel.nq == 1 and jmodel.nv == 1:
            return kind
    raise InvalidValueError("joint type", short, "revolute or prismatic joints (one coordinate)")


def joint_model_axis(jmodel) -> np.ndarray:
    """Unit axis of a 1-dof joint in its local frame, read from its motion subspace."""
    motion = np.asarray(jmodel.createData().S).reshape(6, -1)[:, 0]  # linear then angular
    axis = motion[:3] if joint_model_kind(jmodel) == "prismatic" else motion[3:]
    return axis / np.linalg.norm(axis)


def build_tree(xml: str, root: ET.Element, source: str) -> pin.Model:
    """The Pinocchio tree of the URDF, every movable joint a supported one."""
    try:
        model = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(source, f"Pinocchio could not build the model: {exc}") from exc
    # URDF types of the robot's joints (direct children only: <transmission> also holds <joint>)
    urdf_types = {j.get("name"): j.get("type") for j in root.findall("joint")}
    for name in list(model.names)[1:]:
        try:
            joint_model_kind(model.joints[model.getJointId(name)])
        except InvalidValueError as exc:
            raise UrdfError(
                source,
                f"joint {name!r} has URDF type {urdf_types.get(name)!r}: {exc} (load it with "
                "prru_pin.load_model, which makes continuous joints revolute and holds floating "
                "and planar ones)",
            ) from exc
    return model


def transmission_joints(root: ET.Element, movable: list[str], source: str) -> list[str]:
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


def loop_closures(root: ET.Element, model: pin.Model, links: set[str], source: str) -> list:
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


def measured_frame_element(root: ET.Element, source: str) -> ET.Element | None:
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


#: Suffix of the link :func:`prru_pin.formats.urdf.urdf_string` adds for a measured frame moved off
#: its link (on the fixed joint ``<link>_calibrated_joint``).
CALIBRATED_SUFFIX = "_calibrated"


def calibrated_link_name(link: str) -> str:
    """The link a calibrated URDF adds for ``link``'s measured frame moved off it."""
    return f"{link}{CALIBRATED_SUFFIX}"


def is_calibrated_link(root: ET.Element, link: str) -> bool:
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


def ik_task_components(
    root: ET.Element, n_actuated: int, source: str, held: bool
) -> tuple[str, ...]:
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
