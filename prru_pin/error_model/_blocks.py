"""The error model's parameter blocks and the model itself (:class:`ErrorModel`)."""

from __future__ import annotations

import dataclasses
import enum
import functools
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..conventions import TWIST_LABELS, TWIST_UNITS
from ..exceptions import InvalidValueError, UnknownNameError
from ..kinematics import (
    assemble_home,
)
from ..measures import MeasurementKind
from ..model import ClosedLoopModel

_ALL = (0, 1, 2, 3, 4, 5)


class Placement(enum.Enum):
    """What a parameter block perturbs."""

    JOINT = "joint"  #: a joint placement ``model.jointPlacements[index]``
    FRAME = "frame"  #: a frame placement ``model.frames[index].placement``


@dataclass(frozen=True)
class ParameterBlock:
    """One placement's error parameters: some components of a twist of that placement.

    Attributes:
        name: joint or frame (link) name.
        placement: what it perturbs (a joint or a frame placement).
        index: Pinocchio joint id or frame id.
        start: index of the block's first entry in the parameter vector.
        components: indices into ``vx, vy, vz, wx, wy, wz`` of its entries (the marker points of
            a measured block whose points are unknown: ``x, y, z`` of each marker, 0 1 2 each).
        labels: the entries' labels (``vx`` .. or ``x, y, z`` for a reflector point,
            ``marker1.x`` .. for unknown marker points).
    """

    name: str
    placement: Placement
    index: int
    start: int
    components: tuple[int, ...]
    labels: tuple[str, ...]

    @property
    def size(self) -> int:
        """Number of entries."""
        return len(self.components)

    @functools.cached_property
    def selector(self) -> np.ndarray:
        """(6, size) the columns of the 6x6 identity for the block's components (read-only)."""
        cols = np.eye(6)[:, list(self.components)]
        cols.setflags(write=False)
        return cols

    @property
    def slice(self) -> slice:
        """The block's entries in a parameter vector."""
        return slice(self.start, self.start + self.size)

    @property
    def units(self) -> tuple[str, ...]:
        """Unit of each entry."""
        return tuple(TWIST_UNITS[c] for c in self.components)

    def twist(self, values: np.ndarray) -> np.ndarray:
        """(6,) the placement twist of the block's entries (zeros elsewhere)."""
        full = np.zeros(6)
        full[list(self.components)] = values
        return full

    def error(self, values: np.ndarray) -> pin.SE3:
        """``exp6`` of the block's twist (an exact translation when it has no rotation)."""
        if len(self.components) == 6:  # the common case, on the hot path of every LM step
            return pin.exp6(values)
        if not self.components:  # a placement whose every error the loops cannot absorb
            return pin.SE3.Identity()
        if max(self.components) < 3:
            return pin.SE3(np.eye(3), self.twist(values)[:3])
        return pin.exp6(self.twist(values))


