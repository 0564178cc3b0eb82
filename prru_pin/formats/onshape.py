"""onshape-to-robot's loop closures: its ``closing_`` frames declared as ``<loop_closure>``.

The convention, as onshape-to-robot writes it (verified against its sources,
github.com/Rhoban/onshape-to-robot at commit 980a3b9, version 1.8.2:
``onshape_to_robot/assembly.py`` "Processing loop closing frames", ``exporter_urdf.py``
``add_frame``, ``exporter_mujoco.py`` ``add_equalities``; the same layout since 0.3,
``load_robot.py`` of commit b963a5d):

- a mate named ``closing_<name>`` between two parts gives each part a frame at the mate connector,
  ``closing_<name>_1`` and ``closing_<name>_2``; the URDF has them as dummy links attached to their
  bodies by fixed joints (``closing_<name>_1_frame``). The connector's z is the mate's axis;
- a revolute mate also gives ``closing_<name>_1_z`` and ``closing_<name>_2_z``, the same frames
  moved 0.1 m along z (since 1.x, commit 85f2918);
- the mate type is written only to the MJCF export, as ``<equality>`` between the frames' sites:
  ``weld`` for a fixed mate, ``connect`` for a ball, two ``connect`` (the frames, then their
  ``_z`` frames) for a revolute one, nothing for a slider (see :mod:`prru_pin.formats.mjcf`);
- every joint is 0 at the assembled CAD pose, so every closure holds at the exported home (to the
  exporter's rounding: ``%g``, 6 significant digits);
- actuators: the URDF export declares none, and the MJCF export gives every joint an actuator
  unless its config says ``"actuated": false``; the user declares them (``<transmission>``, for
  instance through the exporter's ``additional_xml``).

The closure types: a fixed mate is ``6d``, a ball ``3d``, a revolute ``revolute`` (origins and z
axes coincide: the connectors' z). The ``_z`` frames tell a revolute mate; an MJCF tells the
three; otherwise the type is the user's (``types``), which also overrides what the files say.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pinocchio as pin

from ..closures import closure_class, closure_types
from ..exceptions import UnknownNameError, UrdfError
from .mjcf import SiteEquality, site_equalities
from .reduction import parse_urdf

#: The closure type of each onshape-to-robot mate type that closes a loop.
MATE_CLOSURE_TYPES: dict[str, str] = {"fixed": "6d", "ball": "3d", "revolute": "revolute"}
#: The MJCF equality of each mate type (a revolute mate adds a ``connect`` of its ``_z`` frames).
_MJCF_MATES: dict[tuple[str, str | None], str] = {
    ("weld", None): "fixed",
    ("connect", None): "ball",
    ("connect", "connect"): "revolute",
}
_CLOSING = re.compile(r"^closing_(?P<name>.+)_(?P<side>[12])(?P<z>_z)?$")
# the exporter prints 6 significant digits, so its home closes the loops to about 1e-5 m / rad;
# a wrong type or a frame that is not the mate's leaves a residual of a different order
HOME_TOL = 1e-3
AXIS_TOL = 1e-3  # [rad] a _z frame further than this from its frame's z axis gives an axis frame


@dataclass(frozen=True, eq=False)
class AxisFrame:
    """A frame added on a closing frame, at its origin, with z along its ``_z`` frame.

    Attributes:
        link: the new link, ``closing_<name>_<side>_axis``.
        parent: the closing frame it is fixed to.
        rotation: (3, 3) its orientation in the parent: the smallest rotation taking the parent's z
            to the direction of the parent's ``_z`` frame.
    """

    link: str
    parent: str
    rotation: np.ndarray


@dataclass(frozen=True)
class OnshapeClosure:
    """One ``closing_<name>`` mate as a loop closure.

    Attributes:
        name: the ``<name>`` of ``closing_<name>_1``: the closure's name.
        type: its closure type (a name of :func:`prru_pin.closures.closure_types`).
        frame_a, frame_b: its frames: ``closing_<name>_1`` and ``_2``, or their axis frames.
        evidence: what decided the type (the ``_z`` frames, an MJCF element, or the user).
        axis_frames: the frames added with z along the ``_z`` frames, frame_a's then frame_b's
            (empty when the closing frames' own z is the axis).
    """

    name: str
    type: str
    frame_a: str
    frame_b: str
    evidence: str
    axis_frames: tuple[AxisFrame, ...] = ()


@dataclass(frozen=True)
class _Pair:
    name: str
    links: tuple[str, str]
    z_links: tuple[str, str] | None


def onshape_closures(
    urdf_text: str,
    *,
    types: Mapping[str, str] | None = None,
    mjcf: str | Path | None = None,
    source: str = "<string>",
) -> tuple[OnshapeClosure, ...]:
    """The closures of an onshape-to-robot URDF that no ``<loop_closure>`` declares yet.

    Args:
        urdf_text: the URDF text.
        types: closure type by closure name (``{"knee": "3d"}``): a closure type or a mate type
            (``fixed``, ``ball``, ``revolute``); it overrides what the files say.
        mjcf: the MJCF file exported with the URDF, whose ``<equality>`` elements give the mate
            types; None reads none.
        source: a description of the URDF for error messages (its file name).

    Returns:
        One closure per ``closing_<name>_1`` / ``_2`` pair, in file order.

    Raises:
        UrdfError: a malformed file, a frame without its partner, files that disagree on a type,
            a closure whose type nobody gives, or one that does not hold at the exported home.
        UnknownNameError: a name in ``types`` that is no closure to declare, or an invalid type.
    """
    root = parse_urdf(urdf_text, source)
    pairs = _closing_pairs(root, source)
    declared = _declared(root, pairs, source)
    todo = {name: pair for name, pair in pairs.items() if name not in declared}
    mates = {} if mjcf is None else _mjcf_mates(_read_mjcf(mjcf), pairs, str(mjcf))
    chosen = _choose_types(todo, mates, dict(types or {}), source)
    if not todo:
        return ()
    oMf = _home_placements(urdf_text, todo, source)
    return tuple(_closure(todo[name], *chosen[name], oMf, source) for name in todo)


def declare_onshape_closures(
    urdf_text: str,
    *,
    types: Mapping[str, str] | None = None,
    mjcf: str | Path | None = None,
    source: str = "<string>",
) -> str:
    """The URDF text with a ``<loop_closure>`` for each of onshape-to-robot's closing pairs.

    Pairs already declared (a ``<loop_closure>`` names one of their frames) are left as they are,
    so the result of this function is returned unchanged by it, and a URDF without ``closing_``
    frames too. The new elements (and the links of axis frames, when needed) go just before
    ``</robot>``; the rest of the text is kept as written. Arguments: see
    :func:`onshape_closures`.

    Returns:
        The URDF text, ready for :func:`prru_pin.load_model_from_string` once its actuated joints
        are declared.

    Raises:
        UrdfError, UnknownNameError: see :func:`onshape_closures`.
    """
    closures = onshape_closures(urdf_text, types=types, mjcf=mjcf, source=source)
    if not closures:
        return urdf_text
    lines = ["<!-- onshape-to-robot's closing_ frames as loop closures (prru_pin.onshape) -->"]
    for closure in closures:
        lines += [
            f"<!-- {closure.name}: {closure.type}, from {closure.evidence} -->",
            *(line for frame in closure.axis_frames for line in _axis_xml(frame)),
            f"<loop_closure name={quoteattr(closure.name)} type={quoteattr(closure.type)} "
            f"frame_a={quoteattr(closure.frame_a)} frame_b={quoteattr(closure.frame_b)}/>",
        ]
    end = list(re.finditer(r"</robot\s*>", urdf_text))[-1].start()
    return urdf_text[:end] + "".join(f"  {line}\n" for line in lines) + urdf_text[end:]


def _axis_xml(frame: AxisFrame) -> list[str]:
    """The ``<link>`` and fixed ``<joint>`` of an axis frame."""
    rpy = " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(frame.rotation))
    return [
        f"<link name={quoteattr(frame.link)}/>",
        f'<joint name={quoteattr(frame.link + "_frame")} type="fixed">'
        f'<origin xyz="0 0 0" rpy="{rpy}"/><parent link={quoteattr(frame.parent)}/>'
        f"<child link={quoteattr(frame.link)}/></joint>",
    ]


def _closing_pairs(root: ET.Element, source: str) -> dict[str, _Pair]:
    """The ``closing_<name>_1/_2`` frames (and ``_z`` frames) of the URDF, by name, in file order.

    A frame is a link attached by a fixed joint named after it (``<link>_frame``), as the exporter
    writes it: a body of the robot that happens to be called ``closing_..`` is no frame.
    """
    frames = set()
    for joint in root.findall("joint"):
        child = joint.find("child")
        name = "" if child is None else child.get("link", "")
        if joint.get("type") == "fixed" and joint.get("name") == f"{name}_frame":
            frames.add(name)
    found: dict[str, dict[str, str]] = {}
    for link in root.findall("link"):
        match = _CLOSING.match(link.get("name", ""))
        if match and match[0] in frames:
            slot = match["side"] + (match["z"] or "")
            found.setdefault(match["name"], {})[slot] = match[0]
    pairs = {}
    for name, links in found.items():
        for one, other in (("1", "2"), ("2", "1"), ("1_z", "2_z"), ("2_z", "1_z")):
            if one in links and other not in links:
                raise UrdfError(
                    source,
                    f"link {links[one]!r} has no partner closing_{name}_{other}: onshape-to-robot "
                    f"writes the two frames of a closing_{name} mate together",
                )
        if "1" not in links:
            raise UrdfError(
                source, f"links closing_{name}_1_z / _2_z without closing_{name}_1 / _2"
            )
        z_links = (links["1_z"], links["2_z"]) if "1_z" in links else None
        pairs[name] = _Pair(name, (links["1"], links["2"]), z_links)
    return pairs


def _declared(root: ET.Element, pairs: dict[str, _Pair], source: str) -> set[str]:
    """The pairs a ``<loop_closure>`` declares already (it names one of their frames)."""
    frames = {f for el in root.iter("loop_closure") for f in (el.get("frame_a"), el.get("frame_b"))}
    names = {el.get("name") for el in root.iter("loop_closure")}
    declared = set()
    for name, pair in pairs.items():
        own = {*pair.links, *(_axis_name(link) for link in pair.links)}
        if own & frames:
            declared.add(name)
        elif name in names:
            raise UrdfError(
                source,
                f"a <loop_closure name={name!r}> exists already but closes other frames than "
                f"{pair.links[0]} / {pair.links[1]}; rename one of them",
            )
    return declared


def _axis_name(link: str) -> str:
    return f"{link}_axis"


def _read_mjcf(path: str | Path) -> tuple[SiteEquality, ...]:
    file = Path(path)
    if not file.is_file():
        raise UrdfError(str(file), "no such file (the MJCF exported with the URDF)")
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise UrdfError(str(file), f"not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    return site_equalities(text, source=str(file))


def _mjcf_mates(
    equalities: tuple[SiteEquality, ...], pairs: dict[str, _Pair], source: str
) -> dict[str, tuple[str, str]]:
    """(mate type, evidence) of each closing pair that the MJCF's equalities hold together."""
    kinds: dict[str, dict[bool, str]] = {}
    for eq in equalities:
        matches = [_CLOSING.match(site) for site in (eq.site1, eq.site2)]
        if not any(matches):
            continue
        m1, m2 = matches
        if (
            not (m1 and m2)
            or (m1["name"], bool(m1["z"])) != (m2["name"], bool(m2["z"]))
            or (m1["side"] == m2["side"])
        ):
            raise UrdfError(
                source,
                f"<{eq.kind} site1={eq.site1!r} site2={eq.site2!r}> does not join the two frames "
                "of one closing_ mate (closing_<name>_1 with _2, or _1_z with _2_z)",
            )
        if m1["name"] not in pairs:
            raise UrdfError(
                source,
                f"<{eq.kind} site1={eq.site1!r} site2={eq.site2!r}>: the URDF has no closing_"
                f"{m1['name']}_1 link (its closures: {', '.join(pairs) or 'none'}); are the URDF "
                "and the MJCF from one export?",
            )
        kinds.setdefault(m1["name"], {})[bool(m1["z"])] = eq.kind
    mates: dict[str, tuple[str, str]] = {}
    for name, by_z in kinds.items():
        key = (by_z.get(False, ""), by_z.get(True))
        if key not in _MJCF_MATES:
            raise UrdfError(
                source,
                f"closing_{name}: frames held by <{key[0] or 'nothing'}>, _z frames by "
                f"<{key[1] or 'nothing'}>; onshape-to-robot writes weld (fixed), connect (ball) "
                "or connect twice (revolute)",
            )
        elements = " and ".join(f"<{kind}>" for kind in key if kind)
        mates[name] = (_MJCF_MATES[key], f"the MJCF's {elements} of closing_{name}_1 / _2")
    return mates


def _choose_types(
    todo: dict[str, _Pair],
    mjcf_mates: dict[str, tuple[str, str]],
    types: dict[str, str],
    source: str,
) -> dict[str, tuple[str, str]]:
    """(closure type, evidence) of each pair to declare: the user's, else the files'."""
    for name in types:
        if name not in todo:
            raise UnknownNameError("closing_ closure to declare", name, tuple(todo))
    chosen, missing = {}, []
    for name, pair in todo.items():
        file_mate, evidence = mjcf_mates.get(name, (None, ""))
        if pair.z_links is not None:
            if file_mate not in (None, "revolute"):
                raise UrdfError(
                    source,
                    f"closing_{name}: the URDF's {pair.z_links[0]} frame marks a revolute mate, "
                    f"the MJCF's <equality> a {file_mate} one; are they from one export?",
                )
            file_mate, evidence = "revolute", f"the {pair.z_links[0]} / _2_z frames"
        if name in types:
            chosen[name] = (_closure_type(name, types[name]), "the type given")
        elif file_mate is not None:
            chosen[name] = (MATE_CLOSURE_TYPES[file_mate], f"{evidence} (a {file_mate} mate)")
        else:
            missing.append(name)
    if missing:
        raise UrdfError(
            source,
            f"the mate type of closure(s) {', '.join(missing)} is not in the URDF "
            "(onshape-to-robot writes it only to its MJCF export; a revolute mate adds "
            "closing_<name>_1_z frames): give the MJCF, or the type, e.g. "
            f"types={{{missing[0]!r}: '3d'}} (--closure {missing[0]}=3d); types: "
            f"{', '.join(_valid_types())}",
        )
    return chosen


def _valid_types() -> tuple[str, ...]:
    return (*closure_types(), *(m for m in MATE_CLOSURE_TYPES if m not in closure_types()))


def _closure_type(name: str, given: str) -> str:
    """A closure type from a closure type or an onshape-to-robot mate type."""
    if given in closure_types():
        return given
    if given in MATE_CLOSURE_TYPES:
        return MATE_CLOSURE_TYPES[given]
    raise UnknownNameError(f"closure type for {name!r}", given, _valid_types())


def _home_placements(urdf_text: str, pairs: dict[str, _Pair], source: str) -> dict[str, pin.SE3]:
    """World placement at the exported home (every joint 0) of each closing link."""
    try:
        model = pin.buildModelFromXML(urdf_text)
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(source, f"Pinocchio cannot build the tree: {exc}") from None
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    links = [link for pair in pairs.values() for link in (*pair.links, *(pair.z_links or ()))]
    return {link: pin.SE3(data.oMf[model.getFrameId(link, pin.FrameType.BODY)]) for link in links}


def _axis_rotation(oMc: pin.SE3, oMz: pin.SE3, link: str, source: str) -> np.ndarray:
    """(3, 3) rotation of closing frame ``link`` taking its z to its ``_z`` frame's direction."""
    offset = oMc.actInv(oMz.translation)
    if np.linalg.norm(offset) < 1e-6:
        raise UrdfError(
            source, f"the _z frame of {link} is at its origin: it gives no axis (0.1 m along z)"
        )
    return pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), offset).matrix()


