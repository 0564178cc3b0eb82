"""Tests of :mod:`prru_pin.measures` (and the height gauge of :mod:`prru_pin.gauge`).

Every registered measurement kind is checked against the contract of
:class:`~prru_pin.measures.MeasurementKind`: shapes, a zero residual at the prediction, the twist
Jacobian and the device-frame Jacobian rule of the calibration against central finite differences,
noise-free simulation, error norms and reflectors. Then the detection of a kind from file columns,
the :class:`~prru_pin.measures.Measurements` container, and the validation of reflectors and
quaternions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin
import pytest

import prru_pin as pp
from prru_pin import measures
from prru_pin.exceptions import InvalidValueError, MeasurementError, RegistrationError
from prru_pin.gauge import HeightMeasurement
from prru_pin.measures import (
    MeasurementKind,
    Measurements,
    PointMeasurement,
    PoseMeasurement,
    detect_kind,
    measurement_kind,
    measurement_kinds,
    missing_columns,
    register_measurement,
)
from prru_pin.reflectors import ReflectorsMeasurement

REFLECTOR = (0.12, 0.05, 0.03)
OTHER_REFLECTOR = (-0.02, 0.07, 0.11)
SHIPPED_KINDS = ("pose", "position", "height", "reflectors")
KIND_CLASSES = {
    "pose": PoseMeasurement,
    "position": PointMeasurement,
    "height": HeightMeasurement,
    "reflectors": ReflectorsMeasurement,
}
SEEDS = (0, 1, 2)

#: Rounding level of a few composed O(1) placements and a quaternion round trip [m, rad].
TIGHT = 1e-12
#: Central-difference step [m, rad]: truncation O(h^2) ~ 1e-12 (second derivatives of the
#: residuals are O(1) for O(1) placements and readings 5 cm / 0.1 rad off), rounding
#: O(eps |r| / h) ~ 1e-10.
FD_STEP = 1e-6
#: Tolerance of a finite-difference Jacobian: 1000x the larger error above and 1e5 below the
#: O(0.1 - 1) entries by which a wrong Jacobian (a sign, a missing lever arm, a frame) differs.
FD_TOL = 1e-7
#: Large simulated noise [m], [rad]: the reading is then far from the prediction, so a Jacobian that
#: is only right at a zero residual (e.g. the pose's Jlog6(E) replaced by I) fails the check.
BIG_NOISE_POSITION = 0.05
BIG_NOISE_ORIENTATION = 0.1


def kind_of(name: str):
    return measurement_kind(name, reflector=REFLECTOR)


def random_placement(rng: np.random.Generator) -> pin.SE3:
    """An O(1) placement: translation in a 1 m cube, rotation angle < sqrt(3) rad."""
    return pin.exp6(rng.uniform(-1.0, 1.0, 6))


def noisy_reading(kind, dMm: pin.SE3, rng: np.random.Generator) -> np.ndarray:
    return kind.add_noise(kind.predict(dMm), rng, BIG_NOISE_POSITION, BIG_NOISE_ORIENTATION)


def fd(fun, h: float = FD_STEP) -> np.ndarray:
    """(dim, 6) central differences of fun(h e_k) over the 6 twist components."""
    cols = []
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        cols.append((fun(e) - fun(-e)) / (2 * h))
    return np.column_stack(cols)


KINDS = measurement_kinds()


@pytest.fixture(params=KINDS, ids=KINDS)
def kind(request):
    return kind_of(request.param)


@pytest.fixture(params=SEEDS, ids=[f"seed{s}" for s in SEEDS])
def seed(request) -> int:
    return request.param


# ------------------------------------------------------------------------------------ registry
def test_shipped_kinds_are_registered():
    assert set(SHIPPED_KINDS) <= set(measurement_kinds())
    for name, cls in KIND_CLASSES.items():
        assert type(kind_of(name)) is cls
        assert cls.name == name


def test_unknown_kind_lists_the_valid_ones():
    with pytest.raises(pp.UnknownNameError, match=r"unknown measurement kind 'laser'; valid: pose"):
        measurement_kind("laser")


def test_a_kind_must_write_five_members_only():
    """The math is required (``name`` a class constant without a default, the rest abstract);
    the file schema, simulation and registration hooks have defaults."""
    assert MeasurementKind.__abstractmethods__ == {
        "residual_units",
        "predict",
        "residual",
        "twist_jacobian",
    }
    assert not hasattr(MeasurementKind, "name")


@dataclass(frozen=True, eq=False)
class _OtherPose(PoseMeasurement):
    """A pose kind of another class under the shipped name (not decorated)."""


@dataclass(frozen=True, eq=False)
class _Unfinished(MeasurementKind):
    """A kind that writes its name and its residual's units, not its math."""

    name: ClassVar[str] = "test_unfinished"
    residual_units: ClassVar[tuple[str, ...]] = ("m",)


