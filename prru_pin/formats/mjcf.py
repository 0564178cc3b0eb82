"""MuJoCo (MJCF) models: their equality constraints, and the whole model written as prru_pin's URDF.

MuJoCo writes a loop closure as an ``<equality>`` constraint. A ``connect`` pulls two points
together and a ``weld`` aligns two frames (MuJoCo's XML reference, ``doc/XMLreference.rst``,
sections ``equality/connect`` and ``equality/weld``). Those are the ``3d`` and ``6d`` closures of
:mod:`prru_pin.closures`.

:func:`site_equalities` reads the constraints given by two sites (``site1``, ``site2``): the form
onshape-to-robot exports beside its URDF, where the sites are the URDF's ``closing_`` frames
(:mod:`prru_pin.onshape` types the loops with them).

:func:`mjcf_to_urdf` reads a whole MJCF model through Pinocchio's own parser
(``pinocchio.buildModelFromMJCF``: the tree, joint types, axes, ranges in the compiler's angle
unit, poses in every MJCF rotation form, inertias) and writes it as a URDF with prru_pin's
declarations (README, "Conventions"); :func:`prru_pin.loading.load_model` does so for a file
whose root element is ``<mujoco>``, whatever its suffix:

- every body is a link (``world``: the world body, the URDF's root); every named site is a link
  on a fixed joint ``<site>_fixed`` to its body (a site can be the measured frame); a body
  without joint hangs from its parent on a fixed joint ``<body>_fixed``;
- a ``hinge`` is a revolute joint (``continuous`` without ``range``), a ``slide`` a prismatic
  one (limits +-1e16 without ``range``), with the MJCF name (unnamed: ``<body>_joint<k>``),
  axis and range. A joint whose ``pos`` is off its body's origin is written at that point, to a
  link ``<joint>_link``, then a fixed joint ``<joint>_offset`` to the body. A body with several
  joints becomes nested bodies ``<body>_<joint>``, one joint each, the body innermost with its
  last (MuJoCo applies a body's joints in file order, each in the body's frame: the same motion),
  listed in the URDF's first comment. Each joint's link carries the inertia of what the joint
  moves rigidly (Pinocchio's merge of the bodies' ``<inertial>``);
- ``ball`` and ``free`` joints (and ``<freejoint/>``) are refused, with the joint's name: a ball
  or a floating base holds a quaternion (nq != nv), which prru_pin's solvers do not handle (a
  ball is not split into revolutes: write three hinges in the MJCF). A joint ``ref`` other than
  0 is refused too;
- each ``connect`` and ``weld`` is a ``<loop_closure>`` (``3d`` / ``6d``) named as in the file,
  else ``connect<k>`` / ``weld<k>`` (``k``: its 1-based position among the file's connect and
  weld elements), between two fixed frames ``<name>_a`` and ``<name>_b``: the two sites, or, given
  by bodies (``body2`` absent: the world), ``anchor`` in body1 and where that point lies in body2
  at the file's pose (connect), or ``anchor`` in body2 and, in body1, ``relpose`` (its position
  is the point body1 holds, its rotation body2's orientation; MuJoCo 4.2's ``efc_pos``
  confirms), else where body2's anchor frame lies at the file's pose (weld). ``joint``,
  ``tendon`` and ``flex`` equalities close no loop: listed in the comment, not modelled (the
  Robotiq 2F-85's coupling of its two drivers: two actuators here);
- every actuator with ``joint=`` (``motor``, ``position``, ``general``, ...), in file order, makes
  its joint actuated (a ``<transmission>``); one with ``tendon=`` naming a ``<fixed>`` tendon makes
  each of the tendon's joints actuated; other actuators (site, body) are listed in the comment.
  Geometry, contacts, sensors and solver settings are not read.

What Pinocchio 4.1's parser gets wrong, which is read from the XML here instead (each checked
against MuJoCo 4.2's kinematics, ``tests/test_mjcf.py``): it reads only the first ``<body>`` of
``<worldbody>`` and drops that body's own pose (``MjcfGraph::parseGraph`` and ``fillModel`` in
``src/parsers/mjcf/mjcf-graph.cpp``): the world body's bodies are put inside one body ``world``
at the origin before parsing; it reads a joint's ``pos`` from the element only, never from a
default class (``MjcfJoint::fill``): every joint's attributes (``type pos axis range limited
ref``) are resolved from the classes here (``class``, else the nearest ``childclass``, else the
top-level default) and written on the element; it places a site of a body without joint at the
body's pose relative to its parent instead of in its joint's frame: each site is given to it as a
body without joint; it reads a short number list past its end (``range="0.5"``): each pose,
axis and range is checked here; and its connect and weld constraints
(``buildModelAndConstraintsFromMJCF``) put body1's anchor in the joint's frame instead of the
body's (wrong wherever a joint ``pos`` is not 0: the 2F-85's follower), keep one of two
equalities with the same ``name + body1 + site1 + body2 + site2`` (two unnamed connects between
two bodies: a hinge), and carry no names: the equalities are read from the XML here, with the
bodies' placements from Pinocchio's model. ``<include>``, ``<frame>`` and ``<replicate>`` are
refused.
"""

