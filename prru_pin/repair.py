"""Repairing rounded geometry: the nearest assemblable robot to loops that do not quite close.

An exporter that writes 6 significant digits (onshape, CAD tools) leaves an overconstrained
closure system (a planar mechanism closed by 6-D closures, parallelograms, a spherical linkage)
inconsistent by ~1e-6: no configuration closes its loops to the solver's tolerance
(:data:`prru_pin.kinematics.CLOSURE_TOL`), and :func:`prru_pin.loading.load_model` loads it with a
warning and a caution that the solvers refuse it. :func:`repair_geometry` projects the geometry
onto the nearest one that assembles:

- the unknowns are the complete error model's parameters (every joint placement, closure anchor
  and the measured frame, all six components: the admissible restriction of
  :func:`prru_pin.error_model.build_error_model` keeps only errors under which consistent loops
  stay consistent, the very ones that cannot make inconsistent loops consistent) and the passive
  joints at home and at a few seeded generic poses (actuators held);
- Gauss-Newton on the stacked closure residual: each step eliminates the passive joints (the
  residual's part outside the range of each pose's passive closure Jacobian is what only the
  parameters can remove) and takes the minimum-norm parameter vector of the linearised system,
  unit-scaled (a rotation counts as the displacement it makes at the robot's size, see
  :func:`repair_geometry`), so the change is the smallest that closes the loops;
- it stops when every pose closes to a tenth of the solver's tolerance.

The repaired model is ``em.apply(parameters)`` (its home closed by the kinematics), without the
inconsistency caution. Python::

    clm = load_model("exported.urdf")  # PrruWarning: inconsistent loops ... residual 1.7e-06
    fix = repair_geometry(clm)
    print(fix.table())  # parameter, change, unit; residual before and after
    clm = fix.model

CLI: ``--repair-geometry`` on every command that loads a model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from .error_model import ErrorModel, ParameterBlock, Placement, chain_exp
from .exceptions import AssemblyModeError, ConvergenceError, InvalidValueError
from .kinematics import CLOSURE_TOL, LOCAL, linearize_closure, solve_forward_kinematics
from .loading import ROUNDING_LEVEL
from .measures import measurement_kind
from .model import CAUTION_INCONSISTENT, ClosedLoopModel

#: Generic poses (besides home) the loops are closed at by default, actuators drawn in a quarter
#: of their range about home (seeded): the consistency of a redundant system is a property of its
#: geometry, which one pose does not pin down (a planar five-bar closed at home only may still be
#: tilted elsewhere).
DEFAULT_POSES = 3
#: Gauss-Newton iterations: the residual is at rounding level, so each step gains ~6 digits.
_MAX_ITERATIONS = 20
#: Rounds of fresh poses the repaired geometry is checked at (each round's unclosed poses join
#: the closed ones): a Delta's parallelograms need ~8 poses before they are consistent everywhere.
_CHECK_ROUNDS = 4
#: Gauss-Newton steps on the passive joints that bring a pose to its least-squares closure.
_POLISH_STEPS = 3
#: Closure residual [m or rad] every pose is closed to: below the solver's tolerance, so that the
#: repaired model's forward kinematics closes where this did.
_TARGET = 0.1 * CLOSURE_TOL
#: Singular values of the parameter system below this fraction of the largest are dropped in the
#: minimum-norm step (directions that move no loop: rounding noise, not a repair).
_RCOND = 1e-10
#: A parameter change smaller than this [m or rad] is no change (the table leaves it out).
_NEGLIGIBLE = 1e-15


@dataclass(frozen=True, eq=False)
class GeometryRepair:
    """The smallest parameter change that closes a model's loops (see :func:`repair_geometry`).

    Attributes:
        model: the repaired model, its home assembled (``error_model.apply(parameters)``).
        error_model: the complete error model the change is expressed in (every component).
        parameters: (n,) [m, rad] the change, in ``error_model``'s order.
        residual_before: largest least-squares closure residual [m or rad] of the original
            geometry over the configurations (home, then the generic poses).
        residual_after: the same on the repaired geometry.
        configurations: (k, nq) [m or rad] the configurations closed on the repaired geometry
            (home first).
        iterations: Gauss-Newton iterations spent.
    """

    model: ClosedLoopModel
    error_model: ErrorModel
    parameters: np.ndarray
    residual_before: float
    residual_after: float
    configurations: np.ndarray
    iterations: int

    def changes(self) -> list[tuple[str, float, str]]:
        """``(parameter name, change, unit)`` of every parameter the repair moves, largest
        first (translations [m] and rotations [rad] ranked alike)."""
        em = self.error_model
        rows = [
            (name, float(v), unit)
            for name, v, unit in zip(em.names, self.parameters, em.units, strict=True)
            if abs(v) > _NEGLIGIBLE
        ]
        return sorted(rows, key=lambda r: -abs(r[1]))

    def notes(self) -> list[str]:
        """One line for the residuals, then one per parameter moved (the CLI's notes)."""
        lines = [
            f"geometry repaired: closure residual {self.residual_before:.2e} -> "
            f"{self.residual_after:.2e} (m or rad) at home and {len(self.configurations) - 1} "
            f"generic poses; {len(self.changes())} parameters moved "
            f"(largest {max((abs(c[1]) for c in self.changes()), default=0.0):.2e})"
        ]
        lines += [f"repair {name}: {change:+.3e} {unit}" for name, change, unit in self.changes()]
        return lines

    def table(self) -> str:
        """The parameters moved as a text table (parameter, change, unit), residuals first."""
        head = self.notes()[0]
        rows = [f"  {name:<40} {change:+.3e} {unit}" for name, change, unit in self.changes()]
        return "\n".join([head, f"  {'parameter':<40} {'change':>10} unit", *rows])


def repair_geometry(
    clm: ClosedLoopModel, *, poses: int = DEFAULT_POSES, seed: int = 0
) -> GeometryRepair:
    """The least-squares projection of a model's geometry onto the nearest assemblable one.

    The minimum-norm change of the complete error model's parameters that closes the loops at
    home and at ``poses`` generic poses (actuators held) to a tenth of
    :data:`prru_pin.kinematics.CLOSURE_TOL` (see the module). Norm: translations in m, rotations
    in rad times the robot's size (the largest distance of a joint from the base at home, at
    least 1 cm), so a rotation counts as the displacement it makes at the robot's scale. The
    repair of a model whose loops already close (or that has none) moves no parameter.

    Args:
        clm: the model (typically loaded with a caution ``inconsistent loops``).
        poses: generic poses besides home (actuators in a quarter of their range about home).
        seed: seed of ``np.random.default_rng`` for those poses.

    Returns:
        The repair: the repaired model, the change parameter by parameter, the residuals.

    Raises:
        InvalidValueError: ``poses`` < 0.
        ConvergenceError: the loops do not close within the iterations (the inconsistency is no
            rounding: the closures contradict each other).
    """
    if int(poses) < 0:
        raise InvalidValueError("poses", poses, "an integer >= 0")
    em = _complete_error_model(clm)
    home = _least_squares(clm, np.array(clm.q_home, dtype=float)) if clm.closures else clm.q_home
    qs = [np.array(home), *_poses(clm, int(poses), seed, unclosed_only=False)]
    scale = _parameter_scale(clm, em)
    x, before, after, iterations = np.zeros(em.n), math.nan, math.inf, 0
    for check in range(_CHECK_ROUNDS + 1):
        x, err, it = _close(em, scale, x, qs)
        before = err[0] if check == 0 else before
        after, iterations = err[-1], iterations + it
        repaired = em.apply(scale * x)
        # the loops close at these poses; fresh ones say whether the geometry is consistent
        unclosed = _poses(repaired, int(poses), seed + 1 + check, unclosed_only=True)
        if not unclosed:
            break
        qs += unclosed
    else:
        raise ConvergenceError(
            "geometry repair",
            after,
            iterations,
            _TARGET,
            hint=f"the loops close at {len(qs) - len(unclosed)} poses but not at "
            f"{len(unclosed)} fresh ones after {_CHECK_ROUNDS} rounds: the closures' consistency "
            "is no rounding; check their frames",
        )
    repaired = replace(
        repaired,
        cautions=tuple(c for c in repaired.cautions if not c.startswith(CAUTION_INCONSISTENT)),
    )
    return GeometryRepair(repaired, em, scale * x, before, after, np.array(qs), iterations)


def _close(
    em: ErrorModel, scale: np.ndarray, x: np.ndarray, qs: list[np.ndarray]
) -> tuple[np.ndarray, list[float], int]:
    """Gauss-Newton from the scaled parameters ``x`` until every configuration of ``qs``
    (updated in place) closes to :data:`_TARGET`: (x, the largest residual at each iteration,
    iterations).

    Raises:
        ConvergenceError: not closed within :data:`_MAX_ITERATIONS`.
    """
    errors: list[float] = []
    for it in range(_MAX_ITERATIONS + 1):
        model = em.perturbed_model(scale * x)
        systems = [_closure_system(em, model, scale * x, q) for q in qs]
        errors.append(max(float(np.max(np.abs(r), initial=0.0)) for r, _, _ in systems))
        if errors[-1] <= _TARGET:
            return x, errors, it
        if it < _MAX_ITERATIONS:
            x = _gauss_newton_step(em.clm, systems, scale, x, qs)
    raise ConvergenceError(
        "geometry repair",
        errors[-1],
        _MAX_ITERATIONS,
        _TARGET,
        hint="the loops contradict each other beyond rounding: check the closures' frames",
    )


def _complete_error_model(clm: ClosedLoopModel) -> ErrorModel:
    """The error model with every component of every placement (pose measure): joints in
    Pinocchio order, closure anchors (frame_b's, then frame_a's own components), the measured
    frame, as :func:`prru_pin.error_model.build_error_model` orders them before its admissible
    restriction."""
    kind = measurement_kind("pose")
    labels = ("vx", "vy", "vz", "wx", "wy", "wz")
    blocks: list[ParameterBlock] = []

    def add(name: str, placement: Placement, index: int, comps: tuple[int, ...]) -> None:
        start = blocks[-1].start + blocks[-1].size if blocks else 0
        blocks.append(
            ParameterBlock(name, placement, index, start, comps, tuple(labels[c] for c in comps))
        )

    for jid in range(1, clm.model.njoints):
        add(clm.model.names[jid], Placement.JOINT, jid, tuple(range(6)))
    for c in clm.closures:
        add(c.frame_b, Placement.FRAME, c.frame_b_id, tuple(c.anchor_components))
        if c.frame_a_components:
            add(c.frame_a, Placement.FRAME, c.frame_a_id, tuple(c.frame_a_components))
    add(clm.measured_frame, Placement.FRAME, clm.measured_frame_id, tuple(kind.block_components))
    return ErrorModel(clm, kind, tuple(blocks))


def _parameter_scale(clm: ClosedLoopModel, em: ErrorModel) -> np.ndarray:
    """(n,) [m per scaled unit] 1 for a translation, 1 / size for a rotation (see
    :func:`repair_geometry`)."""
    data = clm.model.createData()
    pin.forwardKinematics(clm.model, data, clm.q_home)
    size = max([0.01, *(float(np.linalg.norm(M.translation)) for M in data.oMi)])
    return np.array([1.0 if unit == "m" else 1.0 / size for unit in em.units])


def _poses(clm: ClosedLoopModel, n: int, seed: int, *, unclosed_only: bool) -> list[np.ndarray]:
    """Up to ``n`` generic configurations (actuators seeded in a quarter of their range about
    home), each near its least-squares closure (forward kinematics closed to the rounding level);
    ``unclosed_only``: only those whose loops do not close to the solver's tolerance."""
    if not clm.closures:
        return []
    rng = np.random.default_rng(seed)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.25 * (lim[:, 1] - lim[:, 0])
    qs = []
    for _ in range(n):
        a = np.clip(home + rng.uniform(-half, half), lim[:, 0], lim[:, 1])
        try:
            if unclosed_only:
                try:
                    solve_forward_kinematics(clm, a)
                    continue  # closes: nothing to repair there
                except ConvergenceError:
                    pass
            fk = solve_forward_kinematics(clm, a, clm.q_home, tol=ROUNDING_LEVEL)
        except (ConvergenceError, AssemblyModeError):
            continue  # out of reach: home and the other poses decide
        qs.append(_least_squares(clm, np.array(fk.q, dtype=float)))
    return qs


def _least_squares(clm: ClosedLoopModel, q: np.ndarray) -> np.ndarray:
    """``q`` with its passive joints moved to the least-squares closure (Gauss-Newton steps; the
    residual is at rounding level, so a few reach rounding of its stationary point): the
    residual the repair starts from is the geometry's, not the solver's tolerance."""
    for _ in range(_POLISH_STEPS):
        res, jac = linearize_closure(clm, q)
        q[clm.passive_idx] -= np.linalg.lstsq(jac[:, clm.passive_idx], res, rcond=None)[0]
    return q


def _closure_system(
    em: ErrorModel, model: pin.Model, params: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closure residual (n_eq,) [m, rad], its Jacobian (n_eq, nv) in q and (n_eq, n) in the
    parameters, on ``model`` (the nominal one moved by ``params``) at q.

    Each closure's rows differentiate its residual for right perturbations: ``xi = v_b -
    Ad(bMa) v_a`` in frame_b, the joints' velocities through the frame Jacobians, the joint
    placements through the kinematic regressors, frame_b's block directly and frame_a's block
    as ``-Ad(bMa)`` of it (as the error model's identification Jacobian).
    """
    clm = em.clm
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    n_joint = 6 * (model.njoints - 1)
    res = np.zeros(clm.n_constraints)
    G_q = np.zeros((clm.n_constraints, model.nv))
    G_local = np.zeros((clm.n_constraints, em.n_local))
    for rows, c, (b_start, a_start) in zip(
        clm.constraint_rows, clm.closures, em.closure_columns, strict=True
    ):
        aMb = data.oMf[c.frame_a_id].actInv(data.oMf[c.frame_b_id])
        res[rows], D = c.linearize(aMb)
        bMa_action = aMb.inverse().action
        Ja = pin.getFrameJacobian(model, data, c.frame_a_id, LOCAL)
        Jb = pin.getFrameJacobian(model, data, c.frame_b_id, LOCAL)
        G_q[rows] = D @ (Jb - bMa_action @ Ja)
        Ra = pin.computeFrameKinematicRegressor(model, data, c.frame_a_id, LOCAL)
        Rb = pin.computeFrameKinematicRegressor(model, data, c.frame_b_id, LOCAL)
        G_local[rows, :n_joint] = D @ (Rb - bMa_action @ Ra)
        G_local[rows, b_start : b_start + 6] = D
        if a_start is not None:
            G_local[rows, a_start : a_start + 6] = -D @ bMa_action
    return res, G_q, chain_exp(em, params, G_local)


def _gauss_newton_step(
    clm: ClosedLoopModel,
    systems: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    scale: np.ndarray,
    x: np.ndarray,
    qs: list[np.ndarray],
) -> np.ndarray:
    """One Gauss-Newton step: the new scaled parameters (minimum norm), ``qs``' passive
    coordinates updated in place.

    Per configuration, with ``U`` an orthonormal basis of the range of the passive closure
    Jacobian and ``P = I - U U^T``: the parameters solve ``P G_p dp = -P r`` (what the passive
    joints cannot absorb), stacked over the configurations, for the minimum norm of ``x + dx``
    (not of the step: the total change stays the smallest); the passive joints then absorb the
    rest, ``G_pas dq = -(r + G_p dp)`` in least squares.
    """
    pas = clm.passive_idx
    blocks, rhs = [], []
    for res, G_q, G_p in systems:
        U, sv, _ = np.linalg.svd(G_q[:, pas], full_matrices=False)
        U = U[:, sv > _RCOND * sv[0]] if len(sv) and sv[0] > 0 else U[:, :0]
        A = G_p * scale
        blocks.append(A - U @ (U.T @ A))
        rhs.append(res - U @ (U.T @ res))
    A = np.vstack(blocks)
    x_new = np.linalg.lstsq(A, A @ x - np.concatenate(rhs), rcond=_RCOND)[0]
    dp = scale * (x_new - x)
    for q, (res, G_q, G_p) in zip(qs, systems, strict=True):
        q[pas] -= np.linalg.lstsq(G_q[:, pas], res + G_p @ dp, rcond=None)[0]
    return x_new


__all__ = ["DEFAULT_POSES", "GeometryRepair", "repair_geometry"]
