"""The tree of an SDF model: locked joints, the root, the spanning tree, the cut joints and the
closure types of their loops, rods between balls written as universals.

Part of :mod:`prru_pin.formats.sdf` (its module docstring describes the rules).
"""

from __future__ import annotations

import fnmatch
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from ..closures import closure_class
from ..closures import closure_types as registered_closure_types
from ..exceptions import InvalidValueError, UnknownNameError, UrdfError
from ._sdf_parse import WORLD, Axis, Edge, Joint

#: Two ball centres closer than this [m] are one point: no rod, no idle spin.
_MIN_ROD = 1e-9
#: A driving joint's axis this close to a rod's line (sine of their angle) is no U axis for it.
_MIN_PERPENDICULAR = 0.1


#: The closure a loop joint of each type becomes, then the weaker ones ``closure_types`` may give
#: instead (a closure that enforces less than the joint: never more).
_CLOSURES = {
    "fixed": ("6d", "revolute", "3d"),
    "revolute": ("revolute", "3d"),
    "continuous": ("revolute", "3d"),
    "ball": ("3d",),
}
_OVERRIDE_ONLY = {"universal": ("3d",), "revolute2": ("3d",)}


def lock(joints: dict, locked: Sequence[str], actuated: Sequence[str], source: str):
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


def forced_cuts(requested: Mapping[str, str], joints: dict, source: str) -> dict[str, str]:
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


def root_of(
    model: ET.Element, links: dict, joints: dict, root_link: str | None, source: str
) -> str:
    """The tree's root link: ``root_link``, else ``world``, else the canonical link."""
    if root_link is not None:
        if root_link not in links:
            raise UnknownNameError("link (root)", root_link, list(links))
        return root_link
    if WORLD in links:
        return WORLD
    canonical = model.get("canonical_link")
    if canonical:
        if canonical not in links:
            raise UnknownNameError("link (canonical_link)", canonical, list(links))
        return canonical
    return next(iter(links))


def _primitives(joint: Joint) -> tuple[tuple[str, Axis], ...]:
    """(URDF type, axis) of the one-coordinate joints an SDF joint becomes, SDF direction."""
    if joint.type == "ball":
        return tuple(("revolute", Axis(e)) for e in np.eye(3))
    kind = "prismatic" if joint.type == "prismatic" else "revolute"
    return tuple((kind, axis) for axis in joint.axes)


def _edge(joint: Joint, parent: str) -> Edge:
    """The tree edge of ``joint`` entered from ``parent``: reversed joints negate their axes."""
    prims = _primitives(joint)
    if parent == joint.parent:
        return Edge(joint, joint.parent, joint.child, False, prims)
    flipped = tuple((k, replace(a, xyz=-a.xyz)) for k, a in reversed(prims))
    return Edge(joint, joint.child, joint.parent, True, flipped)


def spanning_tree(links: dict, joints: dict, root: str, cuts: set[str], source: str):
    """(tree edges in BFS order, loop joints, dropped redundant fixed joints)."""
    incident: dict[str, list[Joint]] = {name: [] for name in links}
    for j in joints.values():
        incident[j.parent].append(j)
        incident[j.child].append(j)
    reached, edges = {root}, []
    frontier = [root]
    while frontier:
        best: dict[str, tuple[Joint, str]] = {}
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


def _rigid_clusters(root: str, edges: Sequence[Edge]) -> dict[str, int]:
    """Each link's rigid cluster (links joined in the tree by fixed joints only)."""
    cluster = {root: 0}
    for k, e in enumerate(edges, start=1):
        cluster[e.child] = cluster[e.parent] if not e.joint.movable else k
    return cluster


def closure_types_of(
    loops: Sequence[Joint], cuts: Mapping[str, str], source: str
) -> dict[str, str]:
    """The closure type of each loop joint: from ``cuts``, else the joint's own."""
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


def rods_as_universals(root: str, edges, loops, loop_types, joints):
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
        prims = (("revolute", Axis(first)), ("revolute", Axis(np.cross(u, first))))
        out.append(replace(e, axes=prims))
        notes.append(
            f"rod {e.child!r} between {e.joint.name!r} and {other.name!r}: its tree ball is two "
            "revolutes perpendicular to the line of the centres (the spin about it is idle)"
        )
    return out, notes


def _universal_axis(ball: Edge, u: np.ndarray, edges, cluster) -> np.ndarray:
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


def tree_notes(edges: Sequence[Edge], loop_types: Mapping[str, str], dropped) -> list[str]:
    """The comment's notes on the tree: balls, reversed joints, loops, dropped joints."""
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


def check_actuated(actuated, edges, loops, joints, source: str) -> None:
    """Refuse an actuated joint that is unknown, closes a loop or is not one-axis."""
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
