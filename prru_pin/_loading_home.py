"""The home of a loaded model closed: from the start configuration a file or the caller gives,
at the least-squares point of loops inconsistent at rounding level (with a caution), and checked
for a singular passive closure Jacobian at home and a few generic poses (a caution); see
:func:`prru_pin.loading.load_model`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from dataclasses import replace

import numpy as np

from .exceptions import (
    AssemblyModeError,
    ConvergenceError,
    InvalidValueError,
    PrruWarning,
    UnknownNameError,
)
from .formats.reduction import closest_first
from .kinematics import assemble_home, linearize_closure, solve_forward_kinematics
from .model import CAUTION_INCONSISTENT, CAUTION_SINGULAR, ClosedLoopModel

#: Least-squares closure residual [m or rad] of an overconstrained system that rounded numbers
#: explain (6 significant digits of a 1 m robot leave ~1e-6; kinematics' assembly hint uses the
#: same bound); such a model loads with a warning, a larger one is refused.
ROUNDING_LEVEL = 1e-4
#: The passive closure Jacobian is singular when sigma_min / sigma_max is below this: a joint
#: that the closures do not determine leaves rounding (~1e-16, measured 5e-17 on a finger and a
#: free spin), a well-posed mechanism away from its singularities 1e-3 or more; 1e-10 is far from
#: both.
SINGULAR_RTOL = 1e-10
#: A passive joint is named in a singular direction when its weight in the null space is above
#: this (a free spin has weight 1, rounding leaves 1e-15).
_NULL_WEIGHT = 1e-6
#: Generic poses (besides home) the singularity check runs forward kinematics at, in a quarter of
#: the actuator range about home, seeded (a structural singularity shows at any pose).
_SINGULARITY_POSES = 2
#: Gauss-Newton iterations of the least-squares home of inconsistent loops (it converges in a few:
#: the residual is at rounding level, so Gauss-Newton is nearly Newton).
_LEAST_SQUARES_ITERATIONS = 30
#: Least-squares stationarity: |J_p^T r| below this fraction of |J_p| |r| (as kinematics' hint).
_STATIONARY_RTOL = 1e-6


def start_configuration(clm: ClosedLoopModel, start: dict[str, float]) -> np.ndarray | None:
    """(nq,) [m or rad] the configuration ``start`` gives (0 elsewhere); None when empty."""
    if not start:
        return None
    movable = list(clm.model.names)[1:]
    q = np.array(clm.q_home, dtype=float)
    lower, upper = clm.model.lowerPositionLimit, clm.model.upperPositionLimit
    for name, value in start.items():
        if name not in movable:
            raise UnknownNameError("joint (start)", name, closest_first(name, movable))
        idx = int(clm.model.idx_qs[clm.model.getJointId(name)])
        v = float(value)
        if not (math.isfinite(v) and lower[idx] <= v <= upper[idx]):
            raise InvalidValueError(
                f"start {name}",
                value,
                f"a value within its limits [{lower[idx]:.6g}, {upper[idx]:.6g}]",
            )
        q[idx] = v
    return q


def assembled_model(clm: ClosedLoopModel, q_start: np.ndarray | None) -> ClosedLoopModel:
    """The model with its home closed from ``q_start`` (None: the file's zero); loops
    inconsistent at rounding level give a warning and their least-squares home instead."""
    try:
        return assemble_home(clm, q_start)
    except ConvergenceError:
        if clm.n_constraints <= len(clm.passive_idx):
            raise  # a square system that does not close: no rounding explains it
        q, res = _least_squares_home(clm, clm.q_home if q_start is None else q_start)
        if res is None or not np.max(np.abs(res)) <= ROUNDING_LEVEL:
            raise
    worst, worst_res = max(
        (
            (c, float(np.max(np.abs(res[rows]))))
            for rows, c in zip(clm.constraint_rows, clm.closures, strict=True)
        ),
        key=lambda cr: cr[1],
    )
    caution = (
        f"{CAUTION_INCONSISTENT}: the overconstrained loops do not close exactly, least-squares "
        f"residual {np.max(np.abs(res)):.1e} (worst: {worst.name}, {worst.frame_a} and "
        f"{worst.frame_b}, {worst_res:.1e}), at rounding level (<= {ROUNDING_LEVEL:g} m or rad: "
        "numbers rounded by an exporter?); the solvers refuse such a model: repair its geometry "
        "(prru_pin.repair.repair_geometry(clm).model, or --repair-geometry)"
    )
    warnings.warn(f"{clm.source}: {caution}", PrruWarning, stacklevel=3)
    return replace(clm, q_home=q, cautions=(*clm.cautions, caution))


def _least_squares_home(
    clm: ClosedLoopModel, q0: np.ndarray
) -> tuple[np.ndarray, np.ndarray | None]:
    """Gauss-Newton on the passive joints from ``q0`` (actuators held): (q, residual) at the
    least-squares stationary point, residual None when the iteration stops elsewhere."""
    q = np.array(q0, dtype=float)
    pas = clm.passive_idx
    for _ in range(_LEAST_SQUARES_ITERATIONS):
        res, jac = linearize_closure(clm, q)
        jac_p = jac[:, pas]
        if np.linalg.norm(jac_p.T @ res) <= _STATIONARY_RTOL * np.linalg.norm(
            jac_p, 2
        ) * np.linalg.norm(res):
            return q, res
        step = np.linalg.lstsq(jac_p, res, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            break
        q[pas] -= step
    return q, None


def _singularity_poses(clm: ClosedLoopModel) -> Iterator[tuple[str, np.ndarray]]:
    """Home, then (for a model whose loops close) a few seeded generic assembled poses."""
    yield "home", clm.q_home
    if any(c.startswith(CAUTION_INCONSISTENT) for c in clm.cautions):
        return  # no forward kinematics closes its loops
    rng = np.random.default_rng(0)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    half = 0.25 * (lim[:, 1] - lim[:, 0])
    for k in range(_SINGULARITY_POSES):
        a = np.clip(home + rng.uniform(-half, half), lim[:, 0], lim[:, 1])
        try:
            q = solve_forward_kinematics(clm, a).q
        except (ConvergenceError, AssemblyModeError):
            continue  # out of reach or another assembly mode: the other poses decide
        yield f"generic pose {k + 1} (actuators {np.round(a, 4).tolist()})", q


def with_singularity_caution(clm: ClosedLoopModel) -> ClosedLoopModel:
    """The model, with a warning and a caution when its passive closure Jacobian is singular
    at home or at a generic pose (see :func:`~prru_pin.loading.load_model`)."""
    if not clm.closures or not len(clm.passive_idx):
        return clm
    pas = clm.passive_idx
    for where, q in _singularity_poses(clm):
        jac_p = linearize_closure(clm, q)[1][:, pas]
        _, sv, vt = np.linalg.svd(jac_p)
        ratio = float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0
        if ratio >= SINGULAR_RTOL:
            continue
        null = vt[sv < SINGULAR_RTOL * sv[0]]
        weight = np.linalg.norm(null, axis=0)
        order = np.argsort(-weight)
        names = [clm.passive_joints[i] for i in order if weight[i] > _NULL_WEIGHT]
        caution = (
            f"{CAUTION_SINGULAR}: at {where} the passive closure Jacobian is singular "
            f"(sigma_min/sigma_max {ratio:.1e} < {SINGULAR_RTOL:g}, {len(null)} direction(s)): "
            f"passive joints {', '.join(names)} move without moving the closures (an "
            "underactuated mechanism, or a passive joint that spins freely: check the "
            "<transmission>s and the joint axes)"
        )
        warnings.warn(f"{clm.source}: {caution}", PrruWarning, stacklevel=3)
        return replace(clm, cautions=(*clm.cautions, caution))
    return clm
