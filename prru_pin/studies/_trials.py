"""Trials and studies: one calibration experiment as a pure function of its spec, and the
cartesian design of the two sweeps (see :mod:`prru_pin.studies`)."""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, TypeAlias

import numpy as np

from .. import calibration as cal
from ..calibration.conventional import build_conventional_model
from ..exceptions import InvalidValueError, PrruError
from ..kinematics import sample_workspace
from ..loading import load_model_from_string
from ..measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements, measurement_kinds
from ..model import ClosedLoopModel
from ._backends import parallel_map

#: Position noise levels of the noise sweep, std per axis [m].
NOISE_LEVELS = (2e-6, 5e-6, 10e-6, 20e-6, 50e-6)
#: Training poses of the poses sweep.
POSE_COUNTS = (30, 50, 100, 200)
#: Training poses of the noise sweep.
BASE_POSES = 100
#: Orientation noise std [rad] per metre of position noise std: 10 um -> 20 urad, as the default.
ORIENTATION_PER_POSITION = NOISE_ORIENTATION / NOISE_POSITION
#: Held-out poses of every trial (noise-free truth).
TEST_POSES = 50
#: Reflector of point-measurement trials, in the measured frame [m] (off-centre, as the demo's).
REFLECTOR = (0.12, 0.05, 0.03)
#: The axes of a study.
AXES = ("noise", "poses")

#: Columns of a trial row in ``trials.csv``, in order (units: m, rad; errors against the truth).
TRIAL_COLUMNS = (
    "index",
    "study",
    "seed",
    "kind",
    "poses",
    "test_poses",
    "noise_position",
    "noise_orientation",
    "nominal_mean_position",
    "nominal_max_position",
    "conventional_mean_position",
    "conventional_max_position",
    "cmc_mean_position",
    "cmc_max_position",
    "cmc_iterations",
    "converged",
    "error",
)
#: Wall times of the fits [s]: in the rows, not in ``trials.csv`` (they differ run to run).
TIMING_COLUMNS = ("cmc_seconds", "conventional_seconds")

Row: TypeAlias = dict[str, Any]


# ------------------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class ModelSource:
    """What a worker process needs to rebuild the nominal model: its URDF text.

    Shipping the text (not a path) lets workers on other machines load the model without the
    file. Each process loads a source once (cached).

    Attributes:
        xml: the URDF text (xacro already expanded).
        source: where it was read from (messages).
        measured_frame: the measured frame's link.
    """

    xml: str
    source: str
    measured_frame: str

    @classmethod
    def of(cls, clm: ClosedLoopModel) -> ModelSource:
        """The source of a loaded model."""
        return cls(clm.urdf_xml, clm.source, clm.measured_frame)

    def load(self) -> ClosedLoopModel:
        """The model (loaded once per process)."""
        return _load_source(self)


@functools.lru_cache(maxsize=4)
def _load_source(source: ModelSource) -> ClosedLoopModel:
    return load_model_from_string(
        source.xml, source=source.source, measured_frame=source.measured_frame
    )


def default_source(source: ModelSource | None) -> ModelSource:
    """``source``, or the shipped 3-PRRU's when None."""
    if source is not None:
        return source
    from ..loading import load_model

    return ModelSource.of(load_model())


@dataclass(frozen=True)
class TrialSpec:
    """One calibration trial.

    Attributes:
        index: position of the trial in its study (rows are sorted by it).
        study: the sweep it belongs to (``"noise"`` or ``"poses"``; any label for own designs).
        seed: seed of the true robot, device frame, poses and noise.
        noise_position: position noise std per axis [m].
        noise_orientation: orientation noise std per axis [rad].
        poses: training poses.
        kind: measurement kind (a name of :func:`prru_pin.measures.measurement_kinds`).
        test_poses: held-out poses.
    """

    index: int
    study: str
    seed: int
    noise_position: float
    noise_orientation: float
    poses: int
    kind: str = "pose"
    test_poses: int = TEST_POSES


