"""Step 3 across the loops: the subgroups the closures leave sub-assemblies and subtrees in,
read from the velocities at home and the displacements at generic assembled poses."""

from __future__ import annotations

import itertools
from collections.abc import Iterable

import numpy as np
import pinocchio as pin

from ..error_model import ErrorModel, Placement
from ..exceptions import PrruError
from ..kinematics import closure_jacobian, solve_forward_kinematics
from ._algebra import ALGEBRA_TOL, centralizer, generated, null, subgroup_name
from ._clusters import MAX_CLUSTER, Link
from ._space import STEP_CLUSTER, Candidate, Space, joint_displacement, screw

#: Generic assembled poses at which a sub-assembly's motion is tested against a subgroup
#: (besides home's velocities): enough for the logarithms to span a subgroup of up to 4
#: dimensions with margin.
_LOOP_POSES = 6
#: A sub-assembly is swept when its loops leave it a translation group of at most this
#: dimension: its displacements ``Ad(exp(-t))`` are affine in each coordinate of ``t``, so the
#: sweep's membership conditions (minors of six columns) are polynomials of degree <= 6 in each
#: coordinate, zero everywhere when zero on a tensor grid of 7 values per coordinate.
_ASSEMBLY_SWEEP_DIM = 3
_ASSEMBLY_GRID = np.linspace(-1.0, 1.0, 7) + 0.0137


class Motions:
    """The mechanism's motion, to find what its loops leave of a body's relative to another:
    velocities at home over the mobility (the closure Jacobian's null space) and displacements
    at generic assembled poses."""

    def __init__(self, space: Space, poses: np.ndarray):
        clm = space.em.clm
        model = clm.model
        self.space = space
        self.mobility = (
            null(closure_jacobian(clm, clm.q_home)) if clm.closures else np.eye(model.nv)
        )
        self.pose_data = []
        for q in poses:
            data = model.createData()
            pin.framesForwardKinematics(model, data, q)
            self.pose_data.append(data)

    def chain(self, start: int, joint: int) -> list[int]:
        """The joints after ``start`` down to ``joint`` (a descendant of ``start``)."""
        parents = self.space.em.clm.model.parents
        out = [joint]
        while parents[out[-1]] != start:
            out.append(parents[out[-1]])
        return out[::-1]

    def algebra(self, start: int, joint: int, jMf: pin.SE3) -> tuple[np.ndarray, pin.SE3, int]:
        """The motion of the frame ``jMf`` of ``joint`` relative to joint ``start``'s frame (after
        its motion): the (6, m) unit-scale basis of the smallest subalgebra holding it, its home
        displacement ``F0`` (the motion stays in the coset ``H F0``), and the dimension of the
        algebra the joints between generate."""
        space = self.space
        em, home = space.em, space.home
        model = em.clm.model
        D = space.twist_scale
        P = home.oMi[start]
        F0 = P.actInv(home.oMi[joint] * jMf)
        joints = self.chain(start, joint)
        screws = np.column_stack([P.actInv(home.oMi[j]).action @ screw(em, j) for j in joints])
        moves = [screws @ self.mobility[[model.idx_vs[j] for j in joints]]]
        for data in self.pose_data:
            F = data.oMi[start].actInv(data.oMi[joint] * jMf)
            moves.append(pin.log6(F * F0.inverse()).vector[:, None])
        h = generated(D[:, None] * np.hstack(moves))
        return h, F0, generated(D[:, None] * screws).shape[1]


def _motion_name(h: np.ndarray) -> str:
    """How the loops keep a relative motion, for labels."""
    return "rigid" if not h.shape[1] else f"in a {subgroup_name(h)} subgroup"


def _subtree(space: Space, j: int) -> set[int]:
    """Joint j and every joint it carries, directly or not."""
    out, todo = set(), [j]
    while todo:
        k = todo.pop()
        out.add(k)
        todo += space.home.children[k]
    return out


def _closes_on(space: Space, joints: set[int], allowed: set[int]) -> bool:
    """Every closure touching the bodies of ``joints`` has its other frame on ``allowed``, and
    they carry no other frame with a block (no measured frame)."""
    em = space.em
    clm = em.clm
    parent = clm.model.frames
    closure_frames = set()
    for c in clm.closures:
        a, b = parent[c.frame_a_id].parentJoint, parent[c.frame_b_id].parentJoint
        closure_frames |= {c.frame_a_id, c.frame_b_id}
        if (a in joints and b not in allowed) or (b in joints and a not in allowed):
            return False
    return not any(
        b.placement is Placement.FRAME
        and parent[b.index].parentJoint in joints
        and b.index not in closure_frames
        for b in em.blocks
    )


