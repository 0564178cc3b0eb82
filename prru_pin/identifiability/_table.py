"""The per-joint table of the derivation: which step removed which component of every block."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from .._json import to_json
from ..error_model import ErrorModel, Placement
from ._derivation import MinimalParameters, RemovedParameter, minimal_parameters
from ._space import STEP_CLUSTER, STEP_COMMUTING, STEP_DESCRIPTIONS, STEP_DEVICE, STEP_OFFSET


@dataclass(frozen=True)
class RemovedComponent:
    """One component of a block left out of the minimal set.

    Attributes:
        label: the component (``"vx"`` .. ``"wz"``, ``"x"`` .. for a reflector point).
        step: the derivation step that removed it (:data:`STEP_DESCRIPTIONS`).
        by: the joint (step 1, 2), the cluster's joints (step 3) or ``base`` (step 4).
        reason: the readable direction it was pivoted on.
    """

    label: str
    step: int
    by: str
    reason: str


@dataclass(frozen=True)
class BlockRow:
    """One parameter block of the per-joint table.

    Attributes:
        block: the joint or frame name.
        kind: ``"revolute"``, ``"prismatic"`` or ``"frame"``.
        kept: labels of the components kept in the minimal set (the calibration's unknowns).
        removed: the others, each with the step that removed it.
    """

    block: str
    kind: str
    kept: tuple[str, ...]
    removed: tuple[RemovedComponent, ...]

    def removed_by(self, step: int) -> tuple[RemovedComponent, ...]:
        """The components a given step removed."""
        return tuple(r for r in self.removed if r.step == step)

    def to_dict(self) -> dict:
        """Plain data (JSON-ready)."""
        return {
            "block": self.block,
            "kind": self.kind,
            "kept": list(self.kept),
            "removed": [
                {"component": r.label, "step": r.step, "by": r.by, "reason": r.reason}
                for r in self.removed
            ],
        }


@dataclass(frozen=True)
class IdentifiabilityTable:
    """Which step of the derivation removed which component of every block, and what remains.

    Attributes:
        rows: one per parameter block, in parameter order.
    """

    rows: tuple[BlockRow, ...]

    #: Column headers of :meth:`columns`.
    HEADER = (
        "block",
        "kind",
        "kept",
        "step 1 (commutes with the joint's twist)",
        "step 2 (zero offset of passive joint)",
        "step 3 (passive joint clusters, loops)",
        "step 4 (base frame, to the device)",
    )

    def columns(self) -> list[tuple[str, ...]]:
        """Text cells per row, as :attr:`HEADER`: kept labels, then each step's removed labels
        (steps 2 to 4 with the joint or cluster that removed them), ``-`` when none."""
        out = []
        for row in self.rows:
            steps = []
            for step in (STEP_COMMUTING, STEP_OFFSET, STEP_CLUSTER, STEP_DEVICE):
                rs = row.removed_by(step)
                cells = [r.label if step == STEP_COMMUTING else f"{r.label} ({r.by})" for r in rs]
                steps.append(", ".join(cells) or "-")
            out.append((row.block, row.kind, ", ".join(row.kept) or "-", *steps))
        return out

    def counts(self) -> dict[int, int]:
        """Number of parameters each step removed."""
        out = dict.fromkeys(STEP_DESCRIPTIONS, 0)
        for row in self.rows:
            for r in row.removed:
                out[r.step] += 1
        return out

    def to_dict(self) -> list[dict]:
        """Plain data (JSON-ready): one dict per row."""
        return [row.to_dict() for row in self.rows]

    def to_json(self) -> str:
        """JSON text of :meth:`to_dict`."""
        return to_json(self.to_dict())


def identifiability_table(
    em: ErrorModel,
    minimal: MinimalParameters | None = None,
    device: Sequence[RemovedParameter] = (),
) -> IdentifiabilityTable:
    """The per-joint table of the derivation.

    Args:
        em: the error model.
        minimal: its minimal set (built when None).
        device: parameters further removed for a device frame (``removed_base`` of the
            calibration parameters, step :data:`STEP_DEVICE`).

    Returns:
        One row per parameter block: kept components, and the removed ones with their step.
    """
    minimal = minimal_parameters(em) if minimal is None else minimal
    removed: dict[str, RemovedParameter] = {r.name: r for r in (*minimal.removed, *device)}
    rows = []
    for b in em.blocks:
        kind = em.clm.joint_kind(b.name) if b.placement is Placement.JOINT else "frame"
        kept, gone = [], []
        for label in b.labels:
            r = removed.get(f"{b.name}.{label}")
            if r is None:
                kept.append(label)
            else:
                gone.append(RemovedComponent(label, r.step, r.joint, r.reason))
        rows.append(BlockRow(b.name, kind, tuple(kept), tuple(gone)))
    return IdentifiabilityTable(tuple(rows))