def trial_seeds(seed: int, trials: int) -> list[int]:
    """Seeds of ``trials`` robots from one study seed (``SeedSequence(seed).spawn``).

    Args:
        seed: the study's seed (>= 0).
        trials: how many robots.

    Returns:
        One 32-bit seed per robot; robot ``k``'s seed does not depend on ``trials``.
    """
    children = np.random.SeedSequence(seed).spawn(trials)
    return [int(c.generate_state(1)[0]) for c in children]


def _check_levels(name: str, values: Sequence[float], low: float, high: float) -> None:
    ok = len(values) > 0 and all(math.isfinite(v) and low < v <= high for v in values)
    if not ok or len(set(values)) != len(values):
        raise InvalidValueError(name, list(values), f"distinct values in ({low:g}, {high:g}]")


def study_design(
    trials: int,
    seed: int,
    *,
    noise_levels: Sequence[float] = NOISE_LEVELS,
    pose_counts: Sequence[int] = POSE_COUNTS,
    poses: int = BASE_POSES,
    kind: str = "pose",
    test_poses: int = TEST_POSES,
) -> list[TrialSpec]:
    """The specs of a study: the noise sweep, then the poses sweep, ``trials`` robots per level.

    Args:
        trials: robots per level (>= 1).
        seed: the study's seed (>= 0); robot ``k`` has the same seed at every level.
        noise_levels: position noise std per axis of the noise sweep [m] (orientation:
            :data:`ORIENTATION_PER_POSITION` times it [rad]).
        pose_counts: training poses of the poses sweep (at 10 um / 20 urad noise).
        poses: training poses of the noise sweep.
        kind: measurement kind of every trial.
        test_poses: held-out poses of every trial.

    Returns:
        The specs, indexed 0, 1, ... in that order.

    Raises:
        InvalidValueError: a count below 1, a negative seed, an empty or repeated level list, a
            noise level not in (0, 1] m, an unknown kind.
    """
    for name, value in (("trials", trials), ("poses", poses), ("test_poses", test_poses)):
        if int(value) != value or value < 1:
            raise InvalidValueError(name, value, "an integer >= 1")
    if int(seed) != seed or seed < 0:
        raise InvalidValueError("seed", seed, "an integer >= 0")
    _check_levels("noise_levels", [float(v) for v in noise_levels], 0.0, 1.0)
    _check_levels("pose_counts", [float(n) for n in pose_counts], 0.0, math.inf)
    if any(int(n) != n for n in pose_counts):
        raise InvalidValueError("pose_counts", list(pose_counts), "integers >= 1")
    if kind not in measurement_kinds():
        raise InvalidValueError("kind", kind, " or ".join(measurement_kinds()))
    seeds = trial_seeds(seed, trials)
    levels = [("noise", float(v), int(poses)) for v in noise_levels]
    levels += [("poses", NOISE_POSITION, int(n)) for n in pose_counts]
    specs: list[TrialSpec] = []
    for study, noise, n in levels:
        for s in seeds:
            specs.append(
                TrialSpec(
                    index=len(specs),
                    study=study,
                    seed=s,
                    noise_position=noise,
                    noise_orientation=noise * ORIENTATION_PER_POSITION,
                    poses=n,
                    kind=kind,
                    test_poses=int(test_poses),
                )
            )
    return specs


# ------------------------------------------------------------------------------------- one trial
def _held_out(prefix: str, clm, truth: Measurements, device_M_base) -> Row:
    s = cal.pose_errors(clm, truth, device_M_base).summary()
    return {
        f"{prefix}_mean_position": float(s.mean_position),
        f"{prefix}_max_position": float(s.max_position),
    }


def _not_run(prefix: str) -> Row:
    return {f"{prefix}_mean_position": math.nan, f"{prefix}_max_position": math.nan}


def _reads_poses(meas: Measurements) -> bool:
    """Whether the readings fix the measured frame (what the conventional model needs)."""
    return meas.n > 0 and meas.kind.measured_frame(meas.values[0]) is not None


def why_not_conventional(clm: ClosedLoopModel) -> str | None:
    """Why the conventional (PRRU inverse-kinematics) model does not apply to a mechanism, or
    None when it does. Where it does not, its columns are no failure, only not run."""
    try:
        build_conventional_model(clm)
    except InvalidValueError as exc:
        return str(exc)
    return None


