"""Reading SDF (SDFormat) robot descriptions: the subset robots use, written as prru_pin's URDF.

The PyPI Pinocchio wheel has no SDFormat parser, so :func:`sdf_to_urdf` reads the SDF text here
and writes a URDF that follows prru_pin's declarations (README, "Conventions"); load it with
:func:`prru_pin.loading.load_model_from_string`. SDF has no transmissions and no measured frame:
the caller names the actuated joints (``actuated=``; every other movable joint is passive) and the
measured frame.

What is read (SDF 1.4 and newer; anything else in the file, such as visuals, collisions, sensors
and plugins, is ignored; geometry is not converted):

- one ``<model>`` (child of ``<sdf>`` or of a ``<world>``; ``model_name`` picks one of several).
  Nested models, ``<include>`` and explicit ``<frame>`` elements are refused.
- ``<link>`` with ``<pose>``: relative to the model frame unless ``relative_to`` (SDF >= 1.7)
  names another link or joint. ``<inertial>`` (``<pose>`` in the link frame, ``<mass>``,
  ``<inertia>``) is carried over; a link without one gets SDF's default (1 kg, unit inertia).
- ``<joint>`` with ``<parent>``, ``<child>`` (``world``: the world frame, placed by the model's
  ``<pose>``), ``<pose>`` relative to the child link frame unless ``relative_to``, and ``<axis>``
  (``<axis2>`` for the two-axis types) whose ``<xyz>`` is in the joint frame, unless
  ``<use_parent_model_frame>`` (SDF 1.5-1.6) or ``expressed_in`` (SDF >= 1.7) says otherwise; in
  SDF 1.4 it is in the model frame (SDFormat's own 1.4 -> 1.5 conversion adds
  ``use_parent_model_frame``). ``<limit>`` ``lower``, ``upper``, ``effort``, ``velocity``.
  A ``<pose frame="...">`` naming a frame (SDF 1.5-1.6) is refused: libsdformat never gave it a
  meaning. Poses are ``x y z roll pitch yaw`` (or ``rotation_format="quat_xyzw"``, ``degrees``).

Joint types and what they become:

- ``revolute``, ``prismatic``: one URDF joint; ``continuous`` a revolute without limits (prru_pin
  holds one coordinate per joint, Pinocchio's continuous joint has two);
- ``fixed``: a fixed URDF joint;
- ``universal`` and ``revolute2``: two revolutes, ``<axis>`` then ``<axis2>``;
- ``ball`` in the tree: three intersecting revolutes about the joint frame's x, y and z axes
  (Pinocchio's spherical joint holds a quaternion, nq != nv, which prru_pin's solvers do not
  handle); they lose a direction where the middle one turns by 90 degrees. A rod between two
  balls (a body with exactly two joints, both point-like: a ball, or a loop joint closed by a
  closure that leaves rotations free) spins idly about the line of the two centres, which makes
  the closure Jacobian rank deficient: its tree ball is written as two revolutes (a U)
  perpendicular to that line instead, the first (on the parent's side) as near as can be to the
  axis of the joint that moves the parent body (a rod driven by a crank swings about the crank's
  axis: the U, singular when the rod lies along its first axis, then never nears that);
- ``gearbox``: a coupling between a rotor (its parent link) and an output (its child), both
  jointed to ``gearbox_reference_body``. Kinematics needs only the output: the gearbox is dropped
  and the rotor's joints to the reference body become fixed (the rotor's spin, the output's angle
  over the ratio, is not modelled). A gearbox named in ``locked`` is a fixed joint instead;
- ``screw`` is refused.

Joints named in ``locked`` become fixed (springs considered rigid); names are ``fnmatch``
patterns (``"right-*"``), each of which must match a joint. Every joint is 0 at the file's poses,
so the file's poses are the home, assembled by construction.

The spanning tree is built from the root link (``root_link``; default ``world`` when a joint
names it, else the model's canonical link: SDF's ``canonical_link`` or its first link), fixed
base, by breadth-first search over links; a link first reached by several joints at one depth
hangs from the earliest one in the file (list loop joints last, as Cassie's file does). Joints
named in ``closure_types`` are never tree joints: that is how to choose where a loop is cut. Every
other joint closes a loop and becomes a ``<loop_closure>`` between two fixed frames at the joint,
``<joint>_a`` on the parent link and ``<joint>_b`` on the child, their z axis along the joint's
(first) axis: a fixed joint is a ``6d`` closure, a revolute or continuous one ``revolute`` (the
origins and z axes coincide), a ball ``3d`` (the origins coincide). ``closure_types`` may give a
weaker closure than the joint's own (a ``3d`` for a revolute: the axis is then not enforced), and
the only one a two-axis joint has. A fixed loop joint between links that the tree already holds
rigidly together is redundant and dropped; a movable one there could never move and is refused.

Every SDF link keeps its SDF frame (the measured frame and the closures' frames are those). Each
movable joint is written in a frame at the joint whose z is its axis (the error model's
components of a revolute's placement then read "along / about the axis" as vz / wz, and a planar
loop's in-plane errors are whole components), followed by a fixed joint ``<joint>_offset`` to
the child link's own frame unless they coincide; a split joint's revolutes are ``<joint>_1`` ..
``_3`` with links ``<joint>_link1`` .. between them. A tree joint traversed against its SDF
direction (its SDF child is the tree parent) keeps its coordinate: its axes are negated. The
closure frames of a loop joint without an axis are parallel to the model frame for a ball (a
planar loop's plane is usually a plane of the model frame) and the joint frame for a fixed one.
Unlimited joints are written with SDF's own sentinel, +-1e16 (also for effort and velocity when
the file gives none). The URDF starts with a comment that lists what was done (root, cuts,
balls, rods, gearboxes, locks, dropped joints).
"""