def _closure(
    pair: _Pair, ctype: str, evidence: str, oMf: dict[str, pin.SE3], source: str
) -> OnshapeClosure:
    """The closure of a pair: axis frames when a ``_z`` frame is off z; checked at the home."""
    frames = list(pair.links)
    placements = [oMf[link] for link in pair.links]
    axis: tuple[AxisFrame, ...] = ()
    if pair.z_links is not None:
        turns = [
            _axis_rotation(oMf[link], oMf[z], link, source)
            for link, z in zip(pair.links, pair.z_links, strict=True)
        ]
        if any(np.arccos(np.clip(turn[2, 2], -1.0, 1.0)) > AXIS_TOL for turn in turns):
            axis = tuple(
                AxisFrame(_axis_name(link), link, turn)
                for link, turn in zip(pair.links, turns, strict=True)
            )
            frames = [frame.link for frame in axis]
            placements = [
                oMc * pin.SE3(turn, np.zeros(3))
                for oMc, turn in zip(placements, turns, strict=True)
            ]
    closure = closure_class(ctype)(pair.name, frames[0], frames[1], -1, -1)
    residual = closure.residual(placements[0].actInv(placements[1]))
    if np.abs(residual).max() > HOME_TOL:
        raise UrdfError(
            source,
            f"closure {pair.name!r} ({ctype}, {evidence}) does not hold at the exported home (all "
            f"joints 0): residual {np.array2string(residual, precision=4)} [m, rad], over "
            f"{HOME_TOL:g}; onshape-to-robot exports the assembled pose, so the type does not fit "
            f"this mate (types: {', '.join(_valid_types())}) or the file is no such export",
        )
    return OnshapeClosure(pair.name, ctype, frames[0], frames[1], evidence, axis)


__all__ = [
    "AXIS_TOL",
    "HOME_TOL",
    "MATE_CLOSURE_TYPES",
    "AxisFrame",
    "OnshapeClosure",
    "declare_onshape_closures",
    "onshape_closures",
]
