"""An MJCF file read and prepared for Pinocchio's parser: default classes resolved onto the joints,
bodies with several joints split, sites as bodies, the world body's bodies wrapped in one.

Part of :mod:`prru_pin.formats.mjcf` (its module docstring says what Pinocchio's parser gets
wrong and is read here instead).
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import pinocchio as pin

from ..exceptions import UrdfError

#: The MJCF equality elements that hold two sites together.
SITE_EQUALITY_KINDS = ("connect", "weld")
#: The URDF root link: MuJoCo's world body (an equality naming ``world`` attaches to it).
ROOT_LINK = "world"


#: The joint attributes resolved from default classes (the ones Pinocchio reads).
_JOINT_ATTRIBUTES = ("type", "pos", "axis", "range", "limited", "ref")
#: A body's pose attributes (MJCF accepts one rotation form).
_POSE_ATTRIBUTES = ("pos", "quat", "axisangle", "xyaxes", "zaxis", "euler")
#: How many numbers each attribute holds (Pinocchio 4.1 reads a short list past its end).
_SIZES = {
    **{"pos": 3, "axis": 3, "range": 2},
    **{"quat": 4, "axisangle": 4, "xyaxes": 6, "zaxis": 3, "euler": 3},
}


def parse_mjcf(xml: str, source: str) -> ET.Element:
    """The root element of an MJCF text (``<mujoco>``), or a :class:`UrdfError`."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise UrdfError(source, f"MJCF is not well-formed XML: {exc}") from None
    if root.tag != "mujoco":
        raise UrdfError(source, f"root element is <{root.tag}>; an MJCF model's is <mujoco>")
    return root


def equality_elements(root: ET.Element) -> list[ET.Element]:
    """The ``connect`` and ``weld`` elements of every ``<equality>`` block, in file order."""
    return [
        el for block in root.findall("equality") for el in block if el.tag in SITE_EQUALITY_KINDS
    ]


def attributes(el: ET.Element) -> str:
    """An element's attributes as they are written in XML, for the messages."""
    return " ".join(f'{key}="{value}"' for key, value in el.attrib.items())


def prepare(root: ET.Element, source: str) -> list[str]:
    """Rewrite the MJCF tree in place for Pinocchio's parser; returns notes for the comment."""
    for tag in ("include", "frame", "replicate"):
        if root.find(f".//{tag}") is not None:
            raise UrdfError(
                source, f"<{tag}> is not read; expand it first (MuJoCo's mj_saveLastXML)"
            )
    worldbody = root.find("worldbody")
    if worldbody is None or worldbody.find("body") is None:
        raise UrdfError(source, "no <worldbody> with a <body>: nothing moves")
    root.attrib.setdefault("model", "mjcf")  # Pinocchio refuses a model without a name
    compiler = root.find("compiler")
    if compiler is not None:
        compiler.set("autolimits", "true")  # "limited" is resolved on each joint below
    _resolve_joints(worldbody, _classes(root, "joint", _JOINT_ATTRIBUTES), source)
    notes = _split_bodies(worldbody)
    _sites_as_bodies(worldbody, _classes(root, "site", _POSE_ATTRIBUTES), source)
    for el in [*worldbody.iter("body"), *worldbody.iter("joint")]:
        for key in set(el.attrib) & set(_SIZES):
            floats(el, key, "", _SIZES[key], source)
    _wrap_world(worldbody)
    for block in root.findall("equality"):
        root.remove(block)  # read here (_equality_list): Pinocchio 4.1 misplaces anchors
    return notes


def _classes(root: ET.Element, tag: str, keys: Sequence[str]) -> dict[str, dict[str, str]]:
    """The ``keys`` attributes of element ``tag`` in every default class, inherited from the
    enclosing classes (class ``main``: the top-level ``<default>``)."""
    classes: dict[str, dict[str, str]] = {}

    def visit(default: ET.Element, inherited: dict[str, str]) -> None:
        el = default.find(tag)
        own = {
            **inherited,
            **{k: v for k, v in (el.attrib if el is not None else {}).items() if k in keys},
        }
        classes[default.get("class", "main")] = own
        for child in default.findall("default"):
            visit(child, own)

    for default in root.findall("default"):
        visit(default, {})
    return classes


def _active_class(
    el: ET.Element, childclass: str, classes: dict[str, dict[str, str]], source: str
) -> str:
    """The class an element takes its defaults from: its own, else the nearest childclass."""
    cls = el.attrib.pop("class", childclass)
    if cls not in classes and cls != "main":
        raise UrdfError(source, f"class {cls!r} is not defined; classes: {sorted(classes)}")
    return cls


