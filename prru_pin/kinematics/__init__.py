"""Closed-loop kinematics: loop closure, forward and inverse kinematics, velocity, workspace.

Conventions:

- ``q``: (nq,) joint configuration [m for prismatic, rad for revolute], Pinocchio's order; prru_pin
  models have one coordinate per joint, so ``q`` and the tangent ``v`` share indices.
- The closure residual of a closure is its type's function of ``aMb = oMa^-1 oMb``
  (:mod:`prru_pin.closures`; a 6-D closure's is ``log6(aMb)``, a twist in frame_a, linear part
  first [m], then angular [rad]). All closures are stacked, (n_constraints,), rows
  ``clm.constraint_rows``.
- The closure system may be overconstrained (more equations than passive joints, or dependent
  rows: planar mechanisms, parallelograms): the solvers then take least-squares (minimum-norm)
  steps, and the assembly mode is the sign of a reduced determinant (see
  :func:`solve_forward_kinematics`).
- Closure solves run in the compiled solver (``_kernel``, ``Workspace.kernel``) where it
  applies and in Python otherwise (``PRRU_PIN_COMPILED=0`` forces Python): the same rules, one
  :class:`NewtonPolicy` (:data:`NEWTON_POLICY`), the same solutions (tests/test_kernel.py); what
  the compiled one does not close, Python solves from the same guess.
- ``oMplatform``: the measured frame in ``base`` (Pinocchio's world).
- Platform twists are in the measured frame's LOCAL frame (linear, angular) unless stated.
- Pose components used as inverse-kinematics targets: ``x, y, z`` = position of the measured frame
  in ``base`` [m]; ``rx, ry, rz`` = rotation vector ``log3(oRplatform)`` in ``base`` [rad].

One idea per private module, re-exported here:

- ``_policy``: :class:`NewtonPolicy`, the tolerances and limits both closure solvers read;
- ``_results``: the typed results (:class:`ForwardKinematics`, :class:`InverseKinematics`,
  :class:`Conditioning`, :class:`WorkspaceSamples`, :class:`KinematicState`,
  :class:`ClosureState`, :class:`ClosureFrames`);
- ``_state``: the per-model :class:`Workspace` (Pinocchio data, cached linearisations, the
  compiled solver) and :func:`workspace`, for the solvers only;
- ``_kernel``: the compiled (numba) closure solver, its model arrays a named tuple
  (``KernelModel``);
- ``_frames``: a configuration's frames as values for the tiers above
  (:func:`kinematic_state`, :func:`kinematic_states`, :func:`closure_state`,
  :func:`compiled_local_twist_jacobians`);
- ``_closure``: the closure residual and Jacobian, the Newton matrices, the assembly mode, the
  Newton solve of the passive joints, :func:`solve_closure`;
- ``_forward``: :func:`solve_forward_kinematics` (direct Newton, else continuation),
  :func:`assemble_home`, :func:`measured_pose`;
- ``_batch``: many rows: :func:`solve_forward_kinematics_batch`, blocks, :class:`WarmStarts`;
- ``_task``: inverse-kinematics tasks (:func:`pose_components`, :func:`default_task`);
- ``_inverse``: :func:`solve_inverse_kinematics`;
- ``_velocity``: :func:`platform_jacobian`, :func:`conditioning`;
- ``_sampling``: :func:`sample_workspace`, :func:`mechanism_size`.
"""

from ..conventions import POSE_COMPONENTS
from ._batch import (
    BLOCK_ROWS,
    WarmStarts,
    row_blocks,
    solve_forward_kinematics_batch,
    solve_forward_kinematics_blocks,
)
from ._closure import closure_jacobian, closure_residual, linearize_closure, solve_closure
from ._forward import FK_MAX_STEPS, assemble_home, measured_pose, solve_forward_kinematics
from ._frames import (
    closure_state,
    compiled_local_twist_jacobians,
    kinematic_state,
    kinematic_states,
)
from ._inverse import IK_MAX_STEPS, IK_RESTARTS, solve_inverse_kinematics
from ._policy import CLOSURE_TOL, NEWTON_POLICY, NewtonPolicy
from ._results import (
    ClosureFrames,
    ClosureState,
    Conditioning,
    ForwardKinematics,
    InverseKinematics,
    KinematicState,
    WorkspaceSamples,
)
from ._sampling import mechanism_size, sample_workspace
from ._state import COMPILED_ENV, LOCAL, Workspace, workspace
from ._task import DEFAULT_TASK, default_task, pose_components
from ._velocity import conditioning, platform_jacobian

__all__ = [
    "BLOCK_ROWS",
    "CLOSURE_TOL",
    "COMPILED_ENV",
    "DEFAULT_TASK",
    "FK_MAX_STEPS",
    "IK_MAX_STEPS",
    "IK_RESTARTS",
    "LOCAL",
    "NEWTON_POLICY",
    "POSE_COMPONENTS",
    "ClosureFrames",
    "ClosureState",
    "Conditioning",
    "ForwardKinematics",
    "InverseKinematics",
    "KinematicState",
    "NewtonPolicy",
    "WarmStarts",
    "Workspace",
    "WorkspaceSamples",
    "assemble_home",
    "closure_jacobian",
    "closure_residual",
    "closure_state",
    "compiled_local_twist_jacobians",
    "conditioning",
    "default_task",
    "kinematic_state",
    "kinematic_states",
    "linearize_closure",
    "measured_pose",
    "mechanism_size",
    "platform_jacobian",
    "pose_components",
    "row_blocks",
    "sample_workspace",
    "solve_closure",
    "solve_forward_kinematics",
    "solve_forward_kinematics_batch",
    "solve_forward_kinematics_blocks",
    "solve_inverse_kinematics",
    "workspace",
]