from __future__ import annotations

import re
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..closures import Closure3D, Closure6D
from ..exceptions import UrdfError
from .reduction import transmission_element

#: The MJCF equality elements that hold two sites together.
SITE_EQUALITY_KINDS = ("connect", "weld")
#: The URDF root link: MuJoCo's world body (an equality naming ``world`` attaches to it).
ROOT_LINK = "world"
#: Written for a limit the MJCF does not give (SDF's sentinel, as :mod:`prru_pin.sdf` writes).
_UNLIMITED = 1e16
#: A joint frame this close to its body's frame [m, rad] is the body's frame (no offset link).
_SAME_FRAME = 1e-12
#: The joint attributes resolved from default classes (the ones Pinocchio reads).
_JOINT_ATTRIBUTES = ("type", "pos", "axis", "range", "limited", "ref")
#: A body's pose attributes (MJCF accepts one rotation form).
_POSE_ATTRIBUTES = ("pos", "quat", "axisangle", "xyaxes", "zaxis", "euler")
#: How many numbers each attribute holds (Pinocchio 4.1 reads a short list past its end).
_SIZES = {
    **{"pos": 3, "axis": 3, "range": 2},
    **{"quat": 4, "axisangle": 4, "xyaxes": 6, "zaxis": 3, "euler": 3},
}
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
#: The root element's start, after the XML declaration and comments are skipped.
_MJCF_ROOT = re.compile(r"<mujoco[\s>/]")


@dataclass(frozen=True)
class SiteEquality:
    """One ``<connect>`` or ``<weld>`` between two sites.

    Attributes:
        kind: ``"connect"`` (the sites' origins coincide) or ``"weld"`` (their frames coincide).
        site1, site2: the site names, as written.
        name: the element's ``name`` attribute, or None.
    """

    kind: str
    site1: str
    site2: str
    name: str | None = None

    @property
    def sites(self) -> frozenset[str]:
        """The two sites, unordered."""
        return frozenset((self.site1, self.site2))


def _parse(xml: str, source: str) -> ET.Element:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise UrdfError(source, f"MJCF is not well-formed XML: {exc}") from None
    if root.tag != "mujoco":
        raise UrdfError(source, f"root element is <{root.tag}>; an MJCF model's is <mujoco>")
    return root