@dataclass(frozen=True, eq=False)
class _Nameless(PoseMeasurement):
    name: ClassVar[str] = " "


@pytest.mark.parametrize(
    ("cls", "match"),
    [
        (
            _OtherPose,
            r"cannot register (tests\.)?test_measures\._OtherPose as measurement kind 'pose': "
            r"'pose' is prru_pin\.measures\.PoseMeasurement already; pass replace=True",
        ),
        (_Unfinished, r"'test_unfinished': it does not define predict, residual, twist_jacobian"),
        (_Nameless, r"as measurement kind ' ': its name must be a non-empty string"),
        (int, r"builtins\.int as measurement kind None: not a subclass of .*MeasurementKind"),
    ],
    ids=["duplicate", "abstract", "empty-name", "not-a-kind"],
)
def test_registry_refuses_a_bad_class(cls, match):
    before = dict(measures._REGISTRY)
    with pytest.raises(RegistrationError, match=match):
        register_measurement(cls)
    assert measures._REGISTRY == before


def test_registry_replaces_only_when_asked():
    """``replace=True`` takes the name (the decorator form); re-registering the same class is
    silent. The test puts the shipped class back through the same public call."""
    assert register_measurement(PoseMeasurement) is PoseMeasurement
    try:
        assert register_measurement(replace=True)(_OtherPose) is _OtherPose
        assert type(measurement_kind("pose")) is _OtherPose
    finally:
        register_measurement(PoseMeasurement, replace=True)
    assert type(measurement_kind("pose")) is PoseMeasurement


# ------------------------------------------------------------------------------------ contract
def test_predict_has_width_entries(kind, seed):
    rng = np.random.default_rng(seed)
    value = kind.predict(random_placement(rng))
    assert value.shape == (kind.width,)
    assert kind.width == len(kind.columns)


def test_residual_zero_at_prediction(kind, seed):
    rng = np.random.default_rng(seed)
    dMm = random_placement(rng)
    r = kind.residual(dMm, kind.predict(dMm))
    assert r.shape == (kind.dim,)
    np.testing.assert_allclose(r, np.zeros(kind.dim), rtol=0, atol=TIGHT)


def test_twist_jacobian_matches_finite_differences(kind, seed):
    rng = np.random.default_rng(seed)
    dMm = random_placement(rng)
    measured = noisy_reading(kind, dMm, rng)
    # the reading is not the prediction: the Jacobian is checked away from a zero residual
    assert np.linalg.norm(kind.residual(dMm, measured)) > 1e-3
    J = kind.twist_jacobian(dMm, measured)
    assert J.shape == (kind.dim, 6)
    J_fd = fd(lambda e: kind.residual(dMm * pin.exp6(e), measured))
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=FD_TOL)


def test_device_frame_jacobian_rule(kind, seed):
    """``device_M_base exp6(xi)`` moves the residual by ``T Ad(oMm^-1) xi`` (the calibration's
    device columns, :meth:`prru_pin.calibration.CalibrationProblem.jacobian`)."""
    rng = np.random.default_rng(seed)
    dMb, oMm = random_placement(rng), random_placement(rng)
    measured = noisy_reading(kind, dMb * oMm, rng)
    J = kind.twist_jacobian(dMb * oMm, measured) @ oMm.inverse().action
    J_fd = fd(lambda xi: kind.residual(dMb * pin.exp6(xi) * oMm, measured))
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=FD_TOL)


def test_weights_positive(kind):
    w = kind.weights(pp.measures.NOISE_POSITION, pp.measures.NOISE_ORIENTATION)
    assert w.shape == (kind.dim,)
    assert (w > 0).all()
    # 1 / sigma of each row's unit
    sigma = {"m": pp.measures.NOISE_POSITION, "rad": pp.measures.NOISE_ORIENTATION}
    np.testing.assert_allclose(w, [1 / sigma[u] for u in kind.residual_units], rtol=1e-15)