@dataclass(frozen=True, eq=False)
class ErrorModel:
    """The complete error model of a closed-loop robot and one measurement kind.

    Attributes:
        clm: the nominal model (never mutated).
        kind: the measurement kind (its block of the measured frame, its residual).
        blocks: the parameter blocks, in parameter order.
        coupling: None when every parameter is one component of its block (the blocks' local
            twists are the parameters in :attr:`local_index`'s columns); else ``L``,
            (n_local, n) [m or rad per m or rad]: the blocks' local twists are ``L @ params``,
            each parameter driving its own (pivot) component with coefficient 1 and, for a
            coupled parameter, dependent components of its own or other blocks (module doc).
        admissible: how the closure system's errors were kept, ``"components"`` or
            ``"subspace"`` (:func:`build_error_model`; a square closure system: ``"components"``,
            every component).
    """

    clm: ClosedLoopModel
    kind: MeasurementKind
    blocks: tuple[ParameterBlock, ...]
    coupling: np.ndarray | None = None
    admissible: str = "components"

    @functools.cached_property
    def n(self) -> int:
        """Number of (full) error parameters."""
        return self.blocks[-1].start + self.blocks[-1].size

    @functools.cached_property
    def n_coupled(self) -> int:
        """Number of coupled parameters: those driving more than their own component."""
        if self.coupling is None:
            return 0
        return int(np.sum(np.count_nonzero(self.coupling, axis=0) > 1))

    @property
    def measured_block(self) -> ParameterBlock:
        """The block of the measured frame (the last one)."""
        return self.blocks[-1]

    @functools.cached_property
    def names(self) -> tuple[str, ...]:
        """Parameter names, ``"limb2_r3.wy"`` style; unknown marker points ``"marker1.x"``."""
        points = self.measured_block if self.kind.points_unknown else None
        return tuple(
            label if b is points else f"{b.name}.{label}" for b in self.blocks for label in b.labels
        )

    def measure(self, params: ArrayLike | None) -> MeasurementKind:
        """The measurement kind of the robot ``nominal + params``: ``kind`` with its marker
        points moved by the measured block when they are unknown, else ``kind`` itself.

        Args:
            params: (n,) [m, rad] full parameter vector, or None (nominal).
        """
        if params is None or not self.kind.points_unknown:
            return self.kind
        p = self.check_parameters(params)
        return self.kind.with_points_moved(p[self.measured_block.slice])

    def points_jacobian(
        self, kind: MeasurementKind, dMm: pin.SE3, measured: np.ndarray
    ) -> np.ndarray:
        """(kind.dim, n) d residual / d params of the unknown marker points (zero columns
        elsewhere) at a prediction ``dMm``: what the twist Jacobian does not carry.

        Args:
            kind: :meth:`measure` at the parameters.
            dMm: the predicted measured frame in the device frame.
            measured: (kind.width,) the reading.
        """
        out = np.zeros((kind.dim, self.n))
        if self.kind.points_unknown:
            out[:, self.measured_block.slice] = kind.points_jacobian(dMm, measured)
        return out

    @functools.cached_property
    def units(self) -> tuple[str, ...]:
        """Unit of each parameter (``"m"`` or ``"rad"``)."""
        return tuple(u for b in self.blocks for u in b.units)

    def block(self, name: str) -> ParameterBlock:
        """The block of a joint or frame name."""
        for b in self.blocks:
            if b.name == name:
                return b
        raise UnknownNameError("parameter block", name, [b.name for b in self.blocks])

    def index(self, name: str) -> int:
        """Index of a parameter name (``"limb2_r3.wy"``)."""
        names = self.names
        if name not in names:
            raise UnknownNameError("parameter", name, names)
        return names.index(name)

    @functools.cached_property
    def closure_columns(self) -> tuple[tuple[int, int | None], ...]:
        """Per closure, in closure order: the first local-layout column of its frame_b block and
        of its frame_a block (None for a closure whose frame_a errors are frame_b's)."""
        start = {
            b.index: 6 * k for k, b in enumerate(self.blocks) if b.placement is Placement.FRAME
        }
        return tuple(
            (start[c.frame_b_id], start.get(c.frame_a_id) if c.frame_a_components else None)
            for c in self.clm.closures
        )

    @functools.cached_property
    def local_index(self) -> np.ndarray:
        """(n,) the column of each parameter in the local-twist layout: 6 columns per block, in
        block order (block k's twist component c is column 6 k + c)."""
        return np.array(
            [6 * k + c for k, b in enumerate(self.blocks) for c in b.components], dtype=int
        )

    @functools.cached_property
    def n_local(self) -> int:
        """Number of columns of the local-twist layout (6 per block)."""
        return 6 * len(self.blocks)

    def check_parameters(self, params: ArrayLike) -> np.ndarray:
        """Validate a full parameter vector: (n,) finite."""
        p = np.asarray(params, dtype=float).reshape(-1)
        if p.shape != (self.n,) or not np.isfinite(p).all():
            raise InvalidValueError("parameters", f"shape {p.shape}", f"{self.n} finite values")
        return p

    def local_twists(self, params: np.ndarray) -> np.ndarray:
        """(n_local,) [m, rad] every block's local twist of a full parameter vector (6 per block,
        in block order); unknown marker points move no frame: their block's twist is zero."""
        p = np.asarray(params, dtype=float)
        if self.coupling is not None:
            out = self.coupling @ p
        else:
            out = np.zeros(self.n_local)
            out[self.local_index] = p
        if self.kind.points_unknown:
            out[self.n_local - 6 :] = 0.0
        return out

    def perturbed_model(self, params: np.ndarray) -> pin.Model:
        """A copy of the Pinocchio model with the placements moved by ``params`` (n,) [m, rad]
        (not assembled: see :meth:`apply`)."""
        model = pin.Model(self.clm.model)
        points = self.measured_block if self.kind.points_unknown else None
        twists = self.local_twists(params) if self.coupling is not None else None
        for k, b in enumerate(self.blocks):
            if b is points:
                continue
            if twists is None:
                error = b.error(params[b.slice])
            elif np.any(twists[6 * k : 6 * k + 6]):
                error = pin.exp6(twists[6 * k : 6 * k + 6])
            else:
                continue
            if b.placement is Placement.JOINT:
                model.jointPlacements[b.index] = model.jointPlacements[b.index] * error
            else:
                frame = model.frames[b.index]
                frame.placement = frame.placement * error
                model.frames[b.index] = frame
        return model

    def apply(self, params: ArrayLike) -> ClosedLoopModel:
        """A new closed-loop model with the error parameters applied (the nominal one is kept).

        A point block (position measure) moves the measured frame by ``(x, y, z)`` in its own axes,
        which moves the reflector point by the same vector: the whole calibrated robot then lives
        in the Pinocchio model (and in an exported URDF). Unknown marker points are no part of
        the robot: they are left out (see :meth:`measure`).

        Args:
            params: (n,) [m, rad] full parameter vector.

        Returns:
            The perturbed model; its ``q_home`` is the nominal home closed on the new model.
        """
        p = self.check_parameters(params)
        model = self.perturbed_model(p)
        return assemble_home(dataclasses.replace(self.clm, model=model), self.clm.q_home)


