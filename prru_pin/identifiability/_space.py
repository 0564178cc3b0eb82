"""The error space of the derivation: the model's geometry at home, the map from twists of the
blocks' frames to parameter vectors, and the candidate directions the steps find in it."""

from __future__ import annotations

from collections.abc import Sequence, Set
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..error_model import ErrorModel, ParameterBlock, Placement

#: The steps of the derivation, as recorded in :class:`NullDirection` and
#: :class:`RemovedParameter` (``step``).
STEP_COMMUTING, STEP_OFFSET, STEP_CLUSTER, STEP_DEVICE = 1, 2, 3, 4
#: What each step means, for reports.
STEP_DESCRIPTIONS = {
    STEP_COMMUTING: "commutes with the joint's twist",
    STEP_OFFSET: "absorbs the zero offset of a passive joint",
    STEP_CLUSTER: "absorbed by a passive joint cluster or by the loops",
    STEP_DEVICE: "base frame, taken up by the device registration",
}


# --------------------------------------------------------------------------- the model at home
@dataclass(frozen=True)
class Home:
    """The model's geometry at home, in ``base``.

    Attributes:
        oMi: each joint's frame (after its motion).
        oMpre: each joint's frame before its motion, where its placement error acts.
        oMf: each frame.
        children: child joints of each joint (0: the universe).
        size: [m] the mechanism's size (largest distance between two joint origins, >= 1 mm),
            the length scale of twists in the tolerance tests.
    """

    oMi: tuple[pin.SE3, ...]
    oMpre: tuple[pin.SE3, ...]
    oMf: tuple[pin.SE3, ...]
    children: tuple[tuple[int, ...], ...]
    size: float


def home_geometry(em: ErrorModel) -> Home:
    model = em.clm.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, em.clm.q_home)
    oMi = tuple(pin.SE3(M) for M in data.oMi)
    pre = [pin.SE3.Identity()] + [
        oMi[model.parents[j]] * model.jointPlacements[j] for j in range(1, model.njoints)
    ]
    children = tuple(
        tuple(k for k in range(1, model.njoints) if model.parents[k] == j)
        for j in range(model.njoints)
    )
    origins = np.array([M.translation for M in oMi])
    spread = np.linalg.norm(origins[:, None] - origins[None], axis=-1).max(initial=0.0)
    return Home(oMi, tuple(pre), tuple(pin.SE3(M) for M in data.oMf), children, max(spread, 1e-3))


def screw(em: ErrorModel, jid: int) -> np.ndarray:
    """(6,) joint jid's unit twist in its own frame (linear first)."""
    name = em.clm.model.names[jid]
    axis, z = em.clm.joint_axis(name), np.zeros(3)
    return np.r_[z, axis] if em.clm.joint_kind(name) == "revolute" else np.r_[axis, z]


def joint_displacement(model: pin.Model, data: pin.Data, jid: int) -> pin.SE3:
    """Joint jid's displacement at a configuration (``data`` after forward kinematics): its frame
    after its motion seen from its frame before it."""
    return (data.oMi[model.parents[jid]] * model.jointPlacements[jid]).actInv(data.oMi[jid])