def test_residual_units(kind):
    assert len(kind.residual_units) == kind.dim
    assert set(kind.residual_units) <= {"m", "rad"}


def test_block_map_shape(kind):
    B = kind.block_map()
    assert B.shape == (len(kind.block_components), 6)
    assert len(kind.block_labels) == len(kind.block_components)


def test_points_are_known_unless_a_kind_says_otherwise(kind, seed):
    """Every shipped kind built with its point has no point unknowns: nothing moves, no columns."""
    dMm = random_placement(np.random.default_rng(seed))
    assert not kind.points_unknown
    assert kind.with_points_moved(np.ones(3)) is kind
    assert kind.points_jacobian(dMm, kind.predict(dMm)).shape == (kind.dim, 0)


def test_add_noise_zero_is_clean(kind, seed):
    rng = np.random.default_rng(seed)
    clean = kind.predict(random_placement(rng))
    noisy = kind.add_noise(clean, rng, 0.0, 0.0)
    assert noisy.shape == (kind.width,)
    # a pose goes through a quaternion -> matrix -> quaternion round trip: rounding only
    np.testing.assert_allclose(noisy, clean, rtol=0, atol=TIGHT)


def test_add_noise_changes_the_value(kind, seed):
    rng = np.random.default_rng(seed)
    clean = kind.predict(random_placement(rng))
    assert np.abs(kind.add_noise(clean, rng, 1e-3, 1e-3) - clean).max() > 1e-6


def test_errors_of_the_prediction(kind, seed):
    rng = np.random.default_rng(seed)
    dMm = random_placement(rng)
    position, orientation = kind.errors(dMm, kind.predict(dMm))
    assert position == pytest.approx(0.0, abs=TIGHT)
    if "rad" in kind.residual_units:
        assert orientation == pytest.approx(0.0, abs=TIGHT)
    else:
        assert np.isnan(orientation)


def test_errors_of_a_noisy_reading_are_positive(kind, seed):
    rng = np.random.default_rng(seed)
    dMm = random_placement(rng)
    position, _ = kind.errors(dMm, noisy_reading(kind, dMm, rng))
    assert position > 1e-4


def test_with_reflector(kind):
    moved = kind.with_reflector(OTHER_REFLECTOR)
    if isinstance(kind, PointMeasurement):
        assert type(moved) is type(kind)
        np.testing.assert_array_equal(moved.reflector, OTHER_REFLECTOR)
        np.testing.assert_array_equal(kind.reflector, REFLECTOR)  # the original is unchanged
    elif isinstance(kind, ReflectorsMeasurement):  # a nest of one reflector here
        assert type(moved) is type(kind)
        np.testing.assert_array_equal(moved.reflectors, [OTHER_REFLECTOR])
        np.testing.assert_array_equal(kind.reflectors, [REFLECTOR])
    else:
        assert moved is kind


def test_reflector_is_measured(kind):
    """A point kind's prediction is the reflector's position in the device frame."""
    rng = np.random.default_rng(5)
    dMm = random_placement(rng)
    if isinstance(kind, (PointMeasurement, ReflectorsMeasurement)):
        point = dMm.act(np.array(REFLECTOR))
        np.testing.assert_allclose(kind.predict(dMm), point[3 - kind.width :], rtol=0, atol=TIGHT)
    else:
        np.testing.assert_allclose(kind.predict(dMm), pin.SE3ToXYZQUAT(dMm), rtol=0, atol=TIGHT)


# ------------------------------------------------------------------------------------ detection
@pytest.mark.parametrize(
    ("columns", "expected"),
    [
        (["x", "y", "z", "qx", "qy", "qz", "qw"], "pose"),
        (["q1", "qw", "x", "qz", "y", "z", "qy", "qx", "q2"], "pose"),
        (["x", "y", "z"], "position"),
        (["q1", "z", "y", "x", "comment"], "position"),
        (["z"], "height"),
        (["q1", "q2", "q3", "z"], "height"),
    ],
    ids=["pose", "pose-shuffled", "position", "position-extra", "height", "height-actuators"],
)
def test_detect_kind(columns, expected):
    kind = detect_kind(columns, "file.csv")
    assert type(kind) is KIND_CLASSES[expected]
    assert kind.name == expected