from __future__ import annotations

import fnmatch
import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..closures import closure_class
from ..closures import closure_types as registered_closure_types
from ..exceptions import InvalidValueError, UnknownNameError, UrdfError
from .reduction import transmission_element

#: SDF's own "no limit" values (its defaults for ``<limit><lower>/<upper>``): also what is
#: written for effort and velocity when the file gives none (SDF's -1).
UNLIMITED = 1e16
#: Oldest SDF version read (1.4 is the oldest whose axis frame SDFormat still documents).
_OLDEST = (1, 4)
#: A quaternion (x y z w) whose norm is further than this from 1 is no rotation: refused (a file
#: writes 0.7071 for sqrt(1/2), off by 1e-5 in the norm).
_QUATERNION_TOL = 1e-3
#: A joint axis shorter than this is zero to rounding.
_MIN_AXIS = 1e-12
#: Two ball centres closer than this [m] are one point: no rod, no idle spin.
_MIN_ROD = 1e-9
#: A driving joint's axis this close to a rod's line (sine of their angle) is no U axis for it.
_MIN_PERPENDICULAR = 0.1
#: Joint types with the number of ``<axis>`` elements they read.
_AXES = {
    "revolute": 1,
    "continuous": 1,
    "prismatic": 1,
    "fixed": 0,
    "ball": 0,
    "universal": 2,
    "revolute2": 2,
    "gearbox": 2,
}
#: The closure a loop joint of each type becomes, then the weaker ones ``closure_types`` may give
#: instead (a closure that enforces less than the joint: never more).
_CLOSURES = {
    "fixed": ("6d", "revolute", "3d"),
    "revolute": ("revolute", "3d"),
    "continuous": ("revolute", "3d"),
    "ball": ("3d",),
}
_OVERRIDE_ONLY = {"universal": ("3d",), "revolute2": ("3d",)}
#: The world frame's name in ``<parent>`` / ``<child>``.
_WORLD = "world"


@dataclass(frozen=True)
class _Axis:
    """One joint axis: unit direction (3,) in the joint frame, limits [m or rad, N or N m, /s]."""

    xyz: np.ndarray
    lower: float = -UNLIMITED
    upper: float = UNLIMITED
    effort: float = UNLIMITED
    velocity: float = UNLIMITED

    @property
    def limited(self) -> bool:
        return -UNLIMITED < self.lower and self.upper < UNLIMITED


@dataclass(frozen=True)
class _Link:
    """A link: its frame in the model frame at home, its inertial (None: SDF's default)."""

    name: str
    oMl: pin.SE3
    inertial: tuple[float, pin.SE3, tuple[float, ...]] | None  # mass, lMinertial, ixx ixy ..
    frame_only: bool = False  # ``world``: a frame, no body


@dataclass(frozen=True)
class _Joint:
    """A joint: its frame in the model frame at home, axes in the joint frame."""

    name: str
    type: str
    parent: str
    child: str
    oMj: pin.SE3
    axes: tuple[_Axis, ...]
    order: int
    reference: str | None = None  # gearbox_reference_body

    @property
    def movable(self) -> bool:
        return self.type != "fixed"


