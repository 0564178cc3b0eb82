"""Joint limits of a file as exporters write it: the limits given written into the URDF text,
a movable joint's missing bounds defaulted about its start value (text to text, with notes; see
:func:`prru_pin.loading.load_model`).
"""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET

from .exceptions import InvalidValueError, PrruWarning, UnknownNameError, UrdfError
from .formats.reduction import closest_first

#: Range [rad] a revolute joint gets when its file gives no ``lower`` / ``upper``, about its start
#: value (``start``, else 0): one turn, the range of an unlimited hinge read as one coordinate.
DEFAULT_REVOLUTE_HALF_RANGE = math.pi
#: The same for a prismatic joint [m]: 0.1 m either way, the stroke of a bench-size actuator (the
#: file says nothing; ``limits`` gives the real one).
DEFAULT_PRISMATIC_HALF_RANGE = 0.1


def _parse_keeping_comments(xml: str) -> ET.Element:
    """The root element, comments kept (an export writes the published file's comments)."""
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    parser.feed(xml)
    return parser.close()


def with_limits(
    xml: str, limits: dict[str, tuple[float, float]], start: dict[str, float], source: str
) -> tuple[str, tuple[str, ...]]:
    """The text with the given limits written and missing bounds defaulted (see
    :func:`~prru_pin.loading.load_model`), and the notes saying so; ``xml`` itself when nothing
    changes."""
    try:
        root = _parse_keeping_comments(xml)
    except ET.ParseError:
        return xml, ()  # the model says what is wrong
    joints = {
        str(j.get("name")): j
        for j in root.findall("joint")
        if j.get("type") in ("revolute", "prismatic")
    }
    for name, value in limits.items():
        if name not in joints:
            raise UnknownNameError("joint (limits)", name, closest_first(name, sorted(joints)))
        try:
            lower, upper = (float(v) for v in value)
        except (TypeError, ValueError):  # not two numbers
            lower, upper = math.nan, math.nan
        if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
            raise InvalidValueError(
                f"limits of {name}", value, "finite (lower, upper), lower < upper"
            )
    defaulted = []
    for name, joint in joints.items():
        limit = joint.find("limit")
        if name in limits:
            bounds = limits[name]
        elif limit is None or limit.get("lower") is None or limit.get("upper") is None:
            bounds = _default_bounds(joint, limit, start.get(name, 0.0), source)
            defaulted.append(f"{name} [{bounds[0]:.6g}, {bounds[1]:.6g}]")
        else:
            continue
        if limit is None:
            limit = ET.SubElement(joint, "limit")
        limit.set("lower", repr(float(bounds[0])))
        limit.set("upper", repr(float(bounds[1])))
        limit.attrib.setdefault("effort", "0")  # urdfdom requires both on a movable joint
        limit.attrib.setdefault("velocity", "0")
    if not (defaulted or limits):
        return xml, ()
    notes = []
    if limits:
        notes.append("limits given (limits=, --limit): " + ", ".join(sorted(limits)))
    # an actuator's range is the workspace (FK refuses all motion at [0, 0]): a warning; a
    # passive joint's range is never used by the solvers: a note
    driven = {str(j.get("name")) for t in root.iter("transmission") for j in t.iter("joint")}
    for passive in (False, True):
        some = [d for d in defaulted if (driven and d.split(" [")[0] not in driven) == passive]
        if not some:
            continue
        notes.append(
            f"{'passive ' if passive else ''}joints without lower/upper limits (URDF reads 0 0: "
            f"no motion) given their start +- {DEFAULT_REVOLUTE_HALF_RANGE:.4g} rad (revolute) "
            f"or +- {DEFAULT_PRISMATIC_HALF_RANGE:g} m (prismatic): {', '.join(some)}; "
            "give the real ones with --limit JOINT=LO,HI (limits=)"
        )
        if not passive:
            warnings.warn(f"{source}: {notes[-1]}", PrruWarning, stacklevel=3)
    return ET.tostring(root, encoding="unicode"), tuple(notes)


def _default_bounds(
    joint: ET.Element, limit: ET.Element | None, center: float, source: str
) -> tuple[float, float]:
    """(lower, upper) of a joint whose file gives at most one bound (see
    :func:`~prru_pin.loading.load_model`)."""
    half = (
        DEFAULT_PRISMATIC_HALF_RANGE
        if joint.get("type") == "prismatic"
        else DEFAULT_REVOLUTE_HALF_RANGE
    )
    given = {}
    for key in ("lower", "upper"):
        text = None if limit is None else limit.get(key)
        if text is not None:
            try:
                given[key] = float(text)
            except ValueError:
                raise UrdfError(
                    source, f"joint {joint.get('name')!r} <limit>: {key}={text!r} is not a number"
                ) from None
    if "lower" in given:
        return given["lower"], given["lower"] + 2.0 * half
    if "upper" in given:
        return given["upper"] - 2.0 * half, given["upper"]
    return center - half, center + half