@pytest.mark.parametrize(
    ("columns", "has", "missing", "fallback"),
    [
        (["x", "y", "z", "qx", "qy"], "qx, qy", "qz, qw", "position"),
        (["x", "y", "z", "qw"], "qw", "qx, qy, qz", "position"),
        (["z", "qw"], "qw", "x, y, qx, qy, qz", "height"),
    ],
    ids=["half-quaternion", "qw-only", "height-with-qw"],
)
def test_detect_kind_partial_pose(columns, has, missing, fallback):
    with pytest.raises(
        MeasurementError,
        match=rf"^file\.csv: only some pose columns: has {has}, missing {missing}; give all of "
        rf"x, y, z, qx, qy, qz, qw \(pose measurements\) or none \({fallback}\)$",
    ):
        detect_kind(columns, "file.csv")


@pytest.mark.parametrize(
    "columns", [[], ["q1", "q2", "q3"], ["x", "y"]], ids=["none", "actuators", "x-y"]
)
def test_detect_kind_none(columns):
    assert detect_kind(columns, "file.csv") is None


@pytest.mark.parametrize(
    ("columns", "expected"),
    [
        # position shares x, y and lacks z; pose shares as much but lacks more
        (["x", "y"], ("z",)),
        # position shares x (height shares nothing): its missing columns, not the gauge's z
        (["q1", "x"], ("y", "z")),
        # nothing shared: the kind that misses the fewest, the one-column height gauge
        ([], ("z",)),
        (["x", "y", "qx", "qy", "qz", "qw"], ("z",)),
        # a quaternion without a position: the pose's position columns
        (["qx", "qy", "qz", "qw"], ("x", "y", "z")),
        (["x", "y", "z"], ()),
    ],
    ids=["x-y", "x", "none", "pose-without-z", "quaternion-only", "complete"],
)
def test_missing_columns(columns, expected):
    assert missing_columns(columns) == expected


# ------------------------------------------------------------------------------------ container
def test_measurements_wrong_width(kind):
    with pytest.raises(
        MeasurementError,
        match=rf"^<array>: values has shape \(4, {kind.width + 1}\); expected \(4, {kind.width}\)",
    ):
        Measurements(np.zeros((4, 3)), np.zeros((4, kind.width + 1)), kind)


def test_measurements_wrong_rows():
    with pytest.raises(MeasurementError, match=r"values has shape \(3, 7\); expected \(4, 7\)"):
        Measurements(np.zeros((4, 3)), np.zeros((3, 7)))


def test_measurements_default_kind_is_pose():
    assert type(Measurements(np.zeros((2, 3)), np.zeros((2, 7))).kind) is PoseMeasurement


def test_measurements_are_read_only(kind):
    rng = np.random.default_rng(0)
    values = np.array([kind.predict(random_placement(rng)) for _ in range(4)])
    actuators = rng.uniform(-0.05, 0.05, (4, 3))
    meas = Measurements(actuators, values, kind)
    with pytest.raises(ValueError, match="read-only"):
        meas.values[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        meas.actuators[0, 0] = 1.0
    # copies: changing the inputs does not change the measurements
    values[0, 0] += 1.0
    assert meas.values[0, 0] != values[0, 0]


def test_subset_keeps_kind(kind):
    rng = np.random.default_rng(1)
    values = np.array([kind.predict(random_placement(rng)) for _ in range(5)])
    meas = Measurements(rng.uniform(-0.05, 0.05, (5, 3)), values, kind, "f.csv")
    sub = meas.subset([3, 1])
    assert sub.kind is meas.kind
    assert sub.source == "f.csv"
    np.testing.assert_array_equal(sub.values, values[[3, 1]])
    np.testing.assert_array_equal(sub.actuators, meas.actuators[[3, 1]])


# ------------------------------------------------------------------------------------ validation
@pytest.mark.parametrize(
    "reflector",
    [(0.1, 0.2), (0.1, np.nan, 0.2), (0.1, 0.2, np.inf), (0.1, 0.2, 0.3, 0.4)],
    ids=["two-values", "nan", "inf", "four-values"],
)
@pytest.mark.parametrize("cls", [PointMeasurement, HeightMeasurement], ids=["position", "height"])
def test_bad_reflector(cls, reflector):
    with pytest.raises(InvalidValueError, match=r"^reflector = .* expected 3 finite values \[m\]"):
        cls(reflector)
    with pytest.raises(InvalidValueError, match=r"^reflector = "):
        measurement_kind(cls.name, reflector=reflector)


def test_pose_check_row_non_unit_quaternion():
    values = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.01])
    row, problem = PoseMeasurement().check_row(values, 1e-6)
    assert problem is not None
    assert "norm 1.01" in problem
    assert "(| norm - 1 | <= 1e-06)" in problem
    np.testing.assert_array_equal(row, values)