def run_trial(source: ModelSource, spec: TrialSpec) -> Row:
    """Simulate one trial and calibrate it with both models (see the module doc).

    Args:
        source: the nominal model.
        spec: the trial.

    Returns:
        One flat row: every name of :data:`TRIAL_COLUMNS` and :data:`TIMING_COLUMNS`, floats in
        m and s, ints, str; the conventional columns are NaN for readings that are not poses.

    Raises:
        PrruError: the simulation failed (a fit's failure is recorded in the row instead).
    """
    clm = source.load()
    ws = sample_workspace(clm, spec.test_poses + spec.poses, seed=spec.seed)
    sim = cal.simulate(
        clm,
        seed=spec.seed,
        measure=spec.kind,
        reflector=REFLECTOR,
        actuators=ws.actuators,
        noise_position=spec.noise_position,
        noise_orientation=spec.noise_orientation,
    )
    truth = sim.truth_measurements.subset(np.arange(spec.test_poses))
    train = sim.measurements.subset(np.arange(spec.test_poses, spec.test_poses + spec.poses))
    row: Row = {k: v for k, v in asdict(spec).items() if k in TRIAL_COLUMNS}
    row.update(_held_out("nominal", clm, truth, sim.device_M_base))
    errors = []
    try:
        cmc = cal.calibrate(
            clm, train, noise_position=spec.noise_position, noise_orientation=spec.noise_orientation
        )
        row.update(_held_out("cmc", cmc.model, truth, cmc.device_M_base))
        row.update(
            cmc_iterations=int(cmc.fit.iterations),
            converged=int(cmc.fit.converged),
            cmc_seconds=float(cmc.fit.seconds),
        )
    except PrruError as exc:
        errors.append(f"cmc: {exc}")
        row.update(_not_run("cmc"), cmc_iterations=0, converged=0, cmc_seconds=math.nan)
    row.update(_not_run("conventional"), conventional_seconds=math.nan)
    if _reads_poses(train) and why_not_conventional(clm) is None:
        try:
            conv = cal.calibrate_conventional(clm, train)
            row.update(_held_out("conventional", conv.model, truth, conv.device_M_base))
            row["conventional_seconds"] = float(conv.fit.seconds)
        except PrruError as exc:
            errors.append(f"conventional: {exc}")
    row["error"] = "; ".join(" ".join(e.split()) for e in errors)
    return {k: row[k] for k in (*TRIAL_COLUMNS, *TIMING_COLUMNS)}


def run_trials(
    specs: Sequence[TrialSpec],
    *,
    source: ModelSource | None = None,
    backend: str = "local",
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
) -> list[Row]:
    """Run independent trials on a backend (:func:`parallel_map`).

    Args:
        specs: the trials (distinct indices).
        source: the nominal model (None: the shipped 3-PRRU).
        backend, workers, scheduler, progress: see :func:`parallel_map`.

    Returns:
        The rows of :func:`run_trial`, sorted by trial index.

    Raises:
        InvalidValueError: repeated indices, or a backend problem (:func:`parallel_map`).
        PrruError: a trial's simulation failed (its index and seed named).
    """
    ordered = sorted(specs, key=lambda s: s.index)
    if len({s.index for s in ordered}) != len(ordered):
        raise InvalidValueError("specs", "repeated trial indices", "one spec per index")
    src = default_source(source)
    return parallel_map(
        _trial_job,
        [(src, s) for s in ordered],
        backend=backend,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc="trials",
    )


def _trial_job(source: ModelSource, spec: TrialSpec) -> Row:
    try:
        return run_trial(source, spec)
    except PrruError as exc:
        raise PrruError(f"trial {spec.index} (seed {spec.seed}): {exc}") from exc


__all__ = [
    "AXES",
    "BASE_POSES",
    "NOISE_LEVELS",
    "ORIENTATION_PER_POSITION",
    "POSE_COUNTS",
    "REFLECTOR",
    "TEST_POSES",
    "TIMING_COLUMNS",
    "TRIAL_COLUMNS",
    "ModelSource",
    "Row",
    "TrialSpec",
    "default_source",
    "run_trial",
    "run_trials",
    "study_design",
    "trial_seeds",
    "why_not_conventional",
]