def _assembly(
    space: Space, way: list[int], start: int, end: int
) -> tuple[set[int], list[int]] | None:
    """The sub-assembly between joint ``start``'s body and joint ``end``'s (``way``: the joints
    between): the way and the side branches that close on it or on ``end``'s body only (a
    parallelogram's second rod). None when something on the way meets the rest otherwise.

    Returns:
        (its joints, its root joints: those ``start`` carries).
    """
    home = space.home
    inside, roots = set(way), [way[0]]
    for j in [start, *way]:
        for k in home.children[j]:
            if k in inside or k == end:
                continue
            branch = _subtree(space, k)
            if _closes_on(space, branch, set(way) | branch | {end}):
                inside |= branch
                if j == start:
                    roots.append(k)
            elif j != start:
                return None  # a branch of the way that leads elsewhere
    if not _closes_on(space, set(way), inside | {end}):
        return None
    return inside, roots


def _assembly_link(
    space: Space, start: int, end: int, inside: set[int], roots: list[int], Fs, label
) -> Link:
    """The link of a sub-assembly: moving its roots' placements by a twist of ``start``'s body,
    and moving what ``end`` carries out of it (not the frames closing it)."""
    em = space.em
    model = em.clm.model
    before = np.zeros((space.n_natural, 6))
    for r in roots:
        i = space.block_of[Placement.JOINT, r]
        before += space.matrix(i) @ model.jointPlacements[r].inverse().action
    internal = {
        f
        for c in em.clm.closures
        for f, other in ((c.frame_a_id, c.frame_b_id), (c.frame_b_id, c.frame_a_id))
        if model.frames[other].parentJoint in inside
    }
    after = space.body(end, exclude=internal)
    own = tuple(space.block_of[Placement.JOINT, j] for j in (*roots, end))
    return Link(before, after, tuple(Fs), label, own)


def assembly_candidates(space: Space, motions: Motions) -> tuple[list[Candidate], list[Link]]:
    """Closure-implied subgroups of sub-assemblies: a sub-assembly whose end body moves relative
    to its start body in a subgroup ``H`` smaller than what the joints between generate (the
    loops couple them: two parallel revolutes turning by opposite angles, a parallelogram,
    translate) passes every twist commuting with ``H`` from before it to after it, as one joint
    passes those commuting with its own twist.

    Returns:
        The directions, and the translational sub-assemblies as links (swept over ``H``).
    """
    em = space.em
    model = em.clm.model
    D = space.twist_scale
    cands, links = [], []
    for end in range(1, model.njoints):
        way: list[int] = []
        start = model.parents[end]
        while start != 0 and len(way) < MAX_CLUSTER - 1:
            way.insert(0, start)
            start = model.parents[start]  # down to the base (0): a whole limb
            found = _assembly(space, way, start, end)
            if found is None:
                continue
            inside, roots = found
            h, F0, n_generated = motions.algebra(start, end, pin.SE3.Identity())
            if h.shape[1] >= n_generated:
                continue  # the loops imply nothing here
            label = f"{'base' if start == 0 else model.names[start]}..{model.names[end]}"
            what = f"moves through {label} (its loops keep it {_motion_name(h)})"
            grid: Iterable[tuple[float, ...]] = ()
            if np.linalg.matrix_rank(h[3:], ALGEBRA_TOL) == 0 and h.shape[1] <= _ASSEMBLY_SWEEP_DIM:
                # a translation group: displacements on a grid (translations up to ~the size)
                grid = itertools.product(_ASSEMBLY_GRID, repeat=h.shape[1])
            Fs = [pin.exp6((h / D[:, None]) @ np.array(c)) * F0 for c in grid]
            link = _assembly_link(space, start, end, inside, roots, Fs, label)
            for d, x in enumerate(centralizer(h).T):
                x = x / D
                v = link.before @ x - link.after @ (F0.inverse().action @ x)
                cands.append(Candidate(label, STEP_CLUSTER, f"{what} ({d + 1})", v, link.own))
            if Fs:
                links.append(link)
    return cands, links


