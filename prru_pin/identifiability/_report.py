"""The identifiability study of a model as one typed report: the derivation, the per-joint table,
the rank study over seeded workspace poses and, when they disagree, why."""

from __future__ import annotations

from dataclasses import dataclass

from numpy.typing import ArrayLike

from ..error_model import DEFAULT_ADMISSIBLE, build_error_model
from ..exceptions import InvalidValueError
from ..kinematics import sample_workspace
from ..measures import MeasurementKind
from ..model import ClosedLoopModel
from ._derivation import MinimalParameters, minimal_parameters
from ._rank import Disagreement, RankStudy, explain_disagreement, rank_study
from ._table import IdentifiabilityTable, identifiability_table

#: Version of :meth:`IdentifiabilityReport.to_dict`'s schema (the keys it lists); raised when a
#: key is removed or changes meaning.
SCHEMA_VERSION = 1
#: A disagreement is explained over this many times the study's poses (seed + 1), over the whole
#: actuator range: more poses only raise the numerical rank, so a rank still below the analytic
#: count there is the mechanism's, not the poses'.
RICHER_POSES_FACTOR = 3
#: Workspace poses of the rank study, and their seed, by default (the command line's defaults).
DEFAULT_POSES = 60
DEFAULT_SEED = 0
#: How the minimal condition number is scaled (:attr:`RankStudy.minimal_condition`), for readers.
_CONDITION_SCALING = "columns of the stacked minimal Jacobian scaled to unit norm"


@dataclass(frozen=True)
class IdentifiabilityReport:
    """The identifiability study of one model under one measurement kind.

    Attributes:
        urdf: where the model was read from (:attr:`prru_pin.model.ClosedLoopModel.source`).
        measure: the measurement kind's name.
        poses: workspace poses of the rank study; seed: their seed
            (:func:`prru_pin.kinematics.sample_workspace`).
        error_model_admissible: how a redundant closure system's errors are kept
            (:attr:`prru_pin.error_model.ErrorModel.admissible`); error_model_coupled: its
            coupled parameters.
        measured_block_size: parameters of the measured frame's block (6 pose, 3 point, 3 per
            point of a nest with unknown points): the ``k`` of ``4r + 2p + k``.
        minimal: the minimal parameter set of the derivation (:func:`minimal_parameters`).
        table: which step removed which component of every block (:func:`identifiability_table`).
        study: the numerical check over the poses (:func:`rank_study`).
        disagreement: why the numerical rank and the analytic count differ (a pose set
            :data:`RICHER_POSES_FACTOR` times larger decides), None when they agree.
        schema_version: version of :meth:`to_dict`'s schema (:data:`SCHEMA_VERSION`).
    """

    urdf: str
    measure: str
    poses: int
    seed: int
    error_model_admissible: str
    error_model_coupled: int
    measured_block_size: int
    minimal: MinimalParameters
    table: IdentifiabilityTable
    study: RankStudy
    disagreement: Disagreement | None
    schema_version: int = SCHEMA_VERSION

    @property
    def agree(self) -> bool:
        """The numerical rank equals the analytic count."""
        return self.study.agree

    def to_dict(self) -> dict[str, object]:
        """Plain data (JSON-ready), the schema of ``prru-pin identifiability --json``.

        Keys: ``urdf``, ``measure``, ``poses``, ``parameters_full``, ``error_model_admissible``,
        ``error_model_coupled``, the counts ``identifiable_formula``, ``identifiable_analytic``,
        ``identifiable_numeric``, ``singular_value_gap_decades``, ``null_space_angle_rad``,
        ``minimal_rank``, ``lost_directions``, ``minimal_condition_number`` and
        ``minimal_condition_scaling``, ``measured_block_size``, ``revolute``, ``prismatic``,
        ``singular_values`` (n_full,), ``blocks`` (the table's rows), ``removed_by_step`` (step
        number as text -> count), ``minimal_parameters`` (names), ``agree`` and
        ``disagreement`` (None, or :meth:`Disagreement.to_dict`).
        """
        st = self.study
        return {
            "urdf": self.urdf,
            "measure": self.measure,
            "poses": self.poses,
            "parameters_full": st.n_full,
            "error_model_admissible": self.error_model_admissible,
            "error_model_coupled": self.error_model_coupled,
            "identifiable_formula": st.formula,
            "identifiable_analytic": st.n_analytic,
            "identifiable_numeric": st.numeric_rank,
            "singular_value_gap_decades": st.gap_decades,
            "null_space_angle_rad": st.null_space_angle,
            "minimal_rank": st.minimal_rank,
            "lost_directions": list(st.lost_directions),
            "minimal_condition_number": st.minimal_condition,
            "minimal_condition_scaling": _CONDITION_SCALING,
            "measured_block_size": self.measured_block_size,
            "revolute": st.revolute,
            "prismatic": st.prismatic,
            "singular_values": st.singular_values.tolist(),
            "blocks": self.table.to_dict(),
            "removed_by_step": {str(k): v for k, v in self.table.counts().items()},
            "minimal_parameters": list(self.minimal.names),
            "agree": st.agree,
            "disagreement": None if self.disagreement is None else self.disagreement.to_dict(),
        }


def report(
    clm: ClosedLoopModel,
    measure: str | MeasurementKind = "pose",
    *,
    poses: int = DEFAULT_POSES,
    seed: int = DEFAULT_SEED,
    reflector: ArrayLike | None = None,
    admissible: str = DEFAULT_ADMISSIBLE,
) -> IdentifiabilityReport:
    """The identifiability study of a model: derivation, per-joint table and rank study.

    Args:
        clm: the nominal model.
        measure: a measurement kind or its name (:func:`prru_pin.measures.measurement_kinds`).
        poses: workspace poses of the rank study (:func:`prru_pin.kinematics.sample_workspace`).
        seed: their seed; a disagreement is explained over ``RICHER_POSES_FACTOR * poses`` poses
            drawn with ``seed + 1``.
        reflector: (3,) or (k, 3) [m] nominal reflector point(s) in the measured frame (kinds of
            a point; :func:`prru_pin.error_model.build_error_model`).
        admissible: the error model of a redundant closure system (``build_error_model``).

    Returns:
        The report; :meth:`IdentifiabilityReport.to_dict` is its JSON schema.

    Raises:
        InvalidValueError: ``poses`` not an integer >= 1, a bad reflector or ``admissible``.
        UnknownNameError: unknown measurement kind.
    """
    if isinstance(poses, bool) or not isinstance(poses, int) or poses < 1:
        raise InvalidValueError("poses", poses, "an integer >= 1")
    em = build_error_model(clm, measure, reflector=reflector, admissible=admissible)
    minimal = minimal_parameters(em)
    study = rank_study(em, sample_workspace(clm, poses, seed=seed).q, minimal)
    why = None
    if not study.agree:
        richer = sample_workspace(clm, RICHER_POSES_FACTOR * poses, seed=seed + 1)
        why = explain_disagreement(em, study, richer.q, minimal)
    return IdentifiabilityReport(
        urdf=clm.source,
        measure=em.kind.name,
        poses=poses,
        seed=seed,
        error_model_admissible=em.admissible,
        error_model_coupled=em.n_coupled,
        measured_block_size=em.measured_block.size,
        minimal=minimal,
        table=identifiability_table(em, minimal),
        study=study,
        disagreement=why,
    )
