"""Workspace sampling: assembled, well-conditioned configurations drawn in an actuator box."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..exceptions import AssemblyModeError, ConvergenceError, InvalidValueError
from ..model import ClosedLoopModel
from ._closure import closure_jacobian, solve_closure
from ._forward import solve_forward_kinematics
from ._results import WorkspaceSamples
from ._velocity import conditioning

#: Closure residual of workspace samples [m and rad]: rounding level, for rank decisions.
_POLISH_TOL = 1e-14


def sample_workspace(
    clm: ClosedLoopModel,
    n: int,
    *,
    seed: int = 0,
    half_range: float | ArrayLike | None = None,
    max_condition: float = 1e3,
) -> WorkspaceSamples:
    """Sample assembled configurations with actuators uniform in a box around home.

    Each sample is solved by forward kinematics with continuation from home (so all samples are on
    home's assembly mode) and polished to a closure residual <= 1e-14 (rank decisions on
    identification Jacobians need the loops closed to rounding level). Samples whose FK fails or
    whose closure Jacobian is worse conditioned than ``max_condition`` are redrawn.

    Args:
        clm: the model.
        n: number of samples.
        seed: seed of ``np.random.default_rng``.
        half_range: half-width of the box around the home actuators [m or rad], scalar or
            (n_act,), clipped to the actuator limits; None uses the whole actuator range.
        max_condition: reject configurations whose closure condition number exceeds it,
            taken in unit scale (lengths divided by the mechanism's size, see
            :func:`_unit_closure_condition`): in SI a 6 cm mechanism's translation rows are 20
            times smaller than a 1 m one's, and its condition numbers 20 times larger.

    Returns:
        The samples.

    Raises:
        InvalidValueError: ``n`` < 1, or fewer than ``n`` good samples after ``20 n`` draws
            (the message names the box).
    """
    if int(n) < 1:
        raise InvalidValueError("n", n, "an integer >= 1")
    rng = np.random.default_rng(seed)
    home = clm.q_home[clm.actuated_idx]
    lim = clm.actuator_limits
    if half_range is None:
        lo, hi = lim[:, 0], lim[:, 1]
    else:
        half = np.asarray(half_range, dtype=float)
        lo = np.maximum(home - half, lim[:, 0])
        hi = np.minimum(home + half, lim[:, 1])
    acts: list[np.ndarray] = []
    qs: list[np.ndarray] = []
    conds: list[float] = []
    draws = 0
    scale = _unit_scale(clm)
    while len(qs) < n:
        draws += 1
        if draws > 20 * n:
            raise InvalidValueError(
                "workspace box",
                f"half_range={half_range!r}, max_condition={max_condition}",
                f"a box where assembled configurations exist: only {len(qs)} of {n} found in "
                f"{draws - 1} draws (FK failed or the closure Jacobian was worse conditioned)"
                f"{clm.caution_hint()}",
            )
        a = rng.uniform(lo, hi)
        try:
            fk = solve_forward_kinematics(clm, a)
            fk = solve_closure(clm, fk.q, tol=_POLISH_TOL, max_iter=5)
        except (ConvergenceError, AssemblyModeError):
            continue
        if _unit_closure_condition(clm, fk.q, scale) > max_condition:
            continue
        cond = conditioning(clm, fk.q).closure_condition
        acts.append(a)
        qs.append(fk.q)
        conds.append(cond)
    return WorkspaceSamples(np.array(acts), np.array(qs), np.array(conds))


def mechanism_size(clm: ClosedLoopModel) -> float:
    """[m] The mechanism's characteristic length: the largest distance between two joint origins
    at home, at least 1 mm (the length scale of unit-scale closure rows and twists)."""
    data = clm.model.createData()
    pin.forwardKinematics(clm.model, data, clm.q_home)
    origins = np.array([M.translation for M in data.oMi])
    return max(float(np.linalg.norm(origins[:, None] - origins[None], axis=-1).max()), 1e-3)


def _unit_scale(clm: ClosedLoopModel) -> tuple[np.ndarray, np.ndarray]:
    """Row and column factors that make the passive closure Jacobian unit-free: (n_eq,) 1/size
    on each closure's three translation rows (every type's first three), (n_passive,) size on
    prismatic columns; size: :func:`mechanism_size`."""
    size = mechanism_size(clm)
    per_closure = [[1 / size if k < 3 else 1.0 for k in range(c.dim)] for c in clm.closures]
    rows = np.concatenate([np.zeros(0), *per_closure])
    kinds = [clm.joint_kind(j) for j in clm.passive_joints]
    cols = np.array([size if k == "prismatic" else 1.0 for k in kinds])
    return rows, cols


def _unit_closure_condition(
    clm: ClosedLoopModel, q: np.ndarray, scale: tuple[np.ndarray, np.ndarray]
) -> float:
    """Condition number (2-norm) of the passive closure Jacobian in unit scale (1 without
    closures): see :func:`_unit_scale`."""
    rows, cols = scale
    jac = closure_jacobian(clm, q)[:, clm.passive_idx]
    sv = np.linalg.svd(rows[:, None] * jac * cols, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv.size and sv[-1] > 0 else (1.0 if not sv.size else math.inf)
