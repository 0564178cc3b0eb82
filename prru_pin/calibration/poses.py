"""Pose selection: calibration poses chosen from a pool by greedy D-optimality."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..error_model import build_error_model, identification_jacobian
from ..exceptions import InvalidValueError
from ..identifiability import unit_columns
from ..kinematics import measured_pose
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, MeasurementKind
from ..model import ClosedLoopModel
from .identify import calibration_parameters


def select_poses(
    clm: ClosedLoopModel,
    pool_q: ArrayLike,
    n: int,
    *,
    measure: str | MeasurementKind = "pose",
    reflector: ArrayLike | None = None,
    noise_position: float = NOISE_POSITION,
    noise_orientation: float = NOISE_ORIENTATION,
) -> np.ndarray:
    """Choose ``n`` calibration poses from a pool by greedy D-optimality of the minimal model.

    Maximises ``log det(J_S^T W J_S)`` of the noise-weighted identification Jacobian of the
    calibration unknowns (minimal placement parameters + device registration), adding one pose
    at a time (rank-``rows`` update of the information matrix, started from a small ridge so the
    first poses are well defined).

    Args:
        clm: the nominal model.
        pool_q: (p, nq) assembled candidate configurations.
        n: number of poses to select (<= p).
        measure: a measurement kind or its name.
        reflector: (3,) [m] reflector point (kinds of a point).

    Returns:
        (n,) indices into the pool, in selection order.
    """
    pool = np.atleast_2d(np.asarray(pool_q, dtype=float))
    if not 1 <= n <= len(pool):
        raise InvalidValueError("n", n, f"1 .. {len(pool)} (pool size)")
    em = build_error_model(clm, measure, reflector=reflector)
    cp = calibration_parameters(em)
    kind = em.kind
    w = kind.weights(noise_position, noise_orientation)
    comps = list(cp.device_components)
    blocks = []
    for q in pool:
        oMm = measured_pose(clm, q)
        T = kind.reading_jacobian(oMm)
        J = identification_jacobian(em, clm, q)[:, cp.indices]  # unknown marker points included
        J_dev = (T @ oMm.inverse().action)[:, comps]  # the device twist seen by the reading
        blocks.append(np.hstack([J, J_dev]) * w[:, None])
    # unit-free: columns normalised over the pool, rounding-level ones zero (the package's rule)
    stacked = unit_columns(np.vstack(blocks))
    blocks = np.split(stacked, len(blocks))
    info = np.eye(cp.n) * 1e-6
    chosen: list[int] = []
    available = set(range(len(pool)))
    for _ in range(n):
        inv = np.linalg.inv(info)
        best, best_gain = -1, -np.inf
        for i in available:
            B = blocks[i]
            gain = np.linalg.slogdet(np.eye(B.shape[0]) + B @ inv @ B.T)[1]
            if gain > best_gain:
                best, best_gain = i, gain
        chosen.append(best)
        available.remove(best)
        info += blocks[best].T @ blocks[best]
    return np.array(chosen)


__all__ = ["select_poses"]
