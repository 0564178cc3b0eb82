"""The URDF document checked before Pinocchio reads it: well-formed XML with a ``<robot>`` root,
unique names, joints that make one tree, finite numbers within bounds.

urdfdom refuses these only with lines on stderr and a generic error (or drops the joint), so
:func:`prru_pin.model.build_model` checks the text first and names the element at fault.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter

from .exceptions import UrdfError

#: A movable joint's ``<axis xyz>`` shorter than this is zero to rounding: Pinocchio normalises the
#: axis, and a zero one becomes NaN (and one below ~1e-154 too: its squared norm underflows).
_MIN_AXIS_NORM = 1e-12
#: Numeric attributes of URDF elements that prru_pin checks before Pinocchio parses them (urdfdom
#: refuses bad ones only with lines on stderr and a generic error): attribute -> count.
_VECTOR = 3
_LIMIT_ATTRIBUTES = ("lower", "upper", "effort", "velocity")
#: Largest ``|x|``, ``|y|`` or ``|z|`` [m] of an ``<origin xyz>``: no robot has a joint or a body
#: 100 m from the frame it is given in, so more is a file in other units (millimetres, most
#: likely) or a corrupt number (1e300: the loops cannot be closed at home). The bound of a measured
#: coordinate too (:data:`prru_pin.formats.measurements.PLAUSIBLE_RANGE`).
MAX_ORIGIN = 100.0


def parse_root(xml: str, source: str) -> ET.Element:
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise UrdfError(source, f"malformed XML: {exc}") from exc
    if root.tag != "robot":
        raise UrdfError(source, f"root element is <{root.tag}>, expected <robot>")
    _check_tree(root, source)
    _check_joint_numbers(root, source)
    _check_link_origins(root, source)
    return root


def _numbers(el: ET.Element, attr: str, what: str, source: str, n: int) -> list[float] | None:
    """The ``n`` finite numbers of an attribute (None when it is absent)."""
    text = el.get(attr)
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != n:
        count = "a number" if n == 1 else f"{n} numbers"
        raise UrdfError(source, f"{what}: {attr}={text!r} is not {count}")
    if not all(map(math.isfinite, values)):
        raise UrdfError(source, f"{what}: {attr}={text!r} is not finite (NaN or inf)")
    return values


def _check_joint_numbers(root: ET.Element, source: str) -> None:
    """Every joint's ``<origin>``, ``<axis>`` and ``<limit>`` numbers are finite; a movable
    joint's axis has a length (a missing ``<axis>`` is the URDF default 1 0 0)."""
    for joint in root.findall("joint"):  # direct children: <transmission> has <joint> too
        what = f"joint {joint.get('name')!r}"
        origin = joint.find("origin")
        if origin is not None:
            _check_origin(origin, f"{what} <origin>", source)
        limit = joint.find("limit")
        if limit is not None:
            for attr in _LIMIT_ATTRIBUTES:
                _numbers(limit, attr, f"{what} <limit>", source, 1)
        axis = joint.find("axis")
        if axis is None:
            continue
        xyz = _numbers(axis, "xyz", f"{what} <axis>", source, _VECTOR)
        if joint.get("type") == "fixed":
            continue
        if xyz is None:
            raise UrdfError(
                source,
                f"{what} <axis> has no xyz attribute (Pinocchio reads a zero axis); give xyz, "
                "or leave <axis> out for the URDF default 1 0 0",
            )
        if math.hypot(*xyz) < _MIN_AXIS_NORM:
            raise UrdfError(
                source,
                f"{what} <axis> xyz={axis.get('xyz')!r} has zero length (norm "
                f"{math.hypot(*xyz):.3g} < {_MIN_AXIS_NORM:g}); a movable joint needs a direction",
            )


def _check_link_origins(root: ET.Element, source: str) -> None:
    """The ``<origin>`` numbers of every link's inertial, visual and collision are finite."""
    for link in root.findall("link"):
        for child in link:
            origin = child.find("origin")
            if origin is not None:
                _check_origin(origin, f"link {link.get('name')!r} <{child.tag}> <origin>", source)


def _check_origin(origin: ET.Element, what: str, source: str) -> None:
    """An ``<origin>``'s xyz and rpy are finite, and xyz within :data:`MAX_ORIGIN` [m]."""
    _numbers(origin, "rpy", what, source, _VECTOR)
    xyz = _numbers(origin, "xyz", what, source, _VECTOR)
    far = [v for v in xyz or () if abs(v) > MAX_ORIGIN]
    if far:
        raise UrdfError(
            source,
            f"{what}: xyz={origin.get('xyz')!r} is {abs(far[0])!r} m along an axis of its parent "
            f"frame, beyond {MAX_ORIGIN:g} m (each of |x|, |y|, |z| at most {MAX_ORIGIN:g} m): no "
            "robot is that large (lengths in millimetres? URDF lengths are metres)",
        )


def check_actuator_limits(root: ET.Element, actuated: list[str], source: str) -> None:
    """An actuated joint's ``<limit>`` has lower <= upper."""
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name in actuated:
        limit = joints[name].find("limit") if name in joints else None
        if limit is None:
            continue
        lower = _numbers(limit, "lower", "", source, 1)
        upper = _numbers(limit, "upper", "", source, 1)
        if lower is not None and upper is not None and lower[0] > upper[0]:
            raise UrdfError(
                source,
                f"actuated joint {name!r} <limit>: lower={limit.get('lower')!r} is above "
                f"upper={limit.get('upper')!r}",
            )


def _check_tree(root: ET.Element, source: str) -> None:
    """Names are unique, and the joints make one tree of the links (urdfdom reports these only on
    stderr, and Pinocchio then says it could not build the model, or drops the joint)."""
    for tag in ("link", "joint"):
        names = Counter(str(el.get("name")) for el in root.findall(tag))
        twice = sorted(n for n, count in names.items() if count > 1)
        if twice:
            raise UrdfError(
                source,
                f"{tag} name {twice[0]!r} is used by {names[twice[0]]} <{tag}> elements"
                f"{' (also: ' + ', '.join(twice[1:]) + ')' if twice[1:] else ''}; each <{tag}> "
                "needs its own name",
            )
    links = {el.get("name") for el in root.findall("link")}
    parent_of: dict[str, str] = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        ends = []
        for key in ("parent", "child"):
            el = joint.find(key)
            link = None if el is None else el.get("link")
            if link not in links:
                raise UrdfError(
                    source,
                    f"joint {name!r}: {key} link {link!r} does not exist; links: "
                    f"{', '.join(sorted(n for n in links if n))}",
                )
            ends.append(str(link))
        if ends[0] == ends[1]:
            raise UrdfError(
                source,
                f"joint {name!r}: parent and child are both link {ends[0]!r}; a joint joins two "
                "different links",
            )
        if ends[1] in parent_of:
            raise UrdfError(
                source,
                f"link {ends[1]!r} is the child of joints {parent_of[ends[1]]!r} and {name!r}; "
                "in a URDF each link has one parent joint (declare a loop with <loop_closure>)",
            )
        parent_of[ends[1]] = str(name)
    roots = sorted(str(n) for n in links if n not in parent_of)
    if len(roots) != 1:
        listed = ", ".join(roots) or "none: a cycle of joints"
        raise UrdfError(
            source,
            f"the joints leave {len(roots)} root links ({listed}); a URDF is one tree: every "
            "link but its root is one joint's child",
        )
