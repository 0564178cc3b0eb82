"""The prior of a calibration and the rule that decides what the data identify.

Every placement parameter has a prior: zero (the nominal design) with a standard deviation of
1 mm for a translation and 1 mrad for a rotation by default (:class:`Prior`), the size of a
machining or assembly error. The frames that only register the data are not held by it: the
device registration has no prior (it is found from the data or the calibration is refused), and
the measured frame's own block (a reflector, a camera or a marker frame on the tool: where the
user put it, not a machined part) has a prior too wide to bind (0.1 m, 1 rad), kept only so that a
component the data do not see stays finite. The actuated joints' zero offsets (the component of
a joint's own placement error along its axis) share that wide prior: an offset is set by
software at homing, not machined, and is tens of mrad on real arms.

**The rule.** In units of the prior (each parameter divided by its prior std), the data's
information about the placement parameters is ``F = S J^T J S`` with the device directions
marginalised (Schur complement) and ``J`` the noise-weighted Jacobian at the current estimate.
Along an eigen-direction of ``F`` with eigenvalue ``lam``, the posterior std is
``1 / sqrt(1 + lam)`` prior stds. A direction is **identified** when that is at most
:data:`IDENTIFIED_FRACTION` (10 %) of the prior, i.e. ``lam >= 99``; the others are **weak**: the
data see them too little to move them far from the prior, and the fit holds them there (a MAP
fit, the prior as extra residual rows ``x / sigma``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import InvalidValueError
from ..identifiability import check_identifiable, describe_direction

#: A direction is identified when its posterior std is at most this fraction of its prior std.
IDENTIFIED_FRACTION = 0.1


@dataclass(frozen=True)
class Prior:
    """Prior standard deviations of the placement errors (zero mean: the nominal design).

    Attributes:
        position: std of every linear component [m] (default 1 mm).
        orientation: std of every angular component [rad] (default 1 mrad).
        reflector: std of the translations of the measured frame's own block [m] (default
            0.1 m): where a reflector or a probed point sits is often known to tens of
            millimetres only, and the data find it (a guess that far off must not be pulled back).
        frame_orientation: std of the rotations of the measured frame's own block [rad] (default
            1 rad): a camera or marker frame on the tool is mounted by hand, tens of mrad off
            its drawing (52 mrad on a real wrist camera), and any pose reading sees its rotation
            directly (information ``poses / noise^2``, far above this prior's ``1 / rad^2``): the
            prior never binds; it only keeps a direction the data do not see finite.
    """

    position: float = 1e-3
    orientation: float = 1e-3
    reflector: float = 0.1
    frame_orientation: float = 1.0

    def __post_init__(self) -> None:
        for name, value in (
            ("position", self.position),
            ("orientation", self.orientation),
            ("reflector", self.reflector),
            ("frame_orientation", self.frame_orientation),
        ):
            number = isinstance(value, (int, float, np.integer, np.floating))
            if isinstance(value, bool) or not (number and np.isfinite(value) and value > 0):
                raise InvalidValueError(f"prior {name}", value, "a finite std > 0 [m or rad]")

    def scaled(self, factor: float) -> Prior:
        """This prior with the placement stds (:attr:`position`, :attr:`orientation`) times
        ``factor`` (> 0); the measured frame's and the joint offsets' wide stds unchanged (they
        never bind). :func:`prru_pin.calibration.selection.select_model` tries a few such
        strengths.

        Raises:
            InvalidValueError: a factor that is not a finite number > 0.
        """
        number = isinstance(factor, (int, float, np.integer, np.floating))
        if isinstance(factor, bool) or not (number and np.isfinite(factor) and factor > 0):
            raise InvalidValueError("prior scale", factor, "a finite factor > 0")
        return Prior(
            self.position * factor,
            self.orientation * factor,
            self.reflector,
            self.frame_orientation,
        )

    def sigma(self, units: tuple[str, ...], measured: tuple[bool, ...] = ()) -> np.ndarray:
        """(k,) the prior std of parameters with these units (``"m"`` or ``"rad"``); those
        flagged in ``measured`` (entries of the measured frame's block, and the actuated joints'
        zero offsets: see the module doc) get :attr:`reflector` (translations) or
        :attr:`frame_orientation` (rotations)."""
        flags = measured or (False,) * len(units)
        own = {"m": self.reflector, "rad": self.frame_orientation}
        placement = {"m": self.position, "rad": self.orientation}
        return np.array([(own if r else placement)[u] for u, r in zip(units, flags, strict=True)])


@dataclass(frozen=True)
class WeakDirection:
    """A combination of parameters the data see too little (see the module doc).

    Attributes:
        description: its dominant parameters, ``"+0.71 limb1_r3.wy -0.70 limb2_r3.wy"`` style
            (coefficients of the unit direction in prior units).
        relative_std: its predicted posterior std as a fraction of its prior std (<= 1).
        vector: (k,) the unit direction over the placement unknowns, in prior units.
    """

    description: str
    relative_std: float
    vector: np.ndarray


def check_device(jacobian: np.ndarray, names: tuple[str, ...], device_cols: list[int]) -> None:
    """Refuse data that do not determine the device registration (it has no prior).

    Raises:
        IdentifiabilityError: the device columns of the weighted Jacobian are rank deficient.
    """
    check_identifiable(jacobian[:, device_cols], tuple(names[i] for i in device_cols))


def weak_directions(
    jacobian: np.ndarray, names: tuple[str, ...], sigma: np.ndarray, n_placement: int
) -> tuple[WeakDirection, ...]:
    """The weak directions of the placement unknowns (the first ``n_placement`` columns).

    Args:
        jacobian: (rows, k) noise-weighted Jacobian of the data rows at the current estimate.
        names: (k,) the unknowns' names.
        sigma: (n_placement,) prior std of the placement unknowns [m or rad].
        n_placement: number of placement unknowns (the device ones follow).

    Returns:
        The weak directions, weakest first.
    """
    F = jacobian.T @ jacobian
    p = slice(0, n_placement)
    d = slice(n_placement, None)
    F_pp = F[p, p]
    if F[d, d].size:  # marginalise the device directions (no prior: a flat one)
        F_pp = F_pp - F[p, d] @ np.linalg.solve(F[d, d], F[d, p])
    lam, vecs = np.linalg.eigh(sigma[:, None] * F_pp * sigma[None, :])
    limit = 1 / IDENTIFIED_FRACTION**2 - 1
    out = []
    for k in np.flatnonzero(lam < limit):
        v = vecs[:, k]
        rel = 1.0 / np.sqrt(1.0 + max(float(lam[k]), 0.0))
        out.append(WeakDirection(describe_direction(v, names[:n_placement]), rel, v))
    return tuple(out)


def identified_summary(weak: tuple[WeakDirection, ...], n_placement: int) -> str:
    """One line: how many placement directions the data identify under the rule."""
    return (
        f"{n_placement - len(weak)} of {n_placement} placement directions identified "
        f"(posterior std <= {IDENTIFIED_FRACTION:.0%} of the prior); {len(weak)} weak, held near "
        "the prior"
    )


__all__ = [
    "IDENTIFIED_FRACTION",
    "Prior",
    "WeakDirection",
    "check_device",
    "identified_summary",
    "weak_directions",
]
