"""Loop sidecar YAML files: a URDF's loops and motors declared beside it, as ``<loop_closure>``.

The format is Gepetto's (github.com/Gepetto/example-parallel-robots, ``robots/<name>/robot.yaml``
beside ``robot.urdf``; read by ``example_parallel_robots/loader_tools.py``,
``completeRobotLoader``, commit 52e64b3)::

    closed_loop: [['closedloop1_B', 'closedloop1_A'], ...]   # pairs of frames that coincide
    type: ['6d', ...]                                         # one per pair: 6d or 3d
    name_mot: ['mot1', 'mot2']                                # the actuated joints, in order
    joint_name: ['free_knee', ...]                            # optional: joints to rewrite
    joint_type: ['SPHERICAL', 'UJOINT_XY', 'FIXED', ...]      # one per joint_name

What the toolbox does and what is done here:

- ``closed_loop``: each pair ``[name1, name2]`` becomes a Pinocchio constraint between the frames
  ``getFrameId(name1)`` and ``getFrameId(name2)``, any frame type. Here each becomes
  ``<loop_closure name="name1Cname2" type=.. frame_a="name1" frame_b="name2"/>`` (the toolbox's
  constraint name). A name that is a joint of the URDF (the Gepetto files name revolute joints
  ``closedloop1_A``) stands for its child link: Pinocchio's URDF parser puts the child link's
  body frame on the joint frame, so the two are one frame in every configuration;
- ``type``: the toolbox makes ``3d``/``3D`` a CONTACT_3D and anything else a CONTACT_6D; here
  ``6d`` and ``3d`` (either case) map to the closure types of the same names and anything else
  is refused with the valid options (a typo would otherwise close a ball as a weld);
- ``name_mot``: the toolbox builds its actuation model from this list alone and ignores the
  URDF's ``<transmission>`` elements. So here the sidecar *replaces* them: the file's
  transmissions are removed and one ``<transmission>`` per ``name_mot`` joint is written, in the
  list's order (the actuator order of :class:`prru_pin.model.ClosedLoopModel`);
- ``joint_name`` / ``joint_type``: the toolbox rebuilds the model with ``SPHERICAL`` joints as
  Pinocchio spherical joints (a quaternion) at the joint's placement, ``UJOINT_AB`` (``A``, ``B``
  in ``X, Y, Z``) as a revolute about the joint frame's ``A`` axis named ``<joint>_A`` followed by
  one about ``B`` named ``<joint>_B``, and freezes ``FIXED`` joints at 0. Here a ``SPHERICAL``
  joint becomes three intersecting revolutes about the joint frame's x, y, z, named
  ``<joint>_X``, ``<joint>_Y``, ``<joint>_Z`` (the package's models have one coordinate per
  joint; the library's S is written the same way), a ``UJOINT_AB`` the toolbox's two revolutes,
  and a ``FIXED`` joint a URDF fixed joint (its origin, the joint at 0). The joint's own axis
  and limits are dropped; the new revolutes get limits of +-pi rad. The chain's intermediate
  links are ``<joint>_A_link`` (massless).

A sidecar is found beside a URDF by name (:func:`sidecar_beside`).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import yaml

from ..exceptions import InvalidValueError, UrdfError
from .reduction import close_matches, parse_urdf

#: Top-level keys of a sidecar: required, then optional.
REQUIRED_KEYS = ("closed_loop", "type", "name_mot")
OPTIONAL_KEYS = ("joint_name", "joint_type")
#: The closure type of each sidecar loop type (lower-cased: the toolbox reads ``3D`` too).
SIDECAR_CLOSURE_TYPES: dict[str, str] = {"6d": "6d", "3d": "3d"}
#: File suffixes of a URDF whose stem names its sidecar (``robot.urdf.xacro`` -> ``robot``).
URDF_SUFFIXES = (".urdf.xacro", ".xacro", ".urdf")
#: Suffixes a sidecar may have, in the order :func:`sidecar_beside` looks for them.
SIDECAR_SUFFIXES = (".yaml", ".yml")
#: Joint types of ``joint_type`` (``UJOINT_`` followed by two distinct axes of ``X, Y, Z``).
JOINT_TYPES = ("SPHERICAL", "FIXED", "UJOINT_XY", "UJOINT_XZ", "UJOINT_YX", "UJOINT_YZ",
               "UJOINT_ZX", "UJOINT_ZY")  # fmt: skip
_AXES = {"X": "1 0 0", "Y": "0 1 0", "Z": "0 0 1"}
_MOVABLE = ("revolute", "continuous", "prismatic")
_LIMIT = '<limit lower="-3.141592653589793" upper="3.141592653589793" effort="1" velocity="1"/>'


@dataclass(frozen=True)
class Sidecar:
    """The declarations of a sidecar file.

    Attributes:
        loops: ``(frame_a, frame_b, type)`` per closed loop, type a closure type (``6d``, ``3d``).
        actuated: the ``name_mot`` joints, in order.
        joints: ``(joint, joint_type)`` per ``joint_name`` entry, type one of :data:`JOINT_TYPES`.
        source: where it was read from (a path, or ``<text>``).
    """

    loops: tuple[tuple[str, str, str], ...]
    actuated: tuple[str, ...]
    joints: tuple[tuple[str, str], ...]
    source: str


def sidecar_beside(urdf_path: str | Path) -> Path | None:
    """The loop sidecar found beside a URDF by name, or None.

    Accepted names, looked for in this order in the URDF's folder: ``<stem>.yaml``,
    ``<stem>.yml``, the stem being the file name without ``.urdf.xacro``, ``.xacro`` or ``.urdf``
    (``robot.yaml`` beside ``robot.urdf``, Gepetto's layout; ``leg.yaml`` beside
    ``leg.urdf.xacro``). A file of such a name that is not a sidecar (a YAML whose top level is
    not a mapping with a ``closed_loop`` key: a xacro's parameters, a ROS config) is not taken:
    None.

    Args:
        urdf_path: path of the URDF (or xacro) file.
    """
    path = Path(urdf_path)
    name = path.name
    stem = next((name[: -len(s)] for s in URDF_SUFFIXES if name.endswith(s)), path.stem)
    for suffix in SIDECAR_SUFFIXES:
        candidate = path.with_name(stem + suffix)
        if candidate.is_file() and _has_loops(candidate):
            return candidate
    return None


def _has_loops(path: Path) -> bool:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError):
        return True  # a broken sidecar is still the sidecar: reading it says what is wrong
    return isinstance(data, dict) and "closed_loop" in data


def read_sidecar(yaml_path_or_text: str | Path) -> Sidecar:
    """Read and check a sidecar (the schema of the module doc).

    Args:
        yaml_path_or_text: a path (a :class:`~pathlib.Path`, or a one-line string naming an
            existing file or ending with ``.yaml`` / ``.yml``), or the YAML text itself.

    Raises:
        UrdfError: no such file, not YAML, not a mapping, a key missing or unknown, a list that
            is not a list of names, lists of unequal lengths (``closed_loop`` and ``type``;
            ``joint_name`` and ``joint_type``), or a pair that is not two names.
        InvalidValueError: a loop type other than ``6d``/``3d``, or a joint type not in
            :data:`JOINT_TYPES`.
    """
    text, source = _yaml_text(yaml_path_or_text)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise UrdfError(source, "not YAML: " + " ".join(str(exc).split())) from None
    if not isinstance(data, dict):
        raise UrdfError(source, f"a sidecar is a mapping with keys {', '.join(REQUIRED_KEYS)}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    unknown = [str(k) for k in data if k not in REQUIRED_KEYS + OPTIONAL_KEYS]
    if missing or unknown:
        what = f"missing keys {missing}" if missing else f"unknown keys {unknown}"
        raise UrdfError(source, f"{what}; valid: {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)}")
    pairs = _names(data, "closed_loop", source, pairs=True)
    types = _names(data, "type", source)
    _same_length(source, ("closed_loop", pairs), ("type", types))
    loops = []
    for (a, b), t in zip(pairs, types, strict=True):
        if t.lower() not in SIDECAR_CLOSURE_TYPES:
            valid = " or ".join(SIDECAR_CLOSURE_TYPES)
            raise InvalidValueError(f"{source}: type of loop [{a}, {b}]", t, f"{valid} (any case)")
        loops.append((a, b, SIDECAR_CLOSURE_TYPES[t.lower()]))
    names = _names(data, "joint_name", source) if "joint_name" in data else []
    jtypes = _names(data, "joint_type", source) if "joint_type" in data else []
    _same_length(source, ("joint_name", names), ("joint_type", jtypes))
    for name, jt in zip(names, jtypes, strict=True):
        if jt not in JOINT_TYPES:
            raise InvalidValueError(f"{source}: joint_type of {name}", jt, ", ".join(JOINT_TYPES))
    actuated = _names(data, "name_mot", source)
    return Sidecar(tuple(loops), tuple(actuated), tuple(zip(names, jtypes, strict=True)), source)


def _yaml_text(yaml_path_or_text: str | Path) -> tuple[str, str]:
    """(text, source) of a path or of YAML text: a one-line string that names a file, or ends
    with a sidecar suffix, is a path."""
    if isinstance(yaml_path_or_text, Path) or (
        "\n" not in yaml_path_or_text
        and (
            Path(yaml_path_or_text).is_file()
            or yaml_path_or_text.strip().endswith(SIDECAR_SUFFIXES)
        )
    ):
        path = Path(yaml_path_or_text)
        if not path.is_file():
            raise UrdfError(str(path), "no such sidecar file")
        return path.read_text(encoding="utf-8"), str(path)
    return yaml_path_or_text, "<sidecar text>"


def _names(data: dict, key: str, source: str, *, pairs: bool = False) -> list:
    """The list under ``key``: names, or (``pairs``) two-name lists as tuples."""
    value = data[key]
    shape = "a list of [frame, frame] pairs" if pairs else "a list of names"
    if not isinstance(value, list):
        raise UrdfError(source, f"{key} is {value!r}; expected {shape}")
    out = []
    for item in value:
        ok = (
            isinstance(item, list) and len(item) == 2 and all(isinstance(n, str) for n in item)
            if pairs
            else isinstance(item, str)
        )
        if not ok:
            raise UrdfError(source, f"{key} entry {item!r}; expected {shape}")
        out.append(tuple(item) if pairs else item)
    return out


def _same_length(source: str, *lists: tuple[str, list]) -> None:
    (k1, l1), (k2, l2) = lists
    if len(l1) != len(l2):
        raise UrdfError(
            source, f"{k1} has {len(l1)} entries and {k2} {len(l2)}; they pair one to one"
        )


def declare_sidecar_closures(
    urdf_text: str, yaml_path_or_text: str | Path, *, source: str = "<string>"
) -> str:
    """The URDF text with the sidecar's loops, motors and joint rewrites declared.

    The ``joint_name`` joints are rewritten in place (module doc), the file's ``<transmission>``
    elements removed, and the ``<loop_closure>`` and ``<transmission>`` elements added just
    before ``</robot>``; the rest of the text is kept as written.

    Args:
        urdf_text: the URDF (xacro already expanded).
        yaml_path_or_text: the sidecar (:func:`read_sidecar`).
        source: the URDF's description, for messages.

    Returns:
        URDF text for :func:`prru_pin.loading.load_model_from_string`.

    Raises:
        UrdfError: the URDF is not well-formed, the sidecar names a frame the URDF lacks (closest
            names given), a joint that is not a movable joint of the URDF, or a ``<loop_closure>``
            already declared; and :func:`read_sidecar`'s errors.
        InvalidValueError: see :func:`read_sidecar`.
    """
    car = read_sidecar(yaml_path_or_text)
    root = parse_urdf(urdf_text, source)
    where = f"{source} with sidecar {car.source}"
    joints = {str(j.get("name")): j for j in root.findall("joint")}
    links = [str(el.get("name")) for el in root.findall("link")]
    if root.find("loop_closure") is not None:
        raise UrdfError(where, "declares <loop_closure> elements and has a sidecar: keep one")
    rewritten = {name for name, _ in car.joints}
    for name in (*rewritten, *car.actuated):
        _check_joint(name, joints, where, "joint_name" if name in rewritten else "name_mot")
    taken = rewritten.intersection(car.actuated)
    if taken:
        raise UrdfError(where, f"joints {sorted(taken)} are both in joint_name and name_mot")
    text = urdf_text
    for name, jtype in car.joints:
        text = _rewrite_joint(text, joints[name], jtype, where)
    text = re.sub(r"\s*<transmission\b.*?</transmission\s*>", "", text, flags=re.S)
    lines = [f"<!-- loops and motors of the sidecar {car.source} (prru_pin.sidecar) -->"]
    for a, b, ctype in car.loops:
        fa, fb = (_frame_link(n, joints, links, where) for n in (a, b))
        lines.append(
            f"<loop_closure name={quoteattr(a + 'C' + b)} type={quoteattr(ctype)} "
            f"frame_a={quoteattr(fa)} frame_b={quoteattr(fb)}/>"
        )
    lines += [
        f"<transmission name={quoteattr(n + '_transmission')}><joint name={quoteattr(n)}/>"
        "</transmission>"
        for n in car.actuated
    ]
    end = list(re.finditer(r"</robot\s*>", text))[-1].start()
    return text[:end] + "".join(f"  {line}\n" for line in lines) + text[end:]


def _check_joint(name: str, joints: dict[str, ET.Element], where: str, key: str) -> None:
    movable = [n for n, j in joints.items() if j.get("type") in _MOVABLE]
    if name in movable:
        return
    close = close_matches(name, movable)
    hint = f"; closest: {', '.join(close)}" if close else f"; movable joints: {', '.join(movable)}"
    what = f"a {joints[name].get('type')} joint" if name in joints else "not a joint of the URDF"
    raise UrdfError(where, f"{key} {name!r} is {what}{hint}")


def _frame_link(name: str, joints: dict[str, ET.Element], links: list[str], where: str) -> str:
    """The link of a sidecar frame: a link, or the child link of a joint of that name."""
    if name in links:
        return name
    if name in joints:
        child = joints[name].find("child")
        if child is not None and child.get("link"):
            return str(child.get("link"))
    close = close_matches(name, [*links, *joints])
    hint = f"; closest: {', '.join(close)}" if close else ""
    raise UrdfError(where, f"closed_loop frame {name!r} is no link or joint of the URDF{hint}")


def _rewrite_joint(text: str, joint: ET.Element, jtype: str, where: str) -> str:
    """``text`` with the joint element of ``joint`` replaced by its rewrite for ``jtype``."""
    name = str(joint.get("name"))
    for match in re.finditer(r"<joint\b[^>]*>", text):
        try:
            opening = ET.fromstring(match.group().rstrip("/>") + "/>")  # its attributes alone
        except ET.ParseError:  # a prefixed attribute: not the plain URDF joint looked for
            continue
        if opening.get("name") == name and opening.get("type") is not None:
            end = text.index("</joint>", match.end()) + len("</joint>")
            return text[: match.start()] + _joint_xml(joint, jtype) + text[end:]
    raise UrdfError(where, f"joint {name!r}: no <joint> element found in the text")


def _joint_xml(joint: ET.Element, jtype: str) -> str:
    """The XML replacing a joint: one fixed joint, or a chain of revolutes (module doc)."""
    name = str(joint.get("name"))
    origin = joint.find("origin")
    origin_xml = "" if origin is None else ET.tostring(origin, encoding="unicode").strip()
    parent, child = (str(joint.find(k).get("link")) for k in ("parent", "child"))  # type: ignore[union-attr]
    if jtype == "FIXED":
        return (
            f'<joint name={quoteattr(name)} type="fixed">{origin_xml}'
            f"<parent link={quoteattr(parent)}/><child link={quoteattr(child)}/></joint>"
        )
    axes = "XYZ" if jtype == "SPHERICAL" else jtype[-2:]
    parts = []
    for k, axis in enumerate(axes):
        last = k == len(axes) - 1
        out = child if last else f"{name}_{axis}_link"
        if not last:
            parts.append(f"<link name={quoteattr(out)}/>")
        parts.append(
            f'<joint name={quoteattr(f"{name}_{axis}")} type="revolute">'
            f"{origin_xml if k == 0 else ''}<parent link={quoteattr(parent)}/>"
            f'<child link={quoteattr(out)}/><axis xyz="{_AXES[axis]}"/>{_LIMIT}</joint>'
        )
        parent = out
    return "\n  ".join(parts)


__all__ = [
    "JOINT_TYPES",
    "OPTIONAL_KEYS",
    "REQUIRED_KEYS",
    "SIDECAR_CLOSURE_TYPES",
    "SIDECAR_SUFFIXES",
    "URDF_SUFFIXES",
    "Sidecar",
    "declare_sidecar_closures",
    "read_sidecar",
    "sidecar_beside",
]
