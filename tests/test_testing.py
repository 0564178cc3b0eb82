"""Tests of :mod:`prru_pin.testing`: the conformance checks an extension runs on its own kinds.

They run on every registered measurement kind (configured as the package uses it: with a
reflector, as a nest of known points, as a marker set whose points are identified) and every
registered closure type; then on a range finder defined here, out of the package, with only the
five required members of :class:`~prru_pin.measures.MeasurementKind` (everything else from the
defaults), registered and removed again; and they are shown to fail on a deliberately wrong
Jacobian, a wrong shape and a wrong unit.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin
import pytest

import prru_pin.gauge  # noqa: F401  # registers the height gauge: every shipped kind is checked
from prru_pin import measures
from prru_pin.closures import Closure3D, LoopClosure, closure_class, closure_types
from prru_pin.measures import (
    MeasurementKind,
    detect_kind,
    measurement_kind,
    measurement_kinds,
    register_measurement,
)
from prru_pin.reflectors import ReflectorsMeasurement
from prru_pin.testing import (
    check_closure_type,
    check_measurement_kind,
    closure_type_problems,
    measurement_kind_problems,
)

REFLECTOR = (0.12, 0.05, 0.03)
NEST = ((0.1, 0.0, 0.0), (0.0, 0.1, 0.02), (0.03, 0.0, 0.1))
SEEDS = (0, 1)
SEED_IDS = [f"seed{s}" for s in SEEDS]
#: The out-of-tree kind's registry name; the fixture that registers it removes it again.
RANGE = "test_range"


@pytest.mark.parametrize("name", measurement_kinds(), ids=str)
@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_every_registered_kind_conforms(name, seed):
    check_measurement_kind(measurement_kind(name, reflector=REFLECTOR), seed=seed)


@pytest.mark.parametrize("points_known", [True, False], ids=["known", "identified"])
def test_marker_sets_conform(points_known):
    kind = ReflectorsMeasurement(np.array(NEST), points_known=points_known)
    assert kind.points_unknown is not points_known  # the identified points' Jacobian is checked
    check_measurement_kind(kind)


@pytest.mark.parametrize("type_name", closure_types(), ids=str)
@pytest.mark.parametrize("seed", SEEDS, ids=SEED_IDS)
def test_every_registered_closure_type_conforms(type_name, seed):
    check_closure_type(closure_class(type_name), seed=seed)


# ------------------------------------------------------------------------- an out-of-tree kind
@dataclass(frozen=True, eq=False)
class RangeMeasurement(MeasurementKind):
    """A range finder at the device origin: the distance [m] to the measured frame's origin.

    Only the five required members: the CSV column (``test_range``), its unit, the weights, the
    noise, the error norms and the block come from the defaults.
    """

    name: ClassVar[str] = RANGE
    residual_units: ClassVar[tuple[str, ...]] = ("m",)

    def predict(self, dMm: pin.SE3) -> np.ndarray:
        return np.array([np.linalg.norm(dMm.translation)])

    def residual(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return measured - self.predict(dMm)

    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        # t -> t + R v for a local twist (v, w): d|t| = t^T R v / |t|
        t = dMm.translation
        return -np.r_[t @ dMm.rotation / np.linalg.norm(t), np.zeros(3)].reshape(1, 6)


@dataclass(frozen=True, eq=False)
class WrongSignRange(RangeMeasurement):
    """The range finder with its Jacobian's sign flipped (the residual's, not the reading's)."""

    def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
        return -super().twist_jacobian(dMm, measured)


@dataclass(frozen=True, eq=False)
class WideRange(RangeMeasurement):
    """Two values read for one residual row, one column declared."""

    def predict(self, dMm: pin.SE3) -> np.ndarray:
        return np.r_[super().predict(dMm), 0.0]


@dataclass(frozen=True, eq=False)
class MillimetreRange(RangeMeasurement):
    """A residual in a unit the package does not know."""

    residual_units: ClassVar[tuple[str, ...]] = ("mm",)


@pytest.fixture()
def range_kind():
    """:class:`RangeMeasurement` registered for one test, then removed (the package has no
    public "unregister": kinds register once, at import; the test touches the private registry
    only to undo its own registration)."""
    assert RANGE not in measurement_kinds()
    register_measurement(RangeMeasurement)
    try:
        yield RangeMeasurement
    finally:
        del measures._REGISTRY[RANGE]
    assert RANGE not in measurement_kinds()