# --------------------------------------------------------------------------- twists -> parameters
class Space:
    """Twists of the blocks' frames -> parameter vectors.

    A twist of a block's frame is first seen through the block's natural components (all six for
    a joint placement; a closure frame's and the measured frame's what their closure or
    measurement sees, the rest being invisible): the *natural* vector. A redundant closure system
    keeps an admissible subspace of them (single components, and coupled parameters whose
    dependent components follow: :attr:`prru_pin.error_model.ErrorModel.coupling`); a natural
    vector is a parameter vector when it lies in that subspace (:meth:`outside` is zero), its
    parameters then its entries at the parameters' own components (:meth:`parameters`).
    """

    def __init__(self, em: ErrorModel, home: Home):
        self.em, self.home = em, home
        self.block_of = {(b.placement, b.index): i for i, b in enumerate(em.blocks)}
        maps: list[np.ndarray] = []
        rows: list[slice] = []
        pivot_rows: dict[int, int] = {}  # parameter -> the natural entry of its own component
        lifts: list[np.ndarray] = []  # per natural entry: the parameters' share of it
        start = 0
        for k, b in enumerate(em.blocks):
            m = self._natural_map(b)
            maps.append(m)
            rows.append(slice(start, start + len(m)))
            comps = [int(np.argmax(np.abs(r))) for r in m]
            for r, c in enumerate(comps):
                lift = np.zeros(em.n)
                if b is em.measured_block:  # never restricted nor coupled: entry r is its r-th
                    lift[b.start + r] = 1.0
                elif em.coupling is not None:
                    lift = em.coupling[6 * k + c].copy()
                elif c in b.components:
                    lift[b.start + b.components.index(c)] = 1.0
                if b is em.measured_block or c in b.components:
                    pivot_rows[
                        b.start + (r if b is em.measured_block else b.components.index(c))
                    ] = start + r
                lifts.append(lift)
            start += len(m)
        self.maps, self.rows, self.n_natural = maps, rows, start
        self.kept = np.array([pivot_rows[i] for i in range(em.n)], dtype=np.int64)
        self.dropped = np.setdiff1d(np.arange(start), self.kept).astype(np.int64)
        # unit scale for tolerance tests: lengths divided by the mechanism's size
        self.twist_scale = np.r_[np.full(3, 1 / home.size), np.ones(3)]
        linear = [np.abs(m[:, :3]).sum(axis=1) > 0 for m in maps]
        self.row_scale = np.where(np.concatenate(linear), 1 / home.size, 1.0)
        # natural vector of the parameters (n_natural, n), unit scale: a natural vector v is one
        # of parameters when v = lift @ v[kept]
        lift_si = np.array(lifts).reshape(start, em.n)
        self.lift = self.row_scale[:, None] * lift_si / self.row_scale[self.kept][None, :]

    def outside(self, V: np.ndarray) -> np.ndarray:
        """The part of unit-scale natural vectors (rows: natural entries) that no parameter
        vector carries: zero for an admissible direction."""
        return V - self.lift @ V[self.kept]

    def _natural_map(self, b: ParameterBlock) -> np.ndarray:
        em = self.em
        if b is em.measured_block:
            return em.kind.block_map()
        if b.placement is Placement.JOINT:
            return np.eye(6)
        for c in em.clm.closures:
            if b.index == c.frame_b_id:
                return np.eye(6)[list(c.anchor_components)]
            if b.index == c.frame_a_id:
                return np.eye(6)[list(c.frame_a_components)]
        return np.eye(6)[list(b.components)]

    def vector(self, twists: Sequence[tuple[int, np.ndarray]]) -> np.ndarray:
        """(n_natural,) natural vector of (block index, twist of its frame) pairs (summed)."""
        out = np.zeros(self.n_natural)
        for i, tw in twists:
            out[self.rows[i]] += self.maps[i] @ tw
        return out

    def matrix(self, block: int) -> np.ndarray:
        """(n_natural, 6) the natural vector of a twist on one block."""
        out = np.zeros((self.n_natural, 6))
        out[self.rows[block]] = self.maps[block]
        return out

    def parameters(self, natural: np.ndarray) -> np.ndarray:
        """The parameter vector(s) of natural vector(s) (rows: natural entries)."""
        return natural[self.kept]

    def carried(self, jid: int) -> list[tuple[int, np.ndarray, int]]:
        """Blocks carried directly by joint jid, with the (6, 6) map of a left factor ``exp(c)``
        in joint jid's frame into the twist of the block's frame that cancels it, and the frame
        carried (-1 for a joint placement; a closure's frame_a for its frame_b's block)."""
        em, home = self.em, self.home
        model = em.clm.model
        out = []
        for k in home.children[jid]:
            # exp(c) M_k = M_k exp(Ad(M_k^-1) c): cancel with d_k = -Ad(M_k^-1) c
            out.append(
                (self.block_of[Placement.JOINT, k], -model.jointPlacements[k].inverse().action, -1)
            )
        for i, b in enumerate(em.blocks):
            if b.placement is Placement.FRAME and model.frames[b.index].parentJoint == jid:
                # exp(c) jMf = jMf exp(Ad(fMj) c)
                out.append((i, -model.frames[b.index].placement.inverse().action, b.index))
        for c in em.clm.closures:
            if model.frames[c.frame_a_id].parentJoint != jid:
                continue
            # frame_a moved by exp(x) equals frame_b moved by exp(-Ad(bMa) x) in every component
            # the closure gives frame_a no block for (common to both frames, or invisible):
            # cancelled on frame_b's block
            rest = np.diag([0.0 if k in c.frame_a_components else 1.0 for k in range(6)])
            bMa = home.oMf[c.frame_b_id].actInv(home.oMf[c.frame_a_id])
            aMj = model.frames[c.frame_a_id].placement.inverse()
            ib = self.block_of[Placement.FRAME, c.frame_b_id]
            out.append((ib, bMa.action @ rest @ aMj.action, c.frame_a_id))
        return out

    def frame_motion(self, fid: int) -> np.ndarray:
        """(n_natural, 6) the natural vector of frame fid moved by a right factor ``exp(y)``: its
        own block, and for a closure's frame_a the components it has no block for, as frame_b
        moved the other way."""
        em, home = self.em, self.home
        out = np.zeros((self.n_natural, 6))
        own = self.block_of.get((Placement.FRAME, fid))
        if own is not None:
            out[self.rows[own]] = self.maps[own]
        for c in em.clm.closures:
            if c.frame_a_id == fid:
                rest = np.diag([0.0 if k in c.frame_a_components else 1.0 for k in range(6)])
                bMa = home.oMf[c.frame_b_id].actInv(home.oMf[fid])
                b = self.block_of[Placement.FRAME, c.frame_b_id]
                out[self.rows[b]] -= self.maps[b] @ bMa.action @ rest
        return out

    def body(self, jid: int, exclude: Set[int] = frozenset()) -> np.ndarray:
        """(n_natural, 6) the natural vector of a right factor ``exp(y)`` on joint jid's frame
        (after its motion): every block it carries moved by ``y`` (not the frames ``exclude``)."""
        out = np.zeros((self.n_natural, 6))
        for i, m, frame in self.carried(jid):
            if frame not in exclude:
                out[self.rows[i]] -= self.maps[i] @ m
        return out


@dataclass(frozen=True)
class Candidate:
    """A null direction as a natural vector, before admissibility and pivoting.

    Attributes:
        joint, step, component: as :class:`NullDirection`.
        natural: (n_natural,) the direction.
        prefer: blocks whose parameters it should remove first (its own joint's, for step 1).
    """

    joint: str
    step: int
    component: str
    natural: np.ndarray
    prefer: tuple[int, ...] = ()
