"""SDF elements read: the model, its links, joints, axes, poses and inertials.

Part of :mod:`prru_pin.formats.sdf` (its module docstring describes what is read).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..exceptions import UnknownNameError, UrdfError

#: SDF's own "no limit" values (its defaults for ``<limit><lower>/<upper>``): also what is
#: written for effort and velocity when the file gives none (SDF's -1).
UNLIMITED = 1e16
#: Oldest SDF version read (1.4 is the oldest whose axis frame SDFormat still documents).
_OLDEST = (1, 4)
#: A quaternion (x y z w) whose norm is further than this from 1 is no rotation: refused (a file
#: writes 0.7071 for sqrt(1/2), off by 1e-5 in the norm).
_QUATERNION_TOL = 1e-3
#: A joint axis shorter than this is zero to rounding.
MIN_AXIS = 1e-12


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


#: The world frame's name in ``<parent>`` / ``<child>``.
WORLD = "world"


@dataclass(frozen=True)
class Axis:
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
class Link:
    """A link: its frame in the model frame at home, its inertial (None: SDF's default)."""

    name: str
    oMl: pin.SE3
    inertial: tuple[float, pin.SE3, tuple[float, ...]] | None  # mass, lMinertial, ixx ixy ..
    frame_only: bool = False  # ``world``: a frame, no body


@dataclass(frozen=True)
class Joint:
    """A joint: its frame in the model frame at home, axes in the joint frame."""

    name: str
    type: str
    parent: str
    child: str
    oMj: pin.SE3
    axes: tuple[Axis, ...]
    order: int
    reference: str | None = None  # gearbox_reference_body

    @property
    def movable(self) -> bool:
        return self.type != "fixed"


@dataclass(frozen=True)
class Edge:
    """A tree joint: ``joint`` hangs ``child`` from ``parent`` (reversed: against the SDF)."""

    joint: Joint
    parent: str
    child: str
    reversed: bool
    axes: tuple[tuple[str, Axis], ...]  # (URDF type, axis) of each primitive joint


def read_model(sdf: str | Path, model_name: str | None) -> tuple[str, ET.Element, tuple]:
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


def _axis(el: ET.Element, tag: str, version: tuple, frames, what: str, source: str) -> Axis:
    """One ``<axis>`` / ``<axis2>``: its direction in the joint frame and its limits."""
    axis = el.find(tag)
    what = f"{what} <{tag}>"
    if axis is None:
        xyz_el, xyz = None, [0.0, 0.0, 1.0]  # SDF's default axis
    else:
        xyz_el = axis.find("xyz")
        xyz = [0.0, 0.0, 1.0] if xyz_el is None else _floats(xyz_el.text, 3, what, source)
    if math.hypot(*xyz) < MIN_AXIS:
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
        return Axis(direction)
    lower = _scalar(limit, "lower", -UNLIMITED, what, source)
    upper = _scalar(limit, "upper", UNLIMITED, what, source)
    if lower > upper:
        raise UrdfError(source, f"{what} <limit>: lower {lower} is above upper {upper}")
    effort = _scalar(limit, "effort", -1.0, what, source)
    velocity = _scalar(limit, "velocity", -1.0, what, source)
    return Axis(
        direction,
        lower,
        upper,
        effort if effort >= 0 else UNLIMITED,
        velocity if velocity >= 0 else UNLIMITED,
    )


def parse_model(model: ET.Element, version: tuple, source: str):
    """({name: _Link}, {name: _Joint}) in file order, poses resolved to the model frame."""
    link_els = {str(el.get("name")): el for el in model.findall("link")}
    joint_els = {str(el.get("name")): el for el in model.findall("joint")}
    if len(link_els) != len(model.findall("link")) or len(joint_els) != len(model.findall("joint")):
        raise UrdfError(source, "two links (or two joints) share a name")
    if not link_els:
        raise UrdfError(source, f"model {model.get('name')!r} has no <link>")
    frames = _FrameResolver(model, link_els, joint_els, source)
    links = {name: Link(name, frames(name), _inertial(el, source)) for name, el in link_els.items()}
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
            if end not in links and end != WORLD:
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
        joints[name] = Joint(name, jtype, ends[0], ends[1], oMj, axes, order, reference)
    if any(WORLD in (j.parent, j.child) for j in joints.values()):
        links[WORLD] = Link(WORLD, frames(WORLD), None, frame_only=True)
    return links, joints


class _FrameResolver:
    """Placements of links and joints (and ``world``) in the model frame, resolved on demand."""

    def __init__(self, model: ET.Element, links: dict, joints: dict, source: str):
        self.links, self.joints, self.source = links, joints, source
        model_pose, _ = _pose(model.find("pose"), f"model {model.get('name')!r}", source)
        self.done: dict[tuple[str, bool], pin.SE3] = {(WORLD, False): model_pose.inverse()}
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
