"""Simulated calibration experiments: a true robot, a measuring device, noisy readings."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ..error_model import DEFAULT_ADMISSIBLE, ErrorModel, build_error_model
from ..kinematics import sample_workspace, solve_forward_kinematics_batch
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, MeasurementKind, Measurements
from ..model import ClosedLoopModel

#: Default error magnitudes of a simulated robot: every placement component ~N(0, sigma) [m, rad].
ERROR_POSITION = 1e-3
ERROR_ORIENTATION = 1e-3


@dataclass(frozen=True)
class Simulation:
    """A simulated calibration experiment.

    Attributes:
        measurements: the noisy readings (device frame).
        truth_measurements: the same readings without noise.
        params_true: (n,) [m, rad] the true robot's full error parameters (NaN when unknown).
        device_M_base: the true placement of ``base`` in the device frame.
        truth: the true robot's model.
        em: the error model the truth was built with.
        q_true: (m, nq) the true configurations.
    """

    measurements: Measurements
    truth_measurements: Measurements
    params_true: np.ndarray
    device_M_base: pin.SE3
    truth: ClosedLoopModel
    em: ErrorModel
    q_true: np.ndarray


def random_device_placement(rng: np.random.Generator) -> pin.SE3:
    """A laser-tracker placement 1.5-3 m away from the base, any heading, a few degrees of tilt."""
    heading = rng.uniform(-math.pi, math.pi)
    distance = rng.uniform(1.5, 3.0)
    R = pin.rpy.rpyToMatrix(*rng.normal(0, 0.05, 2), rng.uniform(-math.pi, math.pi))
    base_in_device = np.array(
        [distance * math.cos(heading), distance * math.sin(heading), rng.uniform(-0.5, 0.5)]
    )
    return pin.SE3(R, base_in_device)


def random_errors(
    em: ErrorModel, rng: np.random.Generator, sigma_position: float, sigma_orientation: float
) -> np.ndarray:
    """(n,) full error vector with every linear component ~N(0, sigma_position) [m] and every
    angular one ~N(0, sigma_orientation) [rad]."""
    sig = np.array([sigma_position if u == "m" else sigma_orientation for u in em.units])
    return rng.normal(0.0, 1.0, em.n) * sig


def simulate(
    clm: ClosedLoopModel,
    n_poses: int = 100,
    *,
    seed: int = 0,
    measure: str | MeasurementKind = "pose",
    error_position: float = ERROR_POSITION,
    error_orientation: float = ERROR_ORIENTATION,
    noise_position: float = NOISE_POSITION,
    noise_orientation: float = NOISE_ORIENTATION,
    device_M_base: pin.SE3 | None = None,
    reflector: ArrayLike | None = None,
    params_true: ArrayLike | None = None,
    actuators: ArrayLike | None = None,
    truth: ClosedLoopModel | None = None,
    admissible: str = DEFAULT_ADMISSIBLE,
) -> Simulation:
    """Simulate measurements of a true robot = nominal + random errors on every placement.

    Args:
        clm: the nominal model.
        n_poses: number of poses (ignored when ``actuators`` is given).
        seed: seed of every random draw.
        measure: a measurement kind or its name (``"pose"``, ``"position"``, ...). A marker set
            with its points unknown draws errors of the points too (``em.measure(params_true)``
            has the true ones) and its readings carry the kind as given (the points a guess):
            to calibrate from the data alone, simulate with the true points known and give the
            calibration ``ReflectorsMeasurement(count=k)`` readings.
        error_position, error_orientation: std of every linear [m] / angular [rad] error component.
        noise_position: std of the position noise per axis [m].
        noise_orientation: std of the orientation noise per axis [rad] (local rotation vector).
        device_M_base: base in the device frame; None draws a random tracker placement.
        reflector: (3,) [m] reflector point in the measured frame (kinds of a point).
        params_true: (n,) use these errors instead of drawing them.
        actuators: (m, n_act) use these actuator positions instead of sampling the workspace.
        truth: measure this true robot instead (``params_true`` is then only recorded; e.g. a
            pose-measure truth measured with a position reflector).
        admissible: the error model of a redundant closure system the errors are drawn in
            (``"auto"``, ``"components"``, ``"subspace"``:
            :func:`prru_pin.error_model.build_error_model`).

    Returns:
        The simulation, measurements included.
    """
    rng = np.random.default_rng(seed)
    em = build_error_model(clm, measure, reflector=reflector, admissible=admissible)
    if truth is None:
        params = (
            random_errors(em, rng, error_position, error_orientation)
            if params_true is None
            else em.check_parameters(params_true)
        )
        truth = em.apply(params)
    else:  # the caller built the truth: its parameters are unknown unless given
        params = np.full(em.n, np.nan) if params_true is None else np.asarray(params_true, float)
    dMb = random_device_placement(rng) if device_M_base is None else device_M_base
    if actuators is None:
        actuators = sample_workspace(clm, n_poses, seed=seed + 1).actuators
    acts = np.atleast_2d(np.asarray(actuators, dtype=float))
    kind = em.kind
    # unknown marker points: the truth reads them where its parameters put them
    reads = em.measure(params) if np.isfinite(params).all() else kind
    fks = solve_forward_kinematics_batch(truth, acts)
    clean = np.array([reads.predict(dMb * fk.oMplatform) for fk in fks])
    noisy = np.array([kind.add_noise(v, rng, noise_position, noise_orientation) for v in clean])
    source = f"simulation(seed={seed})"
    return Simulation(
        measurements=Measurements(acts.copy(), noisy, kind, source),
        truth_measurements=Measurements(acts.copy(), clean, kind, source + ", noise-free"),
        params_true=params,
        device_M_base=dMb,
        truth=truth,
        em=em,
        q_true=np.array([fk.q for fk in fks]),
    )


__all__ = [
    "ERROR_ORIENTATION",
    "ERROR_POSITION",
    "Simulation",
    "random_device_placement",
    "random_errors",
    "simulate",
]