def locked_candidates(space: Space, motions: Motions) -> list[Candidate]:
    """Joints the loops hold at one value (the out-of-plane joint of a ball-closed spatial
    five-bar): such a joint passes every twist from before it to after it, as a sub-assembly its
    loops keep rigid does (:func:`assembly_candidates`, which starts at two joints)."""
    em, home = space.em, space.home
    model = em.clm.model
    D = space.twist_scale
    out = []
    for j in range(1, model.njoints):
        F0 = home.oMpre[j].actInv(home.oMi[j])
        moves = [
            D * pin.log6(joint_displacement(model, d, j) * F0.inverse()).vector
            for d in motions.pose_data
        ]
        if np.abs(moves).max() > ALGEBRA_TOL:
            continue  # it moves: its sweeps hold at generic values
        i = space.block_of[Placement.JOINT, j]
        before, after = space.matrix(i), space.body(j) @ F0.inverse().action
        label = f"{model.names[j]} (its loops hold it at {_coordinate(em, j, F0)})"
        for d, x in enumerate(np.eye(6) / D):
            v = before @ x - after @ x
            out.append(Candidate(model.names[j], STEP_CLUSTER, f"{label} ({d + 1})", v, (i,)))
    return out


def _coordinate(em: ErrorModel, j: int, F0: pin.SE3) -> str:
    """A joint's value at a displacement, for labels: [rad] or [m] along its screw."""
    s = screw(em, j)
    value = float(s @ pin.log6(F0).vector)
    value = 0.0 if abs(value) < ALGEBRA_TOL else value  # rounding of a joint held at zero
    return f"{value:.4g} {'rad' if s[3:].any() else 'm'}"


def _boundary(space: Space, subtree: set[int]) -> list[int]:
    """The frames through which a subtree of joints meets the rest: its closure frames whose
    partner is outside it, and the measured frame when it is in it (frame ids)."""
    em = space.em
    clm = em.clm
    parent = {f: clm.model.frames[f].parentJoint for f in range(clm.model.nframes)}
    out = []
    for c in clm.closures:
        a_in, b_in = parent[c.frame_a_id] in subtree, parent[c.frame_b_id] in subtree
        if a_in != b_in:
            out.append(c.frame_a_id if a_in else c.frame_b_id)
    if parent[clm.measured_frame_id] in subtree:
        out.append(clm.measured_frame_id)
    return out


def subtree_candidates(space: Space, motions: Motions) -> list[Candidate]:
    """Closure-implied subgroups of subtrees: moving everything a joint carries (its subtree) by
    a twist that commutes with the motion the loops leave each frame where the subtree meets the
    rest (a translational platform: every translation) equals moving those frames by constant
    twists: with them, an unidentifiable direction (a Delta's or a 3-RUU's limb moved whole)."""
    em = space.em
    model = em.clm.model
    D = space.twist_scale
    out = []
    for j1 in range(1, model.njoints):
        frames = _boundary(space, _subtree(space, j1))
        if not frames:
            continue
        start = model.parents[j1]
        moves = [
            motions.algebra(start, model.frames[f].parentJoint, model.frames[f].placement)[:2]
            for f in frames
        ]
        z = centralizer(np.hstack([h for h, _ in moves]))
        i = space.block_of[Placement.JOINT, j1]
        label = f"the limb from {model.names[j1]} moved by a twist its loops let through"
        for d, x in enumerate(z.T):
            x = x / D  # a twist of the start body: j1's placement moved on its left
            v = space.matrix(i) @ model.jointPlacements[j1].inverse().action @ x
            for f, (_, F0) in zip(frames, moves, strict=True):
                v = v - space.frame_motion(f) @ (F0.inverse().action @ x)
            out.append(Candidate(model.names[j1], STEP_CLUSTER, f"{label} ({d + 1})", v, (i,)))
    return out


#: Draws of actuator positions tried for the generic poses (a draw out of reach is skipped).
_POSE_DRAWS = 4 * _LOOP_POSES


def generic_poses(em: ErrorModel) -> np.ndarray:
    """(m, nq) generic assembled configurations, m <= :data:`_LOOP_POSES` (empty when none can
    be found): actuators drawn uniformly in half of their range around home (seeded), closed by
    the forward kinematics from home on home's assembly mode."""
    clm = em.clm
    rng = np.random.default_rng(0)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.25 * (lim[:, 1] - lim[:, 0])
    out: list[np.ndarray] = []
    for _ in range(_POSE_DRAWS):
        a = np.clip(home + rng.uniform(-half, half), lim[:, 0], lim[:, 1])
        try:
            out.append(solve_forward_kinematics(clm, a).q)
        except PrruError:  # out of reach, or another assembly mode: the others decide
            continue
        if len(out) == _LOOP_POSES:
            break
    return np.array(out).reshape(-1, clm.nq)