def site_equalities(xml: str, *, source: str = "<string>") -> tuple[SiteEquality, ...]:
    """The ``connect`` and ``weld`` constraints between sites of an MJCF model, in file order.

    Args:
        xml: the MJCF text (root ``<mujoco>``); ``<include>`` files are not followed.
        source: a description of the text for error messages (its file name).

    Returns:
        One :class:`SiteEquality` per ``<connect>`` or ``<weld>`` with ``site1`` and ``site2``,
        from every ``<equality>`` block (one given by bodies names no site: skipped).

    Raises:
        UrdfError: the text is not XML, its root is not ``<mujoco>``, or a constraint names only
            one site.
    """
    found = []
    for el in _equalities(_parse(xml, source)):
        sites = (el.get("site1"), el.get("site2"))
        if sites == (None, None):
            continue  # given by bodies: it names no site
        site1, site2 = sites
        if site1 is None or site2 is None:
            raise UrdfError(
                source,
                f"<{el.tag} {_attributes(el)}> names one site; MuJoCo needs site1 and site2",
            )
        found.append(SiteEquality(el.tag, site1, site2, el.get("name")))
    return tuple(found)


def _equalities(root: ET.Element) -> list[ET.Element]:
    """The ``connect`` and ``weld`` elements of every ``<equality>`` block, in file order."""
    return [
        el for block in root.findall("equality") for el in block if el.tag in SITE_EQUALITY_KINDS
    ]


def _attributes(el: ET.Element) -> str:
    return " ".join(f'{key}="{value}"' for key, value in el.attrib.items())


def is_mjcf(path: str | Path) -> bool:
    """Whether a file's root element is ``<mujoco>`` (after an XML declaration and comments).

    Args:
        path: the file (any suffix: MJCF and URDF files are both ``.xml`` at times).

    Returns:
        False for a missing or unreadable file too (the caller reports those).
    """
    try:
        head = Path(path).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    # skipped by find, not by a regex: a lazy pattern over every comment of a long file
    # backtracks without end when the root is not <mujoco>
    pos = 0
    while True:
        pos = len(head) - len(head[pos:].lstrip())
        for start, end in (("<?", "?>"), ("<!--", "-->")):
            if head.startswith(start, pos):
                close = head.find(end, pos + len(start))
                if close < 0:
                    return False
                pos = close + len(end)
                break
        else:
            return _MJCF_ROOT.match(head, pos) is not None


def mjcf_to_urdf(path: str | Path) -> str:
    """An MJCF model as URDF text with prru_pin's declarations (see the module documentation).

    Args:
        path: the MJCF file (root ``<mujoco>``).

    Returns:
        The URDF text: links, joints, ``<loop_closure>`` and ``<transmission>`` elements, a first
        comment listing what was converted and what was left out. Load it with
        :func:`prru_pin.loading.load_model_from_string`; no ``<measured_frame>`` is written (name
        a body or a site as the measured frame).

    Raises:
        UrdfError: the file is missing, not XML, not MJCF, uses a ball or free joint,
            ``<include>``, ``<frame>`` or ``<replicate>``, or Pinocchio's parser refuses it.
    """
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UrdfError(source, f"cannot read the MJCF: {exc}") from None
    root = _parse(text, source)
    original = ET.fromstring(text)  # the file as written: actuators, tendons, equality names
    equalities = _equality_list(original, source)
    notes = _prepare(root, source)
    model = _pinocchio_model(root, source)
    urdf = _Urdf(root.get("model") or Path(path).stem, model, source)
    urdf.add_tree()
    for equality in equalities:
        urdf.add_closure(equality)
    actuated, actuator_notes = _actuated(original)
    urdf.add_transmissions(actuated)
    return urdf.text([*notes, *actuator_notes, *_unmodelled_equalities(original)])


# ----------------------------------------------------------------------------------------------
# The text given to Pinocchio


def _prepare(root: ET.Element, source: str) -> list[str]:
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
            _floats(el, key, "", _SIZES[key], source)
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
            if not any(_floats(joint, "axis", "0 0 1", 3, source)):
                raise UrdfError(source, f"joint {attrs['name']!r} has a zero axis")
            if _floats(joint, "ref", "0", 1, source) != (0.0,):  # MuJoCo's qpos0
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


