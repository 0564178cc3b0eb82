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

from collections.abc import Mapping, Sequence
from pathlib import Path

from ..exceptions import InvalidValueError
from ._sdf_parse import UNLIMITED, parse_model, read_model
from ._sdf_tree import (
    check_actuated,
    closure_types_of,
    forced_cuts,
    lock,
    rods_as_universals,
    root_of,
    spanning_tree,
    tree_notes,
)
from ._sdf_urdf import Robot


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
    source, model_el, version = read_model(sdf, model_name)
    links, joints = parse_model(model_el, version, source)
    joints, notes = lock(joints, locked, actuated, source)
    cuts = forced_cuts(closure_types or {}, joints, source)
    root = root_of(model_el, links, joints, root_link, source)
    edges, loops, dropped = spanning_tree(links, joints, root, set(cuts), source)
    loop_types = closure_types_of(loops, cuts, source)
    edges, rod_notes = rods_as_universals(root, edges, loops, loop_types, joints)
    notes += [f"root link {root!r} (fixed base)", *tree_notes(edges, loop_types, dropped)]
    check_actuated(actuated, edges, loops, joints, source)
    robot = Robot(str(model_el.get("name")), links, source)
    for edge in edges:
        robot.add_edge(edge)
    for joint in loops:
        robot.add_closure(joint, loop_types[joint.name])
    robot.add_declarations(actuated, measured_frame, ik_task)
    return robot.text(notes + rod_notes, version)


__all__ = ["UNLIMITED", "sdf_to_urdf"]
