"""Conformance checks of extensions: measurement kinds and closure types, for their tests.

A measurement kind (:class:`prru_pin.measures.MeasurementKind`) or a closure type
(:class:`prru_pin.closures.LoopClosure`) written outside the package is checked here the way the
package's own test suite checks every registered one (``tests/test_testing.py``):

- :func:`measurement_kind_problems` (and :func:`check_measurement_kind`, which raises on them):
  the name, the units of the residual rows and of the CSV columns, the shapes of every array a
  kind returns, a zero residual and zero errors at the prediction, positive weights, a noise-free
  reading unchanged by :meth:`~prru_pin.measures.MeasurementKind.add_noise`, and the Jacobians
  (:meth:`~prru_pin.measures.MeasurementKind.twist_jacobian`, the device-registration rule it
  implies, :meth:`~prru_pin.measures.MeasurementKind.reading_jacobian` and, for a marker set whose
  points are unknown, :meth:`~prru_pin.measures.MeasurementKind.points_jacobian`) against central
  finite differences, away from a zero residual (a noisy reading);
- :func:`closure_type_problems` (and :func:`check_closure_type`): the type name, ``dim`` and the
  component indices, the residual's shape and its zero when the frames coincide, the Jacobian
  against central finite differences, ``linearize`` against the two, and that the Jacobian's
  non-zero columns at the assembled placement are ``anchor_components``.

The placements are O(1) (translations in a 1 m cube, rotation angles up to sqrt(3) rad), drawn
from ``np.random.default_rng(seed)``. With the default step :data:`FD_STEP` the central
difference errs by O(h^2) ~ 1e-12 (truncation) plus O(eps / h) ~ 1e-10 (rounding), so
:data:`FD_TOL` (1e-7 absolute) passes a right Jacobian of O(1) entries and fails a wrong one (a
sign, a lever arm, a frame), which is off by O(0.1 - 1).

A check that fails raises ``AssertionError`` (as :mod:`numpy.testing` does) listing every problem
found, so that it reads as a failed test in any test runner.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .closures import LoopClosure
from .measures import COLUMN_UNITS, RESIDUAL_UNITS, MeasurementKind

#: Central-difference step [m, rad] (see the module doc).
FD_STEP = 1e-6
#: Absolute tolerance of a finite-difference Jacobian of O(1) entries (see the module doc).
FD_TOL = 1e-7
#: Rounding level of a few composed O(1) placements and a quaternion round trip [m, rad].
TIGHT = 1e-12
#: Simulated noise of the reading the Jacobians are checked at [m], [rad]: far from the
#: prediction, so a Jacobian right only at a zero residual fails.
BIG_NOISE_POSITION = 0.05
BIG_NOISE_ORIENTATION = 0.1
#: Placements each check draws.
PLACEMENTS = 3


def _placement(rng: np.random.Generator) -> pin.SE3:
    return pin.exp6(rng.uniform(-1.0, 1.0, 6))


def _fd(fun: Callable[[np.ndarray], np.ndarray], n: int = 6, h: float = FD_STEP) -> np.ndarray:
    """(rows, n) central differences of ``fun(h e_k)``."""
    cols = []
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        cols.append((fun(e) - fun(-e)) / (2 * h))
    return np.column_stack(cols)


def _gap(a: ArrayLike, b: ArrayLike) -> float:
    return float(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float)).max(initial=0.0))


def _shape(problems: list[str], what: str, value: ArrayLike, shape: tuple[int, ...]) -> bool:
    got = np.shape(value)
    if got != shape:
        problems.append(f"{what} has shape {got}; expected {shape}")
        return False
    if not np.isfinite(np.asarray(value, dtype=float)).all():
        problems.append(f"{what} is not finite: {np.asarray(value).tolist()}")
        return False
    return True


def _components(problems: list[str], what: str, value: object, unique: bool = True) -> None:
    items = tuple(value) if isinstance(value, tuple) else None
    if items is None or not all(isinstance(i, int) and 0 <= i < 6 for i in items):
        problems.append(f"{what} = {value!r}; expected a tuple of indices in 0 .. 5 (vx .. wz)")
    elif unique and len(set(items)) != len(items):
        problems.append(f"{what} = {value!r} repeats an index")


# -------------------------------------------------------------------------- measurement kinds
def _kind_schema(kind: MeasurementKind, problems: list[str]) -> bool:
    """Name, units and sizes; False when the rest cannot be checked."""
    if not isinstance(kind.name, str) or not kind.name.strip():
        problems.append(f"name = {kind.name!r}; expected a non-empty string")
    units, columns, col_units = kind.residual_units, kind.columns, kind.column_units
    if not units or not set(units) <= set(RESIDUAL_UNITS) or len(units) != kind.dim:
        problems.append(
            f"residual_units = {units!r} with dim = {kind.dim}; expected dim >= 1 units of "
            f"{RESIDUAL_UNITS}"
        )
        return False
    if len(columns) != kind.width or len(set(columns)) != len(columns) or not all(columns):
        problems.append(f"columns = {columns!r}; expected width = {kind.width} distinct names")
    if len(col_units) != len(columns) or not set(col_units) <= set(COLUMN_UNITS):
        problems.append(
            f"column_units = {col_units!r}; expected one of {COLUMN_UNITS} per column "
            f"({len(columns)})"
        )
    _components(problems, "device_components", kind.device_components)
    _components(problems, "block_components", kind.block_components, unique=False)
    n_block = len(kind.block_components)
    if len(kind.block_labels) != n_block:
        problems.append(f"block_labels = {kind.block_labels!r}; expected {n_block} labels")
    _shape(problems, "block_map()", kind.block_map(), (n_block, 6))
    w = kind.weights(BIG_NOISE_POSITION, BIG_NOISE_ORIENTATION)
    if _shape(problems, "weights()", w, (kind.dim,)) and not (w > 0).all():
        problems.append(f"weights() = {w.tolist()}; expected positive values")
    return True


def _kind_at(kind: MeasurementKind, dMm: pin.SE3, rng, problems: list[str], tol: float) -> None:
    """The checks at one placement ``dMm``."""
    clean = kind.predict(dMm)
    if not _shape(problems, "predict()", clean, (kind.width,)):
        return
    r0 = kind.residual(dMm, clean)
    if _shape(problems, "residual() at the prediction", r0, (kind.dim,)) and _gap(r0, 0) > TIGHT:
        problems.append(f"residual() at the prediction is {r0.tolist()}; expected zero")
    position, orientation = kind.errors(dMm, clean)
    if not abs(position) <= TIGHT or not (np.isnan(orientation) or abs(orientation) <= TIGHT):
        problems.append(f"errors() at the prediction are {(position, orientation)}; expected 0")
    if _gap(kind.add_noise(clean, rng, 0.0, 0.0), clean) > TIGHT:
        problems.append("add_noise() with zero noise changes the reading")
    measured = kind.add_noise(clean, rng, BIG_NOISE_POSITION, BIG_NOISE_ORIENTATION)
    if not _shape(problems, "add_noise()", measured, (kind.width,)):
        return
    J = kind.twist_jacobian(dMm, measured)
    if _shape(problems, "twist_jacobian()", J, (kind.dim, 6)):
        J_fd = _fd(lambda e: kind.residual(dMm * pin.exp6(e), measured))
        if _gap(J, J_fd) > tol:
            problems.append(
                f"twist_jacobian() differs from finite differences by {_gap(J, J_fd):.3g} "
                f"(tolerance {tol:g})"
            )
        # the device registration's columns: device_M_base exp(xi) moves dMm by Ad(oMm^-1) xi
        oMm = _placement(rng)
        dMb = dMm * oMm.inverse()
        J_dev = J @ oMm.inverse().action
        J_dev_fd = _fd(lambda xi: kind.residual(dMb * pin.exp6(xi) * oMm, measured))
        if _gap(J_dev, J_dev_fd) > tol:
            problems.append(
                f"the device-frame rule J Ad(oMm^-1) is off by {_gap(J_dev, J_dev_fd):.3g}"
            )
    R = kind.reading_jacobian(dMm)
    J0 = kind.twist_jacobian(dMm, clean)
    if _shape(problems, "reading_jacobian()", R, (kind.dim, 6)) and _gap(R, -J0) > tol:
        problems.append("reading_jacobian() is not -twist_jacobian() at the prediction")
    _points_at(kind, dMm, measured, problems, tol)


def _points_at(kind, dMm: pin.SE3, measured: np.ndarray, problems: list[str], tol: float) -> None:
    n = len(kind.block_components) if kind.points_unknown else 0
    P = kind.points_jacobian(dMm, measured)
    if not _shape(problems, "points_jacobian()", P, (kind.dim, n)) or not n:
        return
    P_fd = _fd(lambda d: kind.with_points_moved(d).residual(dMm, measured), n)
    if _gap(P, P_fd) > tol:
        problems.append(f"points_jacobian() differs from finite differences by {_gap(P, P_fd):.3g}")


def measurement_kind_problems(
    kind: MeasurementKind, *, seed: int = 0, tol: float = FD_TOL
) -> list[str]:
    """What is wrong with a configured measurement kind (see the module doc); empty: nothing.

    Args:
        kind: the kind, configured as it is used (a point measurement with its reflector, a
            marker set with its points).
        seed: seed of the placements and the simulated noise.
        tol: absolute tolerance of the finite-difference Jacobians (see :data:`FD_TOL`).

    Returns:
        One line per problem found, naming the member, what it returned and what was expected.
    """
    if not isinstance(kind, MeasurementKind):
        return [f"{kind!r} is not a MeasurementKind instance"]
    problems: list[str] = []
    try:
        kind.require_configured()
    except Exception as exc:  # an extension's own check: whatever it raises is the problem
        return [f"require_configured() raises {type(exc).__name__}: {exc}"]
    if not _kind_schema(kind, problems):
        return problems
    rng = np.random.default_rng(seed)
    for _ in range(PLACEMENTS):
        _kind_at(kind, _placement(rng), rng, problems, tol)
        if problems:  # those of the first placement that has any
            break
    return problems


def check_measurement_kind(kind: MeasurementKind, *, seed: int = 0, tol: float = FD_TOL) -> None:
    """Raise ``AssertionError`` listing :func:`measurement_kind_problems`, if any."""
    problems = measurement_kind_problems(kind, seed=seed, tol=tol)
    if problems:
        raise AssertionError(f"measurement kind {kind!r}:\n  " + "\n  ".join(problems))


# ------------------------------------------------------------------------------ closure types
def _closure(closure: type[LoopClosure] | LoopClosure) -> LoopClosure:
    if isinstance(closure, LoopClosure):
        return closure
    return closure("conformance", "frame_a", "frame_b", 0, 1)


def _moved_residual(c: LoopClosure, aMb: pin.SE3, xi: np.ndarray) -> np.ndarray:
    return c.residual(aMb * pin.exp6(xi))


def closure_type_problems(
    closure: type[LoopClosure] | LoopClosure, *, seed: int = 0, tol: float = FD_TOL
) -> list[str]:
    """What is wrong with a closure type (see the module doc); empty: nothing.

    Args:
        closure: the class (built with placeholder frames) or an instance.
        seed: seed of the placements.
        tol: absolute tolerance of the finite-difference Jacobians (see :data:`FD_TOL`).

    Returns:
        One line per problem found.
    """
    c = _closure(closure)
    problems: list[str] = []
    if not isinstance(c.type, str) or not c.type.strip():
        problems.append(f"type = {c.type!r}; expected a non-empty string")
    if not isinstance(c.dim, int) or c.dim < 1:
        return [*problems, f"dim = {c.dim!r}; expected an integer >= 1"]
    _components(problems, "anchor_components", c.anchor_components)
    _components(problems, "frame_a_components", c.frame_a_components)
    assembled = pin.SE3.Identity()
    r0 = c.residual(assembled)
    if _shape(problems, "residual() when assembled", r0, (c.dim,)) and _gap(r0, 0) > TIGHT:
        problems.append(f"residual() when the frames coincide is {r0.tolist()}; expected zero")
    J0 = c.jacobian(assembled)
    if _shape(problems, "jacobian() when assembled", J0, (c.dim, 6)):
        seen = tuple(k for k in range(6) if np.abs(J0[:, k]).max() > 1e-9)
        if seen != tuple(sorted(set(c.anchor_components))):
            problems.append(
                f"the Jacobian sees components {seen} when assembled; anchor_components = "
                f"{c.anchor_components}"
            )
    rng = np.random.default_rng(seed)
    for _ in range(PLACEMENTS):
        aMb = _placement(rng)
        J = c.jacobian(aMb)
        if not _shape(problems, "jacobian()", J, (c.dim, 6)):
            break
        J_fd = _fd(functools.partial(_moved_residual, c, aMb))
        if _gap(J, J_fd) > tol:
            problems.append(f"jacobian() differs from finite differences by {_gap(J, J_fd):.3g}")
        r, J2 = c.linearize(aMb)
        if _gap(r, c.residual(aMb)) > TIGHT or _gap(J2, J) > TIGHT:
            problems.append("linearize() is not (residual(), jacobian())")
        if problems:  # those of the first placement that has any
            break
    return problems


def check_closure_type(
    closure: type[LoopClosure] | LoopClosure, *, seed: int = 0, tol: float = FD_TOL
) -> None:
    """Raise ``AssertionError`` listing :func:`closure_type_problems`, if any."""
    problems = closure_type_problems(closure, seed=seed, tol=tol)
    if problems:
        raise AssertionError(
            f"closure type {_closure(closure).type!r}:\n  " + "\n  ".join(problems)
        )


__all__ = [
    "FD_STEP",
    "FD_TOL",
    "check_closure_type",
    "check_measurement_kind",
    "closure_type_problems",
    "measurement_kind_problems",
]