def _pinocchio_model(root: ET.Element, source: str) -> pin.Model:
    """Pinocchio's model of the (rewritten) MJCF text."""
    with tempfile.TemporaryDirectory(prefix="prru-pin-mjcf-") as folder:
        path = Path(folder) / "model.xml"
        path.write_text(ET.tostring(root, encoding="unicode"), encoding="utf-8")
        try:
            return pin.buildModelFromMJCF(str(path))
        except Exception as exc:  # Pinocchio raises ValueError, RuntimeError, ptree errors
            reason = " ".join(str(exc).split())
            raise UrdfError(source, f"Pinocchio's MJCF parser failed: {reason}") from exc


@dataclass(frozen=True)
class _Equality:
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


def _equality_list(original: ET.Element, source: str) -> list[_Equality]:
    """The connects and welds of the file, in file order."""
    found = []
    for k, el in enumerate(_equalities(original), start=1):
        name = el.get("name") or f"{el.tag}{k}"
        site1, site2 = el.get("site1"), el.get("site2")
        if site1 is not None and site2 is not None:
            found.append(_Equality(name, el.tag, sites=(site1, site2)))
            continue
        body1 = el.get("body1")
        if body1 is None:
            raise UrdfError(
                source,
                f"<{el.tag} {_attributes(el)}> names one site or no body1; MuJoCo needs site1 "
                "and site2, or body1 (and body2, default the world)",
            )
        anchor = _floats(el, "anchor", "0 0 0", 3, source)
        relpose = None
        if el.get("relpose") is not None:
            pose = _floats(el, "relpose", "", 7, source)
            if any(pose[3:]):  # a zero quaternion: MuJoCo's "the file's pose"
                quaternion = pin.Quaternion(pose[3], pose[4], pose[5], pose[6]).normalized()
                relpose = pin.SE3(quaternion.matrix(), np.array(pose[:3]))
        bodies = (body1, el.get("body2", ROOT_LINK))
        found.append(_Equality(name, el.tag, bodies=bodies, anchor=anchor, relpose=relpose))
    return found


def _floats(el: ET.Element, key: str, default: str, count: int, source: str) -> tuple[float, ...]:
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


def _unmodelled_equalities(original: ET.Element) -> list[str]:
    kept = [
        f"<{el.tag} {_attributes(el)}>"
        for block in original.findall("equality")
        for el in block
        if el.tag not in SITE_EQUALITY_KINDS
    ]
    return [f"equalities that close no loop, not modelled: {kept}"] if kept else []


def _actuated(original: ET.Element) -> tuple[list[str], list[str]]:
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


# ----------------------------------------------------------------------------------------------
# Writing


def _numbers(*values: float) -> str:
    return " ".join(repr(float(v) + 0.0) for v in values)  # shortest exact; + 0.0: no "-0"


def _origin(parent: ET.Element, aMb: pin.SE3) -> None:
    rpy = pin.rpy.matrixToRpy(aMb.rotation)
    ET.SubElement(parent, "origin", xyz=_numbers(*aMb.translation), rpy=_numbers(*rpy))


def _limit(value: float) -> float:
    return float(np.clip(value, -_UNLIMITED, _UNLIMITED))


class _Urdf:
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

    def add_closure(self, equality: _Equality) -> None:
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
        lines = [f"Generated by prru_pin.mjcf from {self.source} (Pinocchio's MJCF parser):"]
        lines += [f"- {note}" for note in notes]
        comment = "\n  ".join(lines).replace("--", "- -")  # "--" may not appear in a comment
        self.root.insert(0, ET.Comment(" " + comment + " "))
        self.root.extend(self.tail)
        ET.indent(self.root, space="  ")
        return ET.tostring(self.root, encoding="unicode") + "\n"


__all__ = [
    "ROOT_LINK",
    "SITE_EQUALITY_KINDS",
    "SiteEquality",
    "is_mjcf",
    "mjcf_to_urdf",
    "site_equalities",
]