def _resolve_joints(worldbody: ET.Element, classes: dict[str, dict[str, str]], source: str) -> None:
    """Write every joint's class attributes on the element; refuse ball and free joints."""

    def visit(body: ET.Element, childclass: str) -> None:
        childclass = body.get("childclass", childclass)
        joints = body.findall("joint")
        for k, joint in enumerate(joints):
            cls = _active_class(joint, childclass, classes, source)
            attrs = {**classes.get(cls, {}), **joint.attrib}
            attrs.setdefault("name", f"{body.get('name')}_joint{k + 1}")
            kind = attrs.get("type", "hinge")
            if kind not in ("hinge", "slide"):
                raise UrdfError(source, _refusal(attrs["name"], kind))
            if attrs.pop("limited", "auto") == "false":
                attrs.pop("range", None)
            joint.attrib.clear()
            joint.attrib.update(attrs)
            if not any(floats(joint, "axis", "0 0 1", 3, source)):
                raise UrdfError(source, f"joint {attrs['name']!r} has a zero axis")
            if floats(joint, "ref", "0", 1, source) != (0.0,):  # MuJoCo's qpos0
                raise UrdfError(source, f"joint {attrs['name']!r}: ref={attrs['ref']!r}; 0 only")
        free = body.find("freejoint")
        if free is not None:
            raise UrdfError(source, _refusal(free.get("name", f"{body.get('name')}'s"), "free"))
        for child in body.findall("body"):
            visit(child, childclass)

    for k, body in enumerate(worldbody.iter("body"), start=1):
        body.attrib.setdefault("name", f"body{k}")
    for body in worldbody.findall("body"):
        visit(body, "main")


def _refusal(joint: str, kind: str) -> str:
    return (
        f"joint {joint!r} is a {kind} joint; prru_pin reads hinge and slide joints only (a {kind} "
        "joint holds a quaternion): replace it with hinges or weld it"
    )


def _split_bodies(worldbody: ET.Element) -> list[str]:
    """Give each body of several joints one body per joint: nested bodies at the body's pose, the
    body itself innermost with its last joint (MuJoCo applies a body's joints in file order, each
    about its axis in the body's frame: the same motion)."""
    notes = []
    for parent in list(worldbody.iter()):
        for index, body in enumerate(list(parent)):
            joints = body.findall("joint") if body.tag == "body" else []
            if len(joints) < 2:
                continue
            name = body.get("name")
            outer = [ET.Element("body", name=f"{name}_{j.get('name')}") for j in joints[:-1]]
            for key in _POSE_ATTRIBUTES:
                if key in body.attrib:
                    outer[0].set(key, body.attrib.pop(key))
            for wrapper, joint in zip(outer, joints[:-1], strict=True):
                body.remove(joint)
                wrapper.append(joint)
            for wrapper, inner in zip(outer, [*outer[1:], body], strict=True):
                wrapper.append(inner)
            parent.remove(body)
            parent.insert(index, outer[0])
            names = [w.get("name") for w in outer]
            notes.append(f"body {name!r} has {len(joints)} joints: nested bodies {names} added")
    return notes


def _sites_as_bodies(
    worldbody: ET.Element, classes: dict[str, dict[str, str]], source: str
) -> None:
    """Each named site becomes a body without joint at its pose (Pinocchio 4.1 places a site of a
    body without joint at the body's pose relative to its parent, not in the joint's frame);
    unnamed sites, which nothing can name, are dropped."""

    def visit(parent: ET.Element, childclass: str) -> None:
        childclass = parent.get("childclass", childclass)
        for index, el in enumerate(list(parent)):
            if el.tag == "body":
                visit(el, childclass)
            if el.tag != "site":
                continue
            parent.remove(el)
            name = el.get("name")
            if name is None:
                continue
            cls = _active_class(el, childclass, classes, source)
            pose = {k: v for k, v in el.attrib.items() if k in _POSE_ATTRIBUTES}
            inherited = classes.get(cls, {})
            if set(pose) - {"pos"}:  # the element's rotation replaces the class's
                inherited = {k: v for k, v in inherited.items() if k == "pos"}
            parent.insert(index, ET.Element("body", {"name": name, **inherited, **pose}))

    visit(worldbody, "main")


def _wrap_world(worldbody: ET.Element) -> None:
    """Put the world body's bodies in one body at the origin: Pinocchio reads the first body
    only, and drops its pose."""
    world = ET.Element("body", name=ROOT_LINK)
    for el in list(worldbody):
        if el.tag == "body":
            worldbody.remove(el)
            world.append(el)
    worldbody.insert(0, world)


def pinocchio_model(root: ET.Element, source: str) -> pin.Model:
    """Pinocchio's model of the (rewritten) MJCF text."""
    with tempfile.TemporaryDirectory(prefix="prru-pin-mjcf-") as folder:
        path = Path(folder) / "model.xml"
        path.write_text(ET.tostring(root, encoding="unicode"), encoding="utf-8")
        try:
            return pin.buildModelFromMJCF(str(path))
        except Exception as exc:  # Pinocchio raises ValueError, RuntimeError, ptree errors
            reason = " ".join(str(exc).split())
            raise UrdfError(source, f"Pinocchio's MJCF parser failed: {reason}") from exc


def floats(el: ET.Element, key: str, default: str, count: int, source: str) -> tuple[float, ...]:
    """The ``count`` numbers of attribute ``key`` (``default`` when absent), checked."""
    try:
        values = tuple(float(v) for v in el.get(key, default).split())
    except ValueError:
        values = ()
    if len(values) != count:
        raise UrdfError(
            source,
            f"<{el.tag} name={el.get('name')!r} {key}={el.get(key)!r}>: expected {count} numbers",
        )
    return values
