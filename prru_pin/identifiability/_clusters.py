"""Step 3 within the chains: passive joint clusters (Herve's displacement subgroups), absorbed
clusters, and sweeps across a joint or a sub-assembly (:class:`Link`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..error_model import ErrorModel, Placement
from ._algebra import generated, null, orth, subgroup_name
from ._space import STEP_CLUSTER, Candidate, Space, joint_displacement, screw

#: Joint values [rad or m] at which a sweep is decided. Its membership conditions are minors of
#: twist matrices, trigonometric polynomials of degree <= 6 in a revolute's angle (polynomials of
#: degree <= 6 in a prismatic's travel): zero at 13 distinct values, they are zero at every value.
#: Irregular values keep clear of the isolated ones where a sum of subspaces degenerates.
_SWEEP_VALUES = np.linspace(-2.9, 3.1, 13) + 0.0137
#: Largest cluster tried: a subgroup of SE(3) has at most 6 dimensions.
MAX_CLUSTER = 6


@dataclass(frozen=True)
class Cluster:
    """Consecutive passive joints and the subgroup they generate.

    Attributes:
        joints: joint ids, proximal first.
        algebra: (6, m) basis of the generated algebra in the proximal frame, SI units (unit-scale
            orthonormal: see :attr:`Space.twist_scale`).
        screws: (m, k) the joints' screws at home in that basis.
        name: Herve's name of the subgroup.
    """

    joints: tuple[int, ...]
    algebra: np.ndarray
    screws: np.ndarray
    name: str

    def label(self, em: ErrorModel) -> str:
        return "+".join(em.clm.model.names[j] for j in self.joints)


def _runs(space: Space) -> list[list[int]]:
    """Maximal chains of passive joints, each inner one carrying the next one and nothing else
    (no other joint, no frame with a block, no closure frame)."""
    em, home = space.em, space.home
    clm = em.clm
    model = clm.model
    passive = {model.getJointId(n) for n in clm.passive_joints}
    frames = {b.index for b in em.blocks if b.placement is Placement.FRAME}
    frames |= {c.frame_a_id for c in clm.closures} | {c.frame_b_id for c in clm.closures}
    bearing = {model.frames[f].parentJoint for f in frames}

    def single_next(j: int) -> int | None:
        kids = home.children[j]
        if j in bearing or len(kids) != 1 or kids[0] not in passive:
            return None
        return kids[0]

    inner = {k for j in passive if (k := single_next(j)) is not None}
    runs = []
    for j in sorted(passive - inner):
        run = [j]
        while (k := single_next(run[-1])) is not None:
            run.append(k)
        runs.append(run)
    return runs


def passive_clusters(space: Space) -> list[Cluster]:
    """Every sub-chain of 2 to 6 joints of a passive run whose screws are independent, with the
    algebra they generate (smallest first)."""
    em, home = space.em, space.home
    D = space.twist_scale
    out = []
    for run in _runs(space):
        for a in range(len(run)):
            for b in range(a + 2, min(len(run), a + MAX_CLUSTER) + 1):
                joints = tuple(run[a:b])
                P = home.oMpre[joints[0]]
                unit = np.column_stack(
                    [D * (P.actInv(home.oMi[j]).action @ screw(em, j)) for j in joints]
                )
                if orth(unit).shape[1] < len(joints):
                    continue  # dependent screws (coaxial revolutes): no subgroup of their number
                g = generated(unit)
                out.append(Cluster(joints, g / D[:, None], g.T @ unit, subgroup_name(g)))
    return sorted(out, key=lambda cl: (cl.algebra.shape[1], len(cl.joints)))


def _cluster_maps(space: Space, cl: Cluster) -> tuple[list[tuple[str, np.ndarray]], np.ndarray]:
    """The (n_natural, m) maps of the algebra's basis into the cluster's placements: (label, map)
    for the proximal and inner placements, and the map into the distal one (what the last joint
    carries)."""
    em, home = space.em, space.home
    names = em.clm.model.names
    P = home.oMpre[cl.joints[0]]
    placements = []
    for j in cl.joints:
        i = space.block_of[Placement.JOINT, j]
        where = "proximal placement" if j == cl.joints[0] else "inner placement"
        M = space.matrix(i) @ home.oMpre[j].actInv(P).action @ cl.algebra
        placements.append((f"{where} {names[j]}", M))
    last = cl.joints[-1]
    distal = space.body(last) @ home.oMi[last].actInv(P).action @ cl.algebra
    return placements, distal


def _absorbed(
    space: Space, Q: np.ndarray, maps: np.ndarray, coefficients: np.ndarray
) -> np.ndarray:
    """(c, a) a basis of the combinations of ``coefficients`` (c columns) whose natural vectors
    ``maps @ coefficients`` lie in span(Q) (Q orthonormal, unit scale)."""
    M = space.row_scale[:, None] * (maps @ coefficients)
    residual = M - Q @ (Q.T @ M)
    return null(residual / max(np.abs(M).max(), 1e-300))


def cluster_candidates(space: Space, cl: Cluster, Q: np.ndarray | None) -> list[Candidate]:
    """The directions of a cluster: every generated direction at each of its placements. For a
    cluster generating more than its joints, only when the directions it lacks are already
    unidentifiable (in span(Q), the directions known so far) at its distal or its proximal end;
    else none."""
    em = space.em
    m, k = cl.screws.shape
    placements, distal = _cluster_maps(space, cl)
    if m > k:
        if Q is None:
            return []
        eye = np.eye(m)
        ends = (distal, placements[0][1])
        if not any(
            orth(np.hstack([_absorbed(space, Q, end, eye), cl.screws])).shape[1] == m
            for end in ends
        ):
            return []
    label = f"{cl.name} cluster {cl.label(em)}"
    own = tuple(space.block_of[Placement.JOINT, j] for j in cl.joints)
    return [
        Candidate(cl.label(em), STEP_CLUSTER, f"{label}, {where} ({d + 1}/{m})", M[:, d], own)
        for where, M in [*placements, ("distal placement", distal)]
        for d in range(m)
    ]


@dataclass(frozen=True)
class Link:
    """A joint, or a sub-assembly between two bodies, with the displacements it can take.

    Moving the sub-assembly rigidly by ``x`` (a twist of body A, the link's start) equals, at a
    displacement ``F`` of body B (the link's end) relative to A, moving what B carries out of it
    by ``Ad(F^-1) x``.

    Attributes:
        before: (n_natural, 6) natural vector of the sub-assembly moved by ``x`` (in A's frame).
        after: (n_natural, 6) natural vector of what B carries out of it moved by ``y``.
        displacements: sampled displacements of B relative to A (a joint: over its coordinate;
            a sub-assembly: over the subgroup its loops keep it in).
        label: for the directions' descriptions.
        own: the blocks its directions should remove first.
    """

    before: np.ndarray
    after: np.ndarray
    displacements: tuple[pin.SE3, ...]
    label: str
    own: tuple[int, ...]


def _link_pairs(space: Space, link: Link, Zb: np.ndarray, Za: np.ndarray) -> np.ndarray:
    """(12, r) unit-scale pairs (x, y): the error x before the link and -y after it add up to
    an unidentifiable one at every displacement ``F`` of the link, ``Ad(F^-1) x - y`` lying in
    ``Ad(F^-1) Zb + Za`` (Zb, Za: unit-scale bases of the unidentifiable errors before and
    after it)."""
    D = space.twist_scale
    rows = []
    for F in link.displacements:
        A = D[:, None] * F.inverse().action / D[None, :]
        span = orth(np.hstack([A @ Zb, Za]))
        rows.append((np.eye(6) - span @ span.T) @ np.hstack([A, -np.eye(6)]))
    return null(np.vstack(rows))


def link_candidates(space: Space, Q: np.ndarray, links: Sequence[Link]) -> list[Candidate]:
    """Errors before and after each link that its motion turns into unidentifiable ones (package
    doc: sweeps, and twists commuting with a sub-assembly's motion); those already in span(Q)
    are left out."""
    inv = np.diag(1 / space.twist_scale)
    out = []
    for link in links:
        Zb = _absorbed(space, Q, link.before, inv)
        Za = _absorbed(space, Q, link.after, inv)
        if not (Zb.shape[1] or Za.shape[1]):
            continue  # only the twists commuting with its motion: step 1, or the centralizer's
        pairs = _link_pairs(space, link, Zb, Za)
        V = link.before @ inv @ pairs[:6] - link.after @ inv @ pairs[6:]
        known = _absorbed(space, Q, V, np.eye(V.shape[1]))
        new = null(known.T) if known.shape[1] else np.eye(V.shape[1])
        for d, a in enumerate(new.T):
            label = f"sweep across {link.label} ({d + 1})"
            out.append(Candidate(link.label, STEP_CLUSTER, label, V @ a, link.own))
    return out


def joint_links(space: Space, configurations: np.ndarray) -> list[Link]:
    """Every joint over its coordinate (absolute values: any home), from its frame before its
    motion to its frame after it, and at the values it takes at assembled configurations.

    A sweep's membership holds at every value but isolated ones, where the errors before and
    after the joint become dependent; a loop can hold a passive joint at such a value at every
    pose (a ball-closed spatial five-bar keeps its out-of-plane joint at zero, where the errors
    before and after it coincide), and the sweep must hold there too.

    Args:
        space: the model's error space.
        configurations: (m, nq) assembled configurations (home, generic poses).
    """
    em = space.em
    model = em.clm.model
    datas = []
    for q in configurations:
        data = model.createData()
        pin.forwardKinematics(model, data, q)
        datas.append(data)
    out = []
    for j in range(1, model.njoints):
        i = space.block_of[Placement.JOINT, j]
        Fs = [pin.exp6(t * screw(em, j)) for t in _SWEEP_VALUES]
        Fs += [joint_displacement(model, d, j) for d in datas]
        out.append(Link(space.matrix(i), space.body(j), tuple(Fs), model.names[j], (i,)))
    return out