@dataclass(frozen=True)
class _Edge:
    """A tree joint: ``joint`` hangs ``child`` from ``parent`` (reversed: against the SDF)."""

    joint: _Joint
    parent: str
    child: str
    reversed: bool
    axes: tuple[tuple[str, _Axis], ...]  # (URDF type, axis) of each primitive joint


def sdf_to_urdf(
    sdf: str | Path,
    *,
    model_name: str | None = None,
    root_link: str | None = None,
    actuated: Sequence[str] = (),
    measured_frame: str | None = None,
    locked: Sequence[str] = (),
    closure_types: Mapping[str, str] | None = None,
    ik_task: Sequence[str] = (),
) -> str:
    """URDF text with prru_pin's declarations for an SDF robot description.

    Args:
        sdf: an SDF file's path, or SDF text (a string starting with ``<``).
        model_name: the ``<model>`` to read when the file has several.
        root_link: the tree's root (fixed base); default ``world`` when a joint names it, else the
            model's canonical link.
        actuated: names of the actuated joints (one coordinate each, tree joints with finite
            limits), in the order of actuator vectors; every other movable joint is passive.
        measured_frame: link written as ``<measured_frame>`` (None: none is written).
        locked: joint names or ``fnmatch`` patterns of joints made fixed.
        closure_types: ``{joint: closure type}`` for joints that must close loops (they are kept
            out of the tree), with the closure they become.
        ik_task: pose components written as ``<ik_task>`` (none when empty), one per actuator.

    Returns:
        The URDF text.

    Raises:
        UrdfError: unreadable or malformed SDF, unsupported elements or joint types, a
            disconnected model, a loop joint no closure type fits, declarations that do not fit.
        UnknownNameError: a model, link or joint name (or a pattern) that the model does not have.
        InvalidValueError: a closure type that does not fit its joint; a single string given
            for a sequence of names.
    """
    for name, names in (("actuated", actuated), ("locked", locked), ("ik_task", ik_task)):
        if isinstance(names, str):  # a str is a Sequence[str] of its characters
            raise InvalidValueError(name, names, "a sequence of names, e.g. [name]")
    source, model_el, version = _read_model(sdf, model_name)
    links, joints = _parse_model(model_el, version, source)
    joints, notes = _lock(joints, locked, actuated, source)
    cuts = _forced_cuts(closure_types or {}, joints, source)
    root = _root(model_el, links, joints, root_link, source)
    edges, loops, dropped = _spanning_tree(links, joints, root, set(cuts), source)
    loop_types = _loop_types(loops, cuts, source)
    edges, rod_notes = _rods_as_universals(root, edges, loops, loop_types, joints)
    notes += [f"root link {root!r} (fixed base)", *_tree_notes(edges, loop_types, dropped)]
    _check_actuated(actuated, edges, loops, joints, source)
    robot = _Robot(str(model_el.get("name")), links, source)
    for edge in edges:
        robot.add_edge(edge)
    for joint in loops:
        robot.add_closure(joint, loop_types[joint.name])
    robot.add_declarations(actuated, measured_frame, ik_task)
    return robot.text(notes + rod_notes, version)


# ----------------------------------------------------------------------------------------------
# Reading


