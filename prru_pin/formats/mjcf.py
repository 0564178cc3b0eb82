"""MuJoCo (MJCF) models: their equality constraints, and the whole model written as prru_pin's URDF.

MuJoCo writes a loop closure as an ``<equality>`` constraint. A ``connect`` pulls two points
together and a ``weld`` aligns two frames (MuJoCo's XML reference, ``doc/XMLreference.rst``,
sections ``equality/connect`` and ``equality/weld``). Those are the ``3d`` and ``6d`` closures of
:mod:`prru_pin.closures`.

:func:`site_equalities` reads the constraints given by two sites (``site1``, ``site2``): the form
onshape-to-robot exports beside its URDF, where the sites are the URDF's ``closing_`` frames
(:mod:`prru_pin.formats.onshape` types the loops with them).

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
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from ..exceptions import UrdfError
from ._mjcf_parse import (
    ROOT_LINK,
    SITE_EQUALITY_KINDS,
    attributes,
    equality_elements,
    parse_mjcf,
    pinocchio_model,
    prepare,
)
from ._mjcf_urdf import Urdf, actuated_joints, equality_list, unmodelled_equalities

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
    for el in equality_elements(parse_mjcf(xml, source)):
        sites = (el.get("site1"), el.get("site2"))
        if sites == (None, None):
            continue  # given by bodies: it names no site
        site1, site2 = sites
        if site1 is None or site2 is None:
            raise UrdfError(
                source,
                f"<{el.tag} {attributes(el)}> names one site; MuJoCo needs site1 and site2",
            )
        found.append(SiteEquality(el.tag, site1, site2, el.get("name")))
    return tuple(found)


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
    root = parse_mjcf(text, source)
    original = ET.fromstring(text)  # the file as written: actuators, tendons, equality names
    equalities = equality_list(original, source)
    notes = prepare(root, source)
    model = pinocchio_model(root, source)
    urdf = Urdf(root.get("model") or Path(path).stem, model, source)
    urdf.add_tree()
    for equality in equalities:
        urdf.add_closure(equality)
    actuated, actuator_notes = actuated_joints(original)
    urdf.add_transmissions(actuated)
    return urdf.text([*notes, *actuator_notes, *unmodelled_equalities(original)])


__all__ = [
    "ROOT_LINK",
    "SITE_EQUALITY_KINDS",
    "SiteEquality",
    "is_mjcf",
    "mjcf_to_urdf",
    "site_equalities",
]