def test_an_out_of_tree_kind_conforms_with_the_defaults(range_kind):
    kind = measurement_kind(RANGE)
    check_measurement_kind(kind)
    assert (kind.dim, kind.columns, kind.column_units, kind.width) == (1, (RANGE,), ("m",), 1)
    np.testing.assert_array_equal(kind.weights(1e-5, 2e-5), [1 / 1e-5])  # 1 / sigma of "m"
    assert kind.block_components == (0, 1, 2, 3, 4, 5)
    assert kind.with_reflector(REFLECTOR) is kind  # no reflector field: nothing to replace
    assert type(detect_kind(["a", RANGE], "range.csv")) is RangeMeasurement


@pytest.mark.parametrize(
    ("kind", "problem"),
    [
        (WrongSignRange(), r"twist_jacobian\(\) differs from finite differences by \d"),
        (WideRange(), r"predict\(\) has shape \(2,\); expected \(1,\)"),
        (MillimetreRange(), r"residual_units = \('mm',\) with dim = 1; expected dim >= 1 units"),
    ],
    ids=["wrong-jacobian", "wrong-width", "wrong-unit"],
)
def test_the_kind_checks_fail_on_a_wrong_kind(kind, problem):
    with pytest.raises(AssertionError, match=problem):
        check_measurement_kind(kind)


def test_a_wrong_device_rule_is_caught():
    """A Jacobian in the device's axes instead of the measured frame's (R missing) is right for
    the identity rotation only: the finite differences at O(1) rotations see it."""

    @dataclass(frozen=True, eq=False)
    class UnrotatedRange(RangeMeasurement):
        def twist_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
            t = dMm.translation
            return -np.r_[t / np.linalg.norm(t), np.zeros(3)].reshape(1, 6)

    problems = measurement_kind_problems(UnrotatedRange())
    assert any(p.startswith("twist_jacobian() differs") for p in problems), problems
    assert any(p.startswith("the device-frame rule") for p in problems), problems


def test_a_wrong_points_jacobian_is_caught():
    @dataclass(frozen=True, eq=False)
    class ShiftedNest(ReflectorsMeasurement):
        def points_jacobian(self, dMm: pin.SE3, measured: np.ndarray) -> np.ndarray:
            return -super().points_jacobian(dMm, measured)

    kind = ShiftedNest(np.array(NEST), points_known=False)
    problems = measurement_kind_problems(kind)
    assert problems == [problems[0]] and "points_jacobian() differs" in problems[0], problems


def test_an_unconfigured_kind_is_reported():
    [problem] = measurement_kind_problems(ReflectorsMeasurement())
    assert problem.startswith("require_configured() raises MeasurementError: reflectors: no ")


# ------------------------------------------------------------------------ an out-of-tree closure
@dataclass(frozen=True, eq=False)
class SwappedBall(Closure3D):
    """A ball joint whose Jacobian uses R^T for R (right at the identity only)."""

    type: ClassVar[str] = "test_swapped_ball"

    def jacobian(self, aMb: pin.SE3) -> np.ndarray:
        return np.hstack([aMb.rotation.T, np.zeros((3, 3))])


@dataclass(frozen=True, eq=False)
class OverAnchoredBall(Closure3D):
    """A ball joint that claims to see frame_b's rotations as well."""

    type: ClassVar[str] = "test_overanchored_ball"
    anchor_components: ClassVar[tuple[int, ...]] = (0, 1, 2, 3, 4, 5)


def test_the_closure_checks_fail_on_a_wrong_jacobian():
    with pytest.raises(AssertionError, match=r"jacobian\(\) differs from finite differences"):
        check_closure_type(SwappedBall)


def test_the_closure_checks_fail_on_wrong_anchor_components():
    [problem] = closure_type_problems(OverAnchoredBall)
    assert problem == (
        "the Jacobian sees components (0, 1, 2) when assembled; anchor_components = "
        "(0, 1, 2, 3, 4, 5)"
    )


def test_a_closure_instance_is_checked_as_given():
    ball = Closure3D(name="ball", frame_a="a", frame_b="b", frame_a_id=3, frame_b_id=4)
    assert closure_type_problems(ball) == []
    shifted = dataclasses.replace(ball, name="other")
    assert isinstance(shifted, LoopClosure) and closure_type_problems(shifted) == []