def parameter_blocks(
    clm: ClosedLoopModel, kind: MeasurementKind, keep: dict[tuple[Placement, int], set] | None
) -> tuple[ParameterBlock, ...]:
    """The parameter blocks in parameter order; ``keep`` restricts the components of the
    placements it names (the admissible ones of a redundant closure system)."""
    model = clm.model
    blocks: list[ParameterBlock] = []
    start = 0

    def add(name: str, placement: Placement, index: int, comps, labels=None) -> None:
        nonlocal start
        pairs = list(zip(comps, labels or [TWIST_LABELS[i] for i in comps], strict=True))
        if keep is not None and (placement, index) in keep:
            pairs = [(c, label) for c, label in pairs if c in keep[placement, index]]
        kept, kept_labels = tuple(c for c, _ in pairs), tuple(label for _, label in pairs)
        blocks.append(ParameterBlock(name, placement, index, start, kept, kept_labels))
        start += len(kept)

    for jid in range(1, model.njoints):
        add(model.names[jid], Placement.JOINT, jid, _ALL)
    for c in clm.closures:
        add(c.frame_b, Placement.FRAME, c.frame_b_id, c.anchor_components)
        if c.frame_a_components:
            add(c.frame_a, Placement.FRAME, c.frame_a_id, c.frame_a_components)
    # the measured frame is in no closure: its block is never restricted
    add(
        clm.measured_frame,
        Placement.FRAME,
        clm.measured_frame_id,
        kind.block_components,
        kind.block_labels,
    )
    names = [b.name for b in blocks]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise InvalidValueError(
            "error model",
            f"frames {', '.join(duplicated)} carry two parameter blocks",
            "closures whose frames are distinct links, and a measured frame in no closure",
        )
    return tuple(blocks)
