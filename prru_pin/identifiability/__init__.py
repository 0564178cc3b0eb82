"""Identifiable parameters of the error model: the POE derivation and its numerical check.

Step 1, within a joint: a component ``c`` of ``d_j`` that commutes with the joint's own twist
``S_j`` (``[S_j, c] = 0``) satisfies ``exp(c) exp(S_j q) = exp(S_j q) exp(c)``, so it can be moved
past the joint into every placement that the joint carries (child joints, frames): revolute joints
lose the rotation about and the translation along their axis (2), prismatic joints all translations
and the rotation about the axis (4).

Step 2, across the loops: a passive joint's coordinate is not measured but solved from the closure,
so its zero offset ``d_j = S_j delta`` is absorbed at every pose (one direction per passive joint).

Step 3, what passive joint clusters and the loops absorb beyond that:

- clusters (Herve's displacement subgroups): consecutive passive joints whose screws at home span
  a Lie subalgebra ``g`` of their own dimension (spherical: three revolutes through one point;
  planar: parallel revolutes and prismatics perpendicular to them; cylindrical: a revolute and a
  prismatic on one axis) generate a subgroup ``G``: an error in ``g`` at a placement inside the
  cluster, at the one before it (proximal) or at the one right after it (distal) is undone by the
  cluster's coordinates at every pose;
- absorbed clusters: joints whose screws generate a larger algebra (a U: two intersecting
  revolutes generate every rotation about their centre) act as the whole subgroup when the
  generated directions they lack are already unidentifiable at their distal (or proximal) end: on
  a U-P-S leg the spin about the leg's line moves through the actuated P into the S;
- sweeps: an error before a joint and one after it that add up, for every value of its
  coordinate, to unidentifiable ones: rotations about the U centre before a P and about the S
  centre after it give the translations perpendicular to the leg (a U-P-S leg is a line between
  two points with a length). Decided at generic values and at the values the joint takes at home
  and at generic poses: a loop may hold a joint at a value where the errors before and after it
  become dependent (a ball-closed spatial five-bar keeps its out-of-plane joint at zero);
- joints the loops hold at one value: such a joint passes every twist from before it to after it;
- subgroups left by the loops: a sub-assembly (the bodies between a start body and an end body,
  with the side branches that close on them: a parallelogram's second rod) whose end moves
  relative to its start in a subgroup ``H`` smaller than its joints generate passes the twists
  commuting with ``H``, as one joint does those commuting with its own twist, and is swept over
  ``H`` when ``H`` is a translation group; a whole limb moved by a twist commuting with the
  motions of the frames where it meets the rest likewise (a translational platform, 3-RUU or
  Delta: a limb moved by a translation with its anchor; two parallel revolutes turning by opposite
  angles, a parallelogram: a circular translation). ``H`` is read from the velocities at home and
  the displacements at a few generic assembled poses (seeded): what the loops keep is a property
  of the motion, not of one configuration.

Clusters, absorbed clusters and sweeps are repeated until a round adds nothing independent.

Step 4 (calibration): a device frame identified with the parameters takes up the base frame
(:func:`base_frame_directions`).

Every step is an exact symmetry of the measurement map, so the span of their directions lies in
the null space of the identification Jacobian at every pose (a test checks it at poses the
derivation never saw). A serial chain ends with ``4R + 2P + 6``; a non-overconstrained, fully
actuated parallel robot without clusters gives ``4r + 2p + 6`` over all its joints (60 for the
3-PRRU); a 3-PRS whose S is three revolutes 42, a 6-UPS 66, a Delta-like 3-RUU 48. Position
measurement of one point: the measured frame contributes 3, not 6. When the closures are
redundant, the error model keeps only the errors that let the loops assemble; the unidentifiable
directions are then the admissible combinations of the above. A mechanism whose symmetries these
rules miss (a Tsai 3-UPU) shows as a numerical rank below the analytic count; an analytic count
below the numerical rank is a defect of the error model or of the derivation (directions the data
identify that it calls unidentifiable, :func:`missing_directions`); both are told apart by
:func:`explain_disagreement`.

The whole study of a model, derivation, per-joint table (:func:`identifiability_table`) and rank
study over seeded workspace poses, is one typed report: :func:`report`, whose
:meth:`IdentifiabilityReport.to_dict` is the schema of ``prru-pin identifiability --json``. The
counting formulas of the literature, applied to a model: :func:`literature_counts`.
"""

from ..error_model import RANK_RTOL, unit_columns
from ._derivation import (
    ALL_STEPS,
    MinimalParameters,
    NullDirection,
    RemovedParameter,
    analytic_null_directions,
    base_frame_directions,
    minimal_parameters,
    remove_directions,
)
from ._literature import FormulaCount, literature_counts
from ._rank import (
    Cause,
    Disagreement,
    RankStudy,
    check_identifiable,
    describe_direction,
    explain_disagreement,
    formula_count,
    identifiable_columns,
    missing_directions,
    rank_study,
)
from ._report import SCHEMA_VERSION, IdentifiabilityReport, report
from ._space import STEP_CLUSTER, STEP_COMMUTING, STEP_DESCRIPTIONS, STEP_DEVICE, STEP_OFFSET
from ._table import BlockRow, IdentifiabilityTable, RemovedComponent, identifiability_table

__all__ = [
    "ALL_STEPS",
    "RANK_RTOL",
    "SCHEMA_VERSION",
    "STEP_CLUSTER",
    "STEP_COMMUTING",
    "STEP_DESCRIPTIONS",
    "STEP_DEVICE",
    "STEP_OFFSET",
    "BlockRow",
    "Cause",
    "Disagreement",
    "FormulaCount",
    "IdentifiabilityReport",
    "IdentifiabilityTable",
    "MinimalParameters",
    "NullDirection",
    "RankStudy",
    "RemovedComponent",
    "RemovedParameter",
    "analytic_null_directions",
    "base_frame_directions",
    "check_identifiable",
    "describe_direction",
    "explain_disagreement",
    "formula_count",
    "identifiability_table",
    "identifiable_columns",
    "literature_counts",
    "minimal_parameters",
    "missing_directions",
    "rank_study",
    "remove_directions",
    "report",
    "unit_columns",
]