def test_pose_check_row_normalises_within_tolerance():
    q = np.array([0.1, -0.2, 0.3, 0.9])
    q *= (1 + 5e-7) / np.linalg.norm(q)  # |norm - 1| = 5e-7 <= tol 1e-6
    values = np.r_[0.1, 0.2, 0.3, q]
    given = values.copy()
    row, problem = PoseMeasurement().check_row(values, 1e-6)
    assert problem is None
    assert np.linalg.norm(row[3:]) == pytest.approx(1.0, abs=4 * np.finfo(float).eps)
    np.testing.assert_allclose(row[3:], q / np.linalg.norm(q), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(row[:3], values[:3])
    np.testing.assert_array_equal(values, given)  # the input row is not modified


@pytest.mark.parametrize("name", ["position", "height"], ids=["position", "height"])
def test_point_kinds_have_no_row_check(name):
    values = np.full(kind_of(name).width, 0.3)
    row, problem = kind_of(name).check_row(values, 1e-6)
    assert problem is None
    np.testing.assert_array_equal(row, values)


# ------------------------------------------------------------------------------------ values
def test_reading_jacobian_is_minus_the_residual_jacobian_at_the_prediction(kind, seed):
    dMm = random_placement(np.random.default_rng(seed))
    expected = -kind.twist_jacobian(dMm, kind.predict(dMm))
    np.testing.assert_allclose(kind.reading_jacobian(dMm), expected, rtol=0, atol=TIGHT)


def test_pose_reading_jacobian_is_exactly_the_identity(seed):
    # the identification Jacobian of a pose is the local twist itself: no rounding through a
    # quaternion round trip (tests/test_identifiability.py relies on it, exactly)
    dMm = random_placement(np.random.default_rng(seed))
    assert np.array_equal(PoseMeasurement().reading_jacobian(dMm), np.eye(6))


@pytest.mark.parametrize(
    ("a", "b", "equal"),
    [
        (PoseMeasurement(), PoseMeasurement(), True),
        (PointMeasurement(REFLECTOR), PointMeasurement(REFLECTOR), True),
        (PointMeasurement(REFLECTOR), PointMeasurement(OTHER_REFLECTOR), False),
        (HeightMeasurement(REFLECTOR), PointMeasurement(REFLECTOR), False),
        (PoseMeasurement(), PointMeasurement(), False),
    ],
    ids=["pose-pose", "same-point", "other-point", "height-vs-point", "pose-vs-point"],
)
def test_kinds_are_values(a, b, equal):
    assert (a == b) is equal
    if equal:
        assert hash(a) == hash(b)
    assert len({a, b}) == (1 if equal else 2)


def test_detect_kind_names_the_closest_partial_kind():
    # x and z without y: a position file missing y is likelier than a pose missing five columns
    with pytest.raises(
        MeasurementError,
        match=r"^f: only some position columns: has x, missing y; give all of x, y, z "
        r"\(position measurements\) or none \(height\)$",
    ):
        detect_kind(["q1", "x", "z"], "f")


def test_diagnose_points_that_spread_too_little(clm):
    """Readings 1000 times closer together than the predictions: metres read in other units."""
    fks = pp.solve_forward_kinematics_batch(clm, pp.sample_workspace(clm, 20, seed=3).actuators)
    frames = [fk.oMplatform for fk in fks]
    kind = PointMeasurement(REFLECTOR)
    values = np.array([kind.predict(P) for P in frames])
    assert kind.diagnose(frames, values) is None
    assert "times less than the model predicts" in kind.diagnose(frames, values / 1000)
    assert "look like millimetres" in kind.diagnose(frames, values * 1000)