def _read_model(sdf: str | Path, model_name: str | None) -> tuple[str, ET.Element, tuple]:
    """(source, the ``<model>`` element, the SDF version) of a path or SDF text."""
    if isinstance(sdf, str) and sdf.lstrip().startswith("<"):
        source, text = "<string>", sdf
    else:
        path = Path(sdf)
        source = str(path)
        if not path.is_file():
            raise UrdfError(source, "no such file")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise UrdfError(source, f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    if root.tag != "sdf":
        hint = ": this is a URDF, load it with load_model" if root.tag == "robot" else ""
        raise UrdfError(source, f"root element is <{root.tag}>, expected <sdf>{hint}")
    version = _version(root.get("version"), source)
    models = root.findall("model") + root.findall("world/model")
    names = [str(m.get("name")) for m in models]
    if not models:
        raise UrdfError(source, "no <model> element (under <sdf> or <sdf><world>)")
    if model_name is None and len(models) > 1:
        raise UrdfError(source, f"{len(models)} models ({', '.join(names)}); give model_name")
    if model_name is not None and model_name not in names:
        raise UnknownNameError("model", model_name, names)
    model = models[0] if model_name is None else models[names.index(model_name)]
    for tag in ("model", "include", "frame"):
        if model.find(tag) is not None:
            raise UrdfError(
                source, f"model {model.get('name')!r} has a <{tag}>: not supported by prru_pin"
            )
    return source, model, version


def _version(text: str | None, source: str) -> tuple[int, ...]:
    try:
        version = tuple(int(v) for v in str(text).split("."))
    except ValueError:
        version = ()
    if len(version) < 2:
        raise UrdfError(source, f"<sdf version={text!r}>: expected a version such as '1.6'")
    if version < _OLDEST:
        raise UrdfError(source, f"SDF version {text}: prru_pin reads SDF 1.4 and newer")
    return version


def _floats(text: str | None, n: int, what: str, source: str) -> list[float]:
    try:
        values = [float(v) for v in (text or "").split()]
    except ValueError:
        values = []
    if len(values) != n:
        raise UrdfError(source, f"{what}: {text!r} is not {n} number{'s' if n > 1 else ''}")
    if not all(map(math.isfinite, values)):
        raise UrdfError(source, f"{what}: {text!r} is not finite (NaN or inf)")
    return values


def _scalar(el: ET.Element, tag: str, default: float, what: str, source: str) -> float:
    child = el.find(tag)
    return default if child is None else _floats(child.text, 1, f"{what} <{tag}>", source)[0]


def _pose(el: ET.Element | None, what: str, source: str) -> tuple[pin.SE3, str | None]:
    """The placement of a ``<pose>`` element and the frame it is relative to (None: default)."""
    if el is None:
        return pin.SE3.Identity(), None
    if el.get("frame"):
        raise UrdfError(
            source,
            f"{what} <pose frame={el.get('frame')!r}>: the SDF 1.5-1.6 frame attribute has no "
            "defined meaning (libsdformat ignored it); write SDF 1.7 relative_to",
        )
    quaternion = el.get("rotation_format", "euler_rpy") == "quat_xyzw"
    values = _floats(el.text, 7 if quaternion else 6, f"{what} <pose>", source)
    if quaternion:
        q = np.array(values[3:])
        if abs(np.linalg.norm(q) - 1.0) > _QUATERNION_TOL:
            raise UrdfError(source, f"{what} <pose>: quaternion {values[3:]} is not unit")
        rotation = pin.Quaternion(q[3], *q[:3]).normalized().matrix()
    else:
        degrees = (el.get("degrees") or "").lower() in ("1", "true")
        rpy = np.radians(values[3:]) if degrees else values[3:]
        rotation = pin.rpy.rpyToMatrix(*rpy)
    return pin.SE3(rotation, np.array(values[:3])), el.get("relative_to") or None


def _inertial(link: ET.Element, source: str):
    """(mass [kg], lMinertial, (ixx, ixy, ixz, iyy, iyz, izz) [kg m^2]) or None."""
    el = link.find("inertial")
    if el is None:
        return None
    what = f"link {link.get('name')!r} <inertial>"
    lMi, relative = _pose(el.find("pose"), what, source)
    if relative:
        raise UrdfError(source, f"{what} <pose relative_to>: an inertial is in its link frame")
    inertia = el.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    defaults = (1.0, 0.0, 0.0, 1.0, 0.0, 1.0)
    values = tuple(
        d if inertia is None else _scalar(inertia, k, d, what, source)
        for k, d in zip(keys, defaults, strict=True)
    )
    return _scalar(el, "mass", 1.0, what, source), lMi, values


def _true(el: ET.Element | None) -> bool:
    """An SDF boolean element (``1`` or ``true``); False when absent."""
    return el is not None and (el.text or "").strip().lower() in ("1", "true")


def _axis(el: ET.Element, tag: str, version: tuple, frames, what: str, source: str) -> _Axis:
    """One ``<axis>`` / ``<axis2>``: its direction in the joint frame and its limits."""
    axis = el.find(tag)
    what = f"{what} <{tag}>"
    if axis is None:
        xyz_el, xyz = None, [0.0, 0.0, 1.0]  # SDF's default axis
    else:
        xyz_el = axis.find("xyz")
        xyz = [0.0, 0.0, 1.0] if xyz_el is None else _floats(xyz_el.text, 3, what, source)
    if math.hypot(*xyz) < _MIN_AXIS:
        raise UrdfError(source, f"{what} <xyz> {xyz} has zero length")
    direction = np.array(xyz) / math.hypot(*xyz)
    expressed = None if xyz_el is None else xyz_el.get("expressed_in")
    flag = None if axis is None else axis.find("use_parent_model_frame")
    if expressed is None and (version < (1, 5) or _true(flag)):
        expressed = "__model__"
    if expressed is not None:  # to the joint frame
        direction = (
            frames(el.get("name"), joint=True).rotation.T @ frames(expressed).rotation @ direction
        )
    limit = None if axis is None else axis.find("limit")
    if limit is None or el.get("type") == "continuous":
        return _Axis(direction)
    lower = _scalar(limit, "lower", -UNLIMITED, what, source)
    upper = _scalar(limit, "upper", UNLIMITED, what, source)
    if lower > upper:
        raise UrdfError(source, f"{what} <limit>: lower {lower} is above upper {upper}")
    effort = _scalar(limit, "effort", -1.0, what, source)
    velocity = _scalar(limit, "velocity", -1.0, what, source)
    return _Axis(
        direction,
        lower,
        upper,
        effort if effort >= 0 else UNLIMITED,
        velocity if velocity >= 0 else UNLIMITED,
    )


def _parse_model(model: ET.Element, version: tuple, source: str):
    """({name: _Link}, {name: _Joint}) in file order, poses resolved to the model frame."""
    link_els = {str(el.get("name")): el for el in model.findall("link")}
    joint_els = {str(el.get("name")): el for el in model.findall("joint")}
    if len(link_els) != len(model.findall("link")) or len(joint_els) != len(model.findall("joint")):
        raise UrdfError(source, "two links (or two joints) share a name")
    if not link_els:
        raise UrdfError(source, f"model {model.get('name')!r} has no <link>")
    frames = _FrameResolver(model, link_els, joint_els, source)
    links = {
        name: _Link(name, frames(name), _inertial(el, source)) for name, el in link_els.items()
    }
    joints = {}
    for order, (name, el) in enumerate(joint_els.items()):
        what = f"joint {name!r}"
        jtype = str(el.get("type"))
        if jtype not in _AXES:
            raise UrdfError(
                source, f"{what} has type {jtype!r}; supported: {', '.join(sorted(_AXES))}"
            )
        ends = []
        for key in ("parent", "child"):
            end = (el.findtext(key) or "").strip()
            if end not in links and end != _WORLD:
                raise UrdfError(
                    source, f"{what}: {key} {end!r} is not a link; links: {', '.join(links)}"
                )
            ends.append(end)
        if ends[0] == ends[1]:
            raise UrdfError(source, f"{what} joins link {ends[0]!r} to itself")
        tags = ("axis", "axis2")[: _AXES[jtype]]
        axes = tuple(_axis(el, tag, version, frames, what, source) for tag in tags)
        reference = (el.findtext("gearbox_reference_body") or "").strip() or None
        oMj = frames(name, joint=True)
        joints[name] = _Joint(name, jtype, ends[0], ends[1], oMj, axes, order, reference)
    if any(_WORLD in (j.parent, j.child) for j in joints.values()):
        links[_WORLD] = _Link(_WORLD, frames(_WORLD), None, frame_only=True)
    return links, joints


class _FrameResolver:
    """Placements of links and joints (and ``world``) in the model frame, resolved on demand."""

    def __init__(self, model: ET.Element, links: dict, joints: dict, source: str):
        self.links, self.joints, self.source = links, joints, source
        model_pose, _ = _pose(model.find("pose"), f"model {model.get('name')!r}", source)
        self.done: dict[tuple[str, bool], pin.SE3] = {(_WORLD, False): model_pose.inverse()}
        self.busy: list[str] = []

    def __call__(self, name: str | None, joint: bool = False) -> pin.SE3:
        name = str(name)
        if name == "__model__":
            return pin.SE3.Identity()
        if not joint and name not in self.links and name in self.joints:
            joint = True  # relative_to a joint's name
        key = (name, joint)
        if key in self.done:
            return self.done[key]
        table = self.joints if joint else self.links
        if name not in table:
            valid = [*self.links, *self.joints, "__model__"]
            raise UnknownNameError("frame (relative_to / expressed_in)", name, valid)
        if name in self.busy:
            raise UrdfError(self.source, f"poses relative to each other in a cycle: {self.busy}")
        self.busy.append(name)
        el = table[name]
        kind = "joint" if joint else "link"
        raw, relative = _pose(el.find("pose"), f"{kind} {name!r}", self.source)
        if relative is None and joint:
            relative = (el.findtext("child") or "").strip()
        base = pin.SE3.Identity() if relative is None else self(relative)
        self.busy.pop()
        self.done[key] = base * raw
        return self.done[key]


# ----------------------------------------------------------------------------------------------
# Locks, gearboxes, cuts, root


def _lock(joints: dict, locked: Sequence[str], actuated: Sequence[str], source: str):
    """The joints with locked ones fixed and gearboxes resolved; notes of what was done."""
    names = list(joints)
    targets: list[str] = []
    for pattern in locked:
        matched = fnmatch.filter(names, pattern)
        if not matched:
            raise UnknownNameError("joint (locked)", pattern, names)
        targets += [n for n in matched if n not in targets]
    both = [n for n in targets if n in actuated]
    if both:
        raise UrdfError(source, f"joints {both} are both locked and actuated")
    out = {n: replace(j, type="fixed", axes=()) if n in targets else j for n, j in joints.items()}
    notes = [f"locked (fixed): {', '.join(targets)}"] if targets else []
    for gear in [j for j in out.values() if j.type == "gearbox"]:
        if gear.reference is None:
            raise UrdfError(source, f"gearbox {gear.name!r} has no <gearbox_reference_body>")
        rotor_joints = [
            j.name
            for j in out.values()
            if j.type != "gearbox" and {j.parent, j.child} == {gear.parent, gear.reference}
        ]
        for name in rotor_joints:
            out[name] = replace(out[name], type="fixed", axes=())
        del out[gear.name]
        notes.append(
            f"gearbox {gear.name!r} dropped; rotor {gear.parent!r} fixed to "
            f"{gear.reference!r} (joints made fixed: {', '.join(rotor_joints) or 'none'})"
        )
    return out, notes


def _forced_cuts(requested: Mapping[str, str], joints: dict, source: str) -> dict[str, str]:
    """The ``closure_types`` overrides, checked against the joints and the registered types."""
    for name, ctype in requested.items():
        if name not in joints:
            raise UnknownNameError("joint (closure_types)", name, list(joints))
        if ctype not in registered_closure_types():
            raise UnknownNameError("closure type", ctype, registered_closure_types())
        jtype = joints[name].type
        allowed = _CLOSURES.get(jtype, ()) + _OVERRIDE_ONLY.get(jtype, ())
        if ctype not in allowed:
            raise InvalidValueError(
                f"closure type of joint {name!r} ({jtype})",
                ctype,
                f"one of {', '.join(allowed)} (a closure enforces at most what the joint does)"
                if allowed
                else f"none: a {jtype} joint cannot close a loop; lock it or cut another joint",
            )
    return dict(requested)


def _root(model: ET.Element, links: dict, joints: dict, root_link: str | None, source: str) -> str:
    if root_link is not None:
        if root_link not in links:
            raise UnknownNameError("link (root)", root_link, list(links))
        return root_link
    if _WORLD in links:
        return _WORLD
    canonical = model.get("canonical_link")
    if canonical:
        if canonical not in links:
            raise UnknownNameError("link (canonical_link)", canonical, list(links))
        return canonical
    return next(iter(links))


# ----------------------------------------------------------------------------------------------
# The spanning tree


def _primitives(joint: _Joint) -> tuple[tuple[str, _Axis], ...]:
    """(URDF type, axis) of the one-coordinate joints an SDF joint becomes, SDF direction."""
    if joint.type == "ball":
        return tuple(("revolute", _Axis(e)) for e in np.eye(3))
    kind = "prismatic" if joint.type == "prismatic" else "revolute"
    return tuple((kind, axis) for axis in joint.axes)


def _edge(joint: _Joint, parent: str) -> _Edge:
    """The tree edge of ``joint`` entered from ``parent``: reversed joints negate their axes."""
    prims = _primitives(joint)
    if parent == joint.parent:
        return _Edge(joint, joint.parent, joint.child, False, prims)
    flipped = tuple((k, replace(a, xyz=-a.xyz)) for k, a in reversed(prims))
    return _Edge(joint, joint.child, joint.parent, True, flipped)


def _spanning_tree(links: dict, joints: dict, root: str, cuts: set[str], source: str):
    """(tree edges in BFS order, loop joints, dropped redundant fixed joints)."""
    incident: dict[str, list[_Joint]] = {name: [] for name in links}
    for j in joints.values():
        incident[j.parent].append(j)
        incident[j.child].append(j)
    reached, edges = {root}, []
    frontier = [root]
    while frontier:
        best: dict[str, tuple[_Joint, str]] = {}
        for link in frontier:
            for j in incident[link]:
                other = j.child if j.parent == link else j.parent
                if j.name in cuts or other in reached:
                    continue
                if other not in best or j.order < best[other][0].order:
                    best[other] = (j, link)
        new = sorted(best, key=lambda n: best[n][0].order)
        edges += [_edge(best[n][0], best[n][1]) for n in new]
        reached.update(new)
        frontier = new
    missing = [n for n in links if n not in reached]
    if missing:
        raise UrdfError(source, f"links not connected to the root {root!r}: {', '.join(missing)}")
    tree = {e.joint.name for e in edges}
    cluster = _rigid_clusters(root, edges)
    loops, dropped = [], []
    for j in joints.values():
        if j.name in tree:
            continue
        if cluster[j.parent] != cluster[j.child]:
            loops.append(j)
        elif not j.movable:
            dropped.append(j.name)
        else:
            raise UrdfError(
                source,
                f"joint {j.name!r} ({j.type}) joins links {j.parent!r} and {j.child!r}, which "
                "fixed or locked joints already hold together: it can never move; lock it too",
            )
    return edges, loops, dropped


def _rigid_clusters(root: str, edges: Sequence[_Edge]) -> dict[str, int]:
    """Each link's rigid cluster (links joined in the tree by fixed joints only)."""
    cluster = {root: 0}
    for k, e in enumerate(edges, start=1):
        cluster[e.child] = cluster[e.parent] if not e.joint.movable else k
    return cluster


def _loop_types(loops: Sequence[_Joint], cuts: Mapping[str, str], source: str) -> dict[str, str]:
    types = {}
    for j in loops:
        choices = _CLOSURES.get(j.type)
        if j.name not in cuts and not choices:
            options = ", ".join(_OVERRIDE_ONLY.get(j.type, ())) or "none"
            raise UrdfError(
                source,
                f"joint {j.name!r} ({j.type}) closes a loop, and no closure type is that joint "
                f"(weaker ones for it: {options}): give closure_types={{{j.name!r}: TYPE}}, "
                "lock it, or root the tree so that another joint closes the loop",
            )
        ctype = cuts.get(j.name) or (choices or ("",))[0]
        if ctype not in registered_closure_types():
            raise UrdfError(
                source,
                f"joint {j.name!r} closes a loop as a {ctype!r} closure, which is not registered "
                f"(registered: {', '.join(registered_closure_types())})",
            )
        types[j.name] = ctype
    return types


def _rotation_free(ctype: str) -> bool:
    """A closure type whose residual sees no rotation of frame_b: a point closure."""
    return not set(closure_class(ctype).anchor_components) & {3, 4, 5}


def _rods_as_universals(root: str, edges, loops, loop_types, joints):
    """Tree balls that hang a rod between two point-like joints, written as two revolutes."""
    cluster = _rigid_clusters(root, edges)
    tree = {e.joint.name for e in edges}
    point_like = {j.name for j in joints.values() if j.type == "ball" and j.name in tree}
    point_like |= {j.name for j in loops if _rotation_free(loop_types[j.name])}
    out, notes = [], []
    for e in edges:
        if e.joint.type != "ball":
            out.append(e)
            continue
        body = cluster[e.child]
        ends = [
            j
            for j in joints.values()
            if (j.movable or j in loops)
            and (cluster.get(j.parent) == body) != (cluster.get(j.child) == body)
        ]
        if len(ends) != 2 or not all(j.name in point_like for j in ends):
            out.append(e)
            continue
        other = ends[0] if ends[1] is e.joint else ends[1]
        line = other.oMj.translation - e.joint.oMj.translation
        if np.linalg.norm(line) < _MIN_ROD:
            out.append(e)
            continue
        u = e.joint.oMj.rotation.T @ line / np.linalg.norm(line)  # in the joint frame
        first = _universal_axis(e, u, edges, cluster)
        prims = (("revolute", _Axis(first)), ("revolute", _Axis(np.cross(u, first))))
        out.append(replace(e, axes=prims))
        notes.append(
            f"rod {e.child!r} between {e.joint.name!r} and {other.name!r}: its tree ball is two "
            "revolutes perpendicular to the line of the centres (the spin about it is idle)"
        )
    return out, notes


def _universal_axis(ball: _Edge, u: np.ndarray, edges, cluster) -> np.ndarray:
    """(3,) the first (parent-side) axis of a rod's U, in the ball's joint frame: perpendicular
    to the rod ``u``, as near as can be to the axis of the joint that moves the ball's parent
    body (a rod driven by a crank swings about the crank's axis: the U then never nears its
    singularity, the rod along the first axis), else to the joint frame's axis most perpendicular
    to the rod."""
    for d in edges:
        if d.joint.movable and cluster[d.child] == cluster[ball.parent]:  # the driving joint
            axis = ball.joint.oMj.rotation.T @ d.joint.oMj.rotation @ d.axes[-1][1].xyz
            first = axis - (axis @ u) * u
            if np.linalg.norm(first) > _MIN_PERPENDICULAR:
                return first / np.linalg.norm(first)
    # the frame axis least along u: |u_k| <= 1/sqrt(3), so its perpendicular part is >= 0.8
    axis = np.eye(3)[int(np.argmin(np.abs(u)))]
    first = axis - (axis @ u) * u
    return first / np.linalg.norm(first)


def _tree_notes(edges: Sequence[_Edge], loop_types: Mapping[str, str], dropped) -> list[str]:
    notes = []
    balls = [e.joint.name for e in edges if e.joint.type == "ball" and len(e.axes) == 3]
    if balls:
        notes.append(f"tree balls as three revolutes about the joint frame's x, y, z: {balls}")
    reversed_ = [e.joint.name for e in edges if e.reversed and e.joint.movable]
    if reversed_:
        notes.append(f"tree joints against their SDF direction (axes negated): {reversed_}")
    for name, ctype in loop_types.items():
        notes.append(f"loop joint {name!r} -> <loop_closure type={ctype!r}>")
    if dropped:
        notes.append(f"redundant fixed joints dropped (the tree holds their links): {dropped}")
    return notes


def _check_actuated(actuated, edges, loops, joints, source: str) -> None:
    one_dof = {e.joint.name: e for e in edges if len(e.axes) == 1 and e.joint.movable}
    for name in actuated:
        if name not in joints:
            raise UnknownNameError("joint (actuated)", name, list(one_dof))
        if any(j.name == name for j in loops):
            raise UrdfError(
                source,
                f"actuated joint {name!r} closes a loop (closures are passive); root the tree so "
                "that another joint closes it",
            )
        if name not in one_dof:
            raise UrdfError(
                source,
                f"actuated joint {name!r} ({joints[name].type}) is not a one-coordinate tree "
                f"joint; those are: {', '.join(one_dof)}",
            )
        if not one_dof[name].axes[0][1].limited:
            raise UrdfError(
                source,
                f"actuated joint {name!r} has no finite <limit> lower/upper: the actuator range is "
                "what forward kinematics, inverse kinematics and the studies sample",
            )
    if len(set(actuated)) != len(actuated):
        raise UrdfError(source, f"actuated joints named twice: {list(actuated)}")


# ----------------------------------------------------------------------------------------------
# Writing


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


class _Robot:
    """The URDF under construction; every SDF link keeps its SDF frame."""

    def __init__(self, name: str, links: Mapping[str, _Link], source: str):
        self.source = source
        self.root = ET.Element("robot", name=name)
        self.link_names: set[str] = set()
        self.joint_names: set[str] = set()
        self.oM: dict[str, pin.SE3] = {}
        self.tail: list[ET.Element] = []  # declarations, written after the tree
        for link in links.values():
            self._link(link)

    def _link(self, link: _Link) -> None:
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
        self._link(_Link(name, oMl, None, frame_only=True))

    def _joint(
        self,
        name: str,
        jtype: str,
        parent: str,
        child: str,
        origin: pin.SE3,
        axis: _Axis | None = None,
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

    def add_edge(self, edge: _Edge) -> None:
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
        fold = bool(np.abs(offset.homogeneous - np.eye(4)).max() < _MIN_AXIS)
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

    def add_closure(self, joint: _Joint, ctype: str) -> None:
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
        lines = [
            f"Generated by prru_pin.sdf from {self.source} (SDF {'.'.join(map(str, version))}):"
        ]
        lines += [f"- {note}" for note in notes]
        comment = "\n  ".join(lines).replace("--", "- -")  # "--" may not appear in a comment
        self.root.insert(0, ET.Comment(" " + comment + " "))
        self.root.extend(self.tail)
        ET.indent(self.root, space="  ")
        return ET.tostring(self.root, encoding="unicode") + "\n"


__all__ = ["UNLIMITED", "sdf_to_urdf"]
