"""Tests of :mod:`prru_pin.closures`: the closure-type registry and the residual/Jacobian contract.

Every closure type promises ``residual(aMb)`` (zero when assembled) and ``jacobian(aMb)``, the
derivative of the residual for a right perturbation ``aMb exp6(xi)`` with ``xi`` a LOCAL twist of
frame_b. The Jacobians are checked against central finite differences on seeded random placements,
for the shipped ``6d`` type and for a toy ``point`` type registered by the test itself (and removed
again, so no other test sees it).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import closures
from prru_pin.closures import (
    Closure3D,
    Closure6D,
    ClosureRevolute,
    LoopClosure,
    closure_class,
    closure_types,
    register_closure,
)
from prru_pin.exceptions import RegistrationError

SEEDS = (0, 1, 2, 3)
SEED_IDS = [f"seed{s}" for s in SEEDS]

#: Central-difference step [m, rad]: the truncation error is O(h^2) ~ 1e-12 for residuals whose
#: second derivatives are O(1) on these placements, the rounding error O(eps |r| / h) ~ 1e-10.
FD_STEP = 1e-6
#: Tolerance of a finite-difference Jacobian: 1000x the larger error above, still 1e5 below the
#: O(0.1 - 1) entries of a wrong Jacobian (a missing Jlog6 term, a swapped block, a sign).
FD_TOL = 1e-7
#: Rounding level of log6 / exp6 of a placement of O(1) size.
TIGHT = 1e-12

#: The name of the toy closure type; the fixture that registers it removes it again.
POINT_TYPE = "test_point3"


def random_twist(seed: int) -> np.ndarray:
    """(6,) a seeded twist with rotation angle < sqrt(3) < pi (log6 is then its exact inverse)."""
    return np.random.default_rng(seed).uniform(-1.0, 1.0, 6)


def random_placement(seed: int) -> pin.SE3:
    """A seeded ``pin.SE3.Random()``-like placement, built with exp6 from a numpy Generator."""
    return pin.exp6(random_twist(seed))


def fd_jacobian(residual, aMb: pin.SE3, h: float = FD_STEP) -> np.ndarray:
    """(dim, 6) central differences of ``residual(aMb exp6(h e_k))``."""
    cols = []
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        cols.append((residual(aMb * pin.exp6(e)) - residual(aMb * pin.exp6(-e))) / (2 * h))
    return np.column_stack(cols)


def make(cls: type[LoopClosure]) -> LoopClosure:
    return cls(name="c", frame_a="a", frame_b="b", frame_a_id=1, frame_b_id=2)


@dataclass(frozen=True, eq=False)
class PointClosure(LoopClosure):
    """Toy 3-D closure: the origin of frame_b lies at the origin of frame_a (a spherical joint).

    residual = translation of aMb; for ``aMb exp6(xi)`` it moves by ``R v`` to first order, so
    jacobian = [R, 0]. Not decorated: only the ``point_closure`` fixture registers it.
    """

    type: ClassVar[str] = POINT_TYPE
    dim: ClassVar[int] = 3
    anchor_components: ClassVar[tuple[int, ...]] = (0, 1, 2)

    def residual(self, aMb: pin.SE3) -> np.ndarray:
        return aMb.translation.copy()

    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        return np.hstack([aMb.rotation, np.zeros((3, 3))])


@pytest.fixture()
def point_closure():
    """Register :class:`PointClosure` for one test, then remove it from the registry.

    The package has no public "unregister" (types are registered once, at import). The test may
    touch the private ``closures._REGISTRY`` only to undo its own registration, so that the set of
    closure types other tests (and the URDF loader) see is exactly the package's.
    """
    assert POINT_TYPE not in closure_types()
    registered = register_closure(PointClosure)
    try:
        yield registered
    finally:
        del closures._REGISTRY[POINT_TYPE]
    assert POINT_TYPE not in closure_types()


# ------------------------------------------------------------------------------------ registry
SHIPPED = (Closure6D, Closure3D, ClosureRevolute)
SHIPPED_IDS = [c.type for c in SHIPPED]


def test_registry_has_the_shipped_types():
    assert set(closure_types()) == {"6d", "3d", "revolute"}
    assert pp.Closure3D is Closure3D and pp.ClosureRevolute is ClosureRevolute


def test_registry_has_6d():
    assert "6d" in closure_types()
    assert closure_class("6d") is Closure6D
    assert pp.Closure6D is Closure6D and pp.LoopClosure is LoopClosure


def test_closure6d_class_attributes():
    assert (Closure6D.type, Closure6D.dim, Closure6D.anchor_components) == (
        "6d",
        6,
        (0, 1, 2, 3, 4, 5),
    )


@pytest.mark.parametrize(
    "name", ["4d", "6D", "", "point"], ids=["other-dim", "upper-case", "empty", "point"]
)
def test_unknown_type_lists_the_valid_ones(name):
    valid = ", ".join(closure_types())
    with pytest.raises(
        pp.UnknownNameError, match=rf"^unknown closure type {re.escape(repr(name))}; valid: "
    ) as exc:
        closure_class(name)
    assert str(exc.value).endswith(f"valid: {valid}")
    assert exc.value.valid == closure_types()


@dataclass(frozen=True, eq=False)
class _OtherRigid(Closure6D):
    """A rigid closure of another class under the shipped name (not decorated)."""


@dataclass(frozen=True, eq=False)
class _Dimensionless(LoopClosure):
    """A closure type that states no ``dim`` nor ``anchor_components``."""

    type: ClassVar[str] = "test_dimensionless"

    def residual(self, aMb: pin.SE3) -> np.ndarray:
        return aMb.translation.copy()

    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        return np.hstack([aMb.rotation, np.zeros((3, 3))])


@pytest.mark.parametrize(
    ("cls", "match"),
    [
        (
            _OtherRigid,
            r"as closure type '6d': '6d' is prru_pin\.closures\.Closure6D already; pass ",
        ),
        (_Dimensionless, r"'test_dimensionless': it does not define dim, anchor_components$"),
        (LoopClosure, r"as closure type None: its type must be a non-empty string"),
    ],
    ids=["duplicate", "no-dim", "no-type"],
)
def test_registry_refuses_a_bad_closure_class(cls, match):
    with pytest.raises(RegistrationError, match=match):
        register_closure(cls)
    assert closure_class("6d") is Closure6D and "test_dimensionless" not in closure_types()


def test_registry_replaces_a_closure_type_only_when_asked():
    try:
        assert register_closure(replace=True)(_OtherRigid) is _OtherRigid
        assert closure_class("6d") is _OtherRigid
    finally:
        register_closure(Closure6D, replace=True)
    assert closure_class("6d") is Closure6D


def test_loop_closure_is_abstract():
    with pytest.raises(TypeError, match="abstract"):
        make(LoopClosure)


def test_closure6d_fields():
    c = make(Closure6D)
    assert (c.name, c.frame_a, c.frame_b, c.frame_a_id, c.frame_b_id) == ("c", "a", "b", 1, 2)
    assert c.type == "6d" and c.dim == 6


# ------------------------------------------------------------------------------------ Closure6D
@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_closure6d_residual_is_log6(seed):
    aMb = random_placement(seed)
    r = make(Closure6D).residual(aMb)
    assert r.shape == (6,)
    np.testing.assert_allclose(r, pin.log6(aMb).vector, rtol=0, atol=TIGHT)
    # the rotation angle is below pi, so log6 inverts the exp6 the placement was built with
    np.testing.assert_allclose(r, random_twist(seed), rtol=0, atol=TIGHT)


def test_closure6d_residual_zero_when_assembled():
    np.testing.assert_array_equal(make(Closure6D).residual(pin.SE3.Identity()), np.zeros(6))


@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_closure6d_jacobian_matches_finite_differences(seed):
    c = make(Closure6D)
    aMb = random_placement(seed)
    J = c.jacobian(aMb)
    assert J.shape == (6, 6)
    np.testing.assert_allclose(J, fd_jacobian(c.residual, aMb), rtol=0, atol=FD_TOL)
    # not a vacuous check: away from the identity Jlog6 differs from I by O(1)
    assert np.abs(J - np.eye(6)).max() > 0.1


@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_closure6d_linearize(seed):
    c = make(Closure6D)
    aMb = random_placement(seed)
    r, J = c.linearize(aMb)
    np.testing.assert_array_equal(r, c.residual(aMb))
    np.testing.assert_array_equal(J, c.jacobian(aMb))


# ------------------------------------------------------------------------------------ a new type
def test_registered_closure_is_resolvable(point_closure):
    assert POINT_TYPE in closure_types()
    assert closure_class(POINT_TYPE) is PointClosure
    assert closure_class("6d") is Closure6D  # the shipped type is still there


@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_registered_closure_jacobian_matches_finite_differences(point_closure, seed):
    c = make(closure_class(POINT_TYPE))
    aMb = random_placement(seed)
    J = c.jacobian(aMb)
    assert J.shape == (c.dim, 6)
    np.testing.assert_allclose(J, fd_jacobian(c.residual, aMb), rtol=0, atol=FD_TOL)
    # the base-class linearize combines the two
    r, J2 = c.linearize(aMb)
    np.testing.assert_array_equal(r, aMb.translation)
    np.testing.assert_array_equal(J2, J)


# ------------------------------------------------------------------------------ every shipped type
@pytest.mark.parametrize("cls", SHIPPED, ids=SHIPPED_IDS)
@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_shipped_jacobian_matches_finite_differences(cls, seed):
    c = make(cls)
    aMb = random_placement(seed)
    J = c.jacobian(aMb)
    assert J.shape == (c.dim, 6) and c.residual(aMb).shape == (c.dim,)
    np.testing.assert_allclose(J, fd_jacobian(c.residual, aMb), rtol=0, atol=FD_TOL)
    r, J2 = c.linearize(aMb)
    np.testing.assert_array_equal(r, c.residual(aMb))
    np.testing.assert_array_equal(J2, J)


#: Relative motions each type leaves free (local twists of frame_b): assembled stays assembled.
FREE = {
    "6d": [],
    "3d": [np.r_[0, 0, 0, 0.3, -0.7, 1.1]],
    "revolute": [np.r_[0, 0, 0, 0, 0, 1.3], np.r_[0, 0, 0, 0, 0, -2.9]],
}
#: Relative motions each type forbids.
LOCKED = {
    "6d": [np.r_[0, 0, 0, 0, 0, 0.1], np.r_[0.01, 0, 0, 0, 0, 0]],
    "3d": [np.r_[0, 0.01, 0, 0, 0, 0], np.r_[0.002, 0, 0.003, 0.5, 0, 0]],
    "revolute": [np.r_[0, 0, 0, 0.1, 0, 0], np.r_[0, 0, 0.01, 0, 0, 0.4]],
}


@pytest.mark.parametrize("cls", SHIPPED, ids=SHIPPED_IDS)
def test_shipped_free_motions_keep_the_closure_assembled(cls):
    c = make(cls)
    for xi in FREE[cls.type]:
        np.testing.assert_allclose(c.residual(pin.exp6(xi)), 0.0, rtol=0, atol=TIGHT)
    for xi in LOCKED[cls.type]:
        assert np.abs(c.residual(pin.exp6(xi))).max() > 1e-3


@pytest.mark.parametrize("cls", SHIPPED, ids=SHIPPED_IDS)
@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_anchor_components_are_what_the_residual_sees(cls, seed):
    """At an assembled placement, the Jacobian's non-zero columns are the frame_b components
    (the others are free motions: the error model must not parametrise them)."""
    c = make(cls)
    free = FREE[cls.type][0] * (seed + 1) if FREE[cls.type] else np.zeros(6)
    J = c.jacobian(pin.exp6(free))
    seen = tuple(k for k in range(6) if np.abs(J[:, k]).max() > 1e-9)
    assert seen == cls.anchor_components
    # frame_a's block is a subset of frame_b's visible components: it adds only what the free
    # relative motion keeps apart
    assert set(cls.frame_a_components) <= set(cls.anchor_components)
