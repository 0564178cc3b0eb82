"""Monte Carlo studies and fleet calibration: independent calibrations on many processes.

A **trial** is one calibration experiment, a pure function of (model source, trial spec), so any
process can run it: a random true robot (the spec's seed: placement errors, device frame, noise),
a noise level, a number of training poses and a measurement kind. :func:`run_trial` simulates it,
calibrates with both models (the CMC :func:`prru_pin.calibration.calibrate`, weighted with the
trial's noise, and the conventional :func:`prru_pin.calibration.calibrate_conventional`, pose data
only) and returns one flat row (:data:`TRIAL_COLUMNS`): the held-out mean / max position error of
the nominal model (in the true device frame), the conventional and the CMC model (each in its own
identified device frame) against the noise-free truth, over ``test_poses`` held-out poses.

A **study** (:func:`study_design`) is the cartesian design of two sweeps, ``trials`` robots each:
accuracy against the noise level (``noise`` rows: position noise per axis, orientation noise
:data:`ORIENTATION_PER_POSITION` times it, at ``poses`` training poses) and accuracy against the
number of training poses (``poses`` rows, at the default noise of 10 um / 20 urad). Robot ``k``
has the same seed at every level (common random numbers: the levels are compared on the same
robots), derived from the study's seed by ``np.random.SeedSequence(seed).spawn``, so adding trials
keeps the earlier ones.

**Backends** (:func:`run_trials`, :func:`calibrate_fleet`, both through :func:`parallel_map`):
``"local"`` runs ``workers`` processes (``concurrent.futures.ProcessPoolExecutor``, spawned, BLAS
limited to one thread each; ``workers=1``: a loop in this process); ``"dask"`` sends the same
function to a Dask cluster (``distributed.Client(scheduler)``, ``client.map`` then
``client.gather``; without a scheduler address a ``LocalCluster`` of ``workers`` processes is
started for the call; reaching a scheduler, TCP connect and Dask handshake together, is bounded
by :data:`CONNECT_SECONDS`). ``distributed`` is optional (``pip install "prru_pin[cluster]"``) and
imported only by the Dask backend; the cluster's workers need prru_pin (the client's version)
but not the URDF file: the model travels as its text (:class:`ModelSource`). Results come back in
the order of the specs (sorted by trial index), whatever finished first. Spawned processes import
the caller's main module: a script that runs with ``workers > 1`` needs the
``if __name__ == "__main__":`` guard (the ``prru-pin`` command has it).

**Agreement across backends.** A trial's numbers depend only on its spec, up to rounding:
:func:`trials_csv` (floats written with ``repr``) has the same columns, rows and texts whichever
backend and worker count ran it, and its floats agree to a relative 1e-9 (``tests/test_studies.py``
compares this process, two local processes and a two-process Dask cluster to that tolerance), not
to the bit: the workers run BLAS on one thread each (the local pool sets
``OMP/OPENBLAS/MKL_NUM_THREADS=1``, Dask's nanny does the same), this process (``workers=1``) on
as many threads as it has, and a threaded BLAS sums in another order; another CPU or library
version changes the last digits too. Compare results across processes with a tolerance. The wall
times of the fits (:data:`TIMING_COLUMNS`) are in the rows :func:`run_trials` returns but
not in ``trials.csv``: they go to the summary (:func:`summarize_study`, ``timing``).

A fit that fails in one trial (a :class:`prru_pin.PrruError`) does not stop the study: its error
columns are NaN, ``converged`` 0 and ``error`` says what happened. A failed simulation does stop
it. Errors cross process boundaries as text (the package's exceptions do not unpickle); the caller
gets a :class:`prru_pin.PrruError` with that text.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import csv
import functools
import io
import math
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any, TypeAlias

import numpy as np

from . import calibration as cal
from .calibration.conventional import build_conventional_model
from .exceptions import InvalidValueError, PrruError
from .io import urdf_string
from .kinematics import sample_workspace
from .loading import load_model_from_string
from .measures import NOISE_ORIENTATION, NOISE_POSITION, Measurements, measurement_kinds
from .model import ClosedLoopModel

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
#: Workspace poses of the predicted accuracy in a fleet report (``calibrate``'s default).
ACCURACY_POSES = 50
#: Bound on reaching a Dask scheduler [s]: the TCP connect, the handshake and the client's
#: registration together; an unreachable address, or one that accepts and never answers as a Dask
#: scheduler (an HTTP server, a silent port), fails this fast.
CONNECT_SECONDS = 3.0
#: :data:`CONNECT_SECONDS` as the messages and the command's help write it.
CONNECT_TIMEOUT = f"{CONNECT_SECONDS:g}s"
#: Backends of :func:`parallel_map`.
BACKENDS = ("local", "dask")
#: The axes of a study.
AXES = ("noise", "poses")
CLUSTER_EXTRA = 'pip install "prru_pin[cluster]"'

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
#: Columns of ``fleet.csv`` (training mean position error [m]).
FLEET_COLUMNS = (
    "robot",
    "file",
    "rows",
    "kind",
    "unknowns",
    "training_mean_position",
    "converged",
    "warnings",
)
#: BLAS / OpenMP thread variables set to 1 for local worker processes (Dask's nanny does the same).
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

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


def _default_source(source: ModelSource | None) -> ModelSource:
    if source is not None:
        return source
    from .loading import load_model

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


# ------------------------------------------------------------------------------------- backends
def _call(function: Callable[..., Any], args: tuple) -> tuple[bool, Any]:
    """``(True, function(*args))``, or ``(False, message)`` for a package error: the package's
    exceptions do not survive pickling, their text does."""
    try:
        return True, function(*args)
    except PrruError as exc:
        return False, " ".join(str(exc).split())


class _NoProgress:
    def update(self, n: int = 1) -> None:
        """Nothing to show."""

    def close(self) -> None:
        """Nothing to close."""


@contextlib.contextmanager
def _progress(enabled: bool, total: int, desc: str) -> Iterator[Any]:
    """A tqdm bar on stderr (the ``[demo]`` extra), or nothing when disabled or not installed;
    closed afterwards."""
    bar: Any = _NoProgress()
    if enabled:
        with contextlib.suppress(ImportError):
            from tqdm import tqdm  # type: ignore[import-untyped]  # the [demo] extra, on demand

            bar = tqdm(total=total, desc=desc, file=sys.stderr, leave=False)
    try:
        yield bar
    finally:
        bar.close()


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    """BLAS limited to one thread in the processes spawned meanwhile (``workers`` processes on
    ``workers`` cores, not ``workers**2`` threads); variables the user set are kept."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARIABLES}
    try:
        for k, v in saved.items():
            if v is None:
                os.environ[k] = "1"
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)


def _ignore_interrupts() -> None:
    """In a local worker: Ctrl-C is the parent's to handle (it cancels the pending calls, waits
    for the running ones and reports one line); the workers print no traceback of their own."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _map_local(function, arguments: Sequence[tuple], workers: int, bar) -> list:
    if workers == 1 or len(arguments) == 1:
        results = []
        for args in arguments:
            results.append(_call(function, args))
            bar.update()
        return results
    context = multiprocessing.get_context("spawn")  # no fork of a threaded process
    pool = concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, len(arguments)),
        mp_context=context,
        initializer=_ignore_interrupts,
    )
    try:
        with _single_threaded_children():
            futures = [pool.submit(_call, function, args) for args in arguments]
        for _ in concurrent.futures.as_completed(futures):
            bar.update()
        return [f.result() for f in futures]
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InvalidValueError(
            "backend", "dask", f"the optional Dask scheduler client installed: {CLUSTER_EXTRA}"
        ) from None
    return distributed


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int = 1) -> Iterator[Any]:
    """A ``distributed.Client`` of a running scheduler, or of a ``LocalCluster`` for the call.

    Args:
        scheduler: the scheduler's address (``tcp://HOST:PORT``); None starts a local cluster of
            ``workers`` processes (one thread each) and closes it afterwards.
        workers: processes of the local cluster.

    Yields:
        The client (closed afterwards).

    Raises:
        InvalidValueError: ``distributed`` is not installed (names :data:`CLUSTER_EXTRA`), the
            address is not one, or no Dask scheduler there connects and answers within
            :data:`CONNECT_SECONDS` (the client is closed then: nothing prints later).
    """
    distributed = _distributed()
    if scheduler is None:
        cluster = distributed.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        with cluster, distributed.Client(cluster, set_as_default=False) as client:
            yield client
        return
    try:
        client = _bounded_client(distributed)(
            scheduler, timeout=CONNECT_SECONDS, set_as_default=False
        )
    except Exception as exc:  # refused, timed out, a bad address, or no Dask scheduler there
        raise InvalidValueError(
            "scheduler",
            scheduler,
            f"the address of a running Dask scheduler (tcp://HOST:PORT) that connects and "
            f"answers within {CONNECT_TIMEOUT} ({_why_not_connected(exc)})",
        ) from None
    with client:
        yield client


def _why_not_connected(exc: Exception) -> str:
    if isinstance(exc, TimeoutError | asyncio.TimeoutError):  # distinct types before 3.11
        return "none answered: the connection was refused, or what listens does not speak Dask"
    return " ".join(f"{type(exc).__name__}: {exc}".split())


@functools.cache
def _bounded_client(distributed) -> type:
    """A ``distributed.Client`` whose start (TCP connect, handshake, registration) ends within
    :data:`CONNECT_SECONDS` and which is closed (its event loop thread stopped) when the start
    fails, so that nothing is left to fail again at interpreter exit.

    The client's own ``timeout`` bounds the TCP connect only: a port that accepts and never
    answers would leave its handshake waiting for ever."""

    class _BoundedClient(distributed.Client):
        def start(self, **kwargs):
            try:
                # start() hands its keywords to distributed.utils.sync, whose callback_timeout
                # bounds the whole start coroutine (cancelled there) and the wait for it here
                super().start(callback_timeout=CONNECT_SECONDS, **kwargs)
            except BaseException:  # Ctrl-C too: no loop thread or half-open client left behind
                with contextlib.suppress(Exception):
                    self.close(timeout=CONNECT_SECONDS)
                raise

    return _BoundedClient


def _map_dask(function, arguments: Sequence[tuple], scheduler, workers: int, new_bar) -> list:
    distributed = _distributed()
    # the bar after the connection: a scheduler that is not reached prints its one line only
    with dask_client(scheduler, workers) as client, new_bar() as bar:
        futures = client.map(_call, [function] * len(arguments), list(arguments), pure=False)
        try:
            for _ in distributed.as_completed(futures, loop=client.loop):
                bar.update()
            return client.gather(futures)
        except ImportError as exc:  # a worker without prru_pin (or without one of its modules)
            raise InvalidValueError(
                "scheduler",
                scheduler or "a local cluster",
                f"a cluster whose workers import prru_pin, the client's version "
                f"({type(exc).__name__}: {exc})",
            ) from None


def parallel_map(
    function: Callable[..., Any],
    arguments: Sequence[tuple],
    *,
    backend: str = "local",
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
    desc: str = "trials",
) -> list:
    """``[function(*args) for args in arguments]`` on a backend, in the order given.

    Args:
        function: a module-level function (workers import it by name).
        arguments: one argument tuple per call (picklable).
        backend: ``"local"`` (processes) or ``"dask"`` (a Dask cluster); see the module doc.
        workers: local processes (1: this process), or the processes of the local Dask cluster
            started when ``scheduler`` is None.
        scheduler: a Dask scheduler's address (``"dask"`` only).
        progress: a progress bar on stderr.
        desc: the bar's label.

    Returns:
        The results, in the order of ``arguments``.

    Raises:
        InvalidValueError: an unknown backend, ``workers`` < 1, a scheduler with the local
            backend, a missing ``distributed`` or an unreachable scheduler.
        PrruError: a call raised a package error (its message; the first in order).
    """
    if backend not in BACKENDS:
        raise InvalidValueError("backend", backend, " or ".join(BACKENDS))
    if int(workers) != workers or workers < 1:
        raise InvalidValueError("workers", workers, "an integer >= 1")
    if scheduler is not None and backend not in BACKENDS[1:]:
        raise InvalidValueError("scheduler", scheduler, "None with the local backend")
    if not arguments:
        return []
    new_bar = functools.partial(_progress, progress, len(arguments), desc)
    if backend in BACKENDS[1:]:
        outcomes = _map_dask(function, arguments, scheduler, int(workers), new_bar)
    else:
        with new_bar() as bar:
            outcomes = _map_local(function, arguments, int(workers), bar)
    for ok, value in outcomes:
        if not ok:
            raise PrruError(value)
    return [value for _, value in outcomes]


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
    src = _default_source(source)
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


# ------------------------------------------------------------------------------------- outputs
def _cell(value: object) -> str:
    return repr(float(value)) if isinstance(value, float) else str(value)


def _csv(rows: Sequence[Mapping[str, object]], columns: Sequence[str]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in columns])
    return buffer.getvalue()


def trials_csv(rows: Sequence[Row]) -> str:
    """``trials.csv``: the :data:`TRIAL_COLUMNS` of each row (floats with ``repr``, no timings).

    Args:
        rows: rows of :func:`run_trial`.

    Returns:
        The CSV text (a header, then one line per row, in the order given).
    """
    return _csv(rows, TRIAL_COLUMNS)


def _spread(values: Sequence[float]) -> dict[str, float] | None:
    """Median and 10 / 90 % percentiles of the finite values (None when there are none)."""
    v = np.array([x for x in values if math.isfinite(x)], dtype=float)
    if v.size == 0:
        return None
    p10, median, p90 = np.percentile(v, [10, 50, 90])
    return {"median": float(median), "p10": float(p10), "p90": float(p90)}


def _better(rows: Sequence[Row]) -> int | None:
    """Trials whose CMC held-out mean error is below the conventional one (None: no
    conventional fits, e.g. point readings)."""
    pairs = [(r["cmc_mean_position"], r["conventional_mean_position"]) for r in rows]
    if not any(math.isfinite(c) for _, c in pairs):
        return None
    return sum(bool(m < c) for m, c in pairs)


def _level(axis: str, row: Row) -> float:
    return float(row["noise_position"]) if axis == AXES[0] else float(row["poses"])


def _axis_summary(axis: str, rows: Sequence[Row]) -> list[dict]:
    """Per level of one sweep: counts and the spread of each model's held-out mean error."""
    mine = [r for r in rows if r["study"] == axis]
    levels = sorted({_level(axis, r) for r in mine})
    out = []
    for level in levels:
        at = [r for r in mine if _level(axis, r) == level]
        first = at[0]
        out.append(
            {
                "noise_position": first["noise_position"],
                "noise_orientation": first["noise_orientation"],
                "poses": first["poses"],
                "trials": len(at),
                "converged": sum(int(r["converged"]) for r in at),
                "failed_fits": sum(bool(r["error"]) for r in at),
                "cmc_better_than_conventional": _better(at),
                "mean_position": {
                    m: _spread([r[f"{m}_mean_position"] for r in at])
                    for m in ("nominal", "conventional", "cmc")
                },
            }
        )
    return out


def summarize_study(rows: Sequence[Row]) -> dict:
    """The study's summary: per sweep and level the spread of the held-out mean position error
    (median, 10 %, 90 % [m]) and counts; the fits' wall times [s] (median, max, total, per
    trial).

    Args:
        rows: rows of :func:`run_trial` (timing columns included).

    Returns:
        Plain data for ``summary.json``: ``trials``, ``noise`` and ``poses`` (one entry per
        level), ``timing``.
    """
    timing: dict[str, object] = {}
    for col in TIMING_COLUMNS:
        v = [float(r[col]) for r in rows if math.isfinite(r[col])]
        timing[col] = {
            "median": float(np.median(v)) if v else None,
            "max": max(v) if v else None,
            "total": float(sum(v)),
        }
    timing["per_trial"] = [{"index": r["index"], **{c: r[c] for c in TIMING_COLUMNS}} for r in rows]
    return {
        "trials": len(rows),
        "converged": sum(int(r["converged"]) for r in rows),
        "failed_fits": sum(bool(r["error"]) for r in rows),
        **{axis: _axis_summary(axis, rows) for axis in AXES},
        "timing": timing,
    }


def check_plotting() -> None:
    """Raise now when the plots cannot be drawn (matplotlib, the ``[demo]`` extra, missing).

    Raises:
        InvalidValueError: matplotlib is not installed.
    """
    _pyplot()


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise InvalidValueError(
            "plots", "matplotlib", 'matplotlib installed: pip install "prru_pin[demo]"'
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _log_axes(ax, x: np.ndarray) -> None:
    """Log scales, the levels as x ticks, y ticks at 1, 2, 5 per decade, plain numbers."""
    from matplotlib import ticker

    plain = ticker.FuncFormatter(lambda v, _: f"{v:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.xaxis.set_major_formatter(plain)
    ax.xaxis.set_minor_formatter(ticker.NullFormatter())
    ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(plain)
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())


def plot_study(summary: Mapping[str, Any], axis: str) -> bytes:
    """PNG of one sweep: median and 10-90 % band of the CMC and conventional held-out mean
    position error [um] against the noise level [um] or the training poses, log scales.

    Args:
        summary: the output of :func:`summarize_study`.
        axis: ``"noise"`` or ``"poses"``.

    Returns:
        The PNG bytes.

    Raises:
        InvalidValueError: an unknown axis, or matplotlib missing (the ``[demo]`` extra).
    """
    if axis not in AXES:
        raise InvalidValueError("axis", axis, " or ".join(AXES))
    plt = _pyplot()
    levels = summary[axis]
    noise_axis = axis == AXES[0]
    x = np.array([e["noise_position"] * 1e6 if noise_axis else e["poses"] for e in levels])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for model, label, color in (("conventional", "conventional", "C1"), ("cmc", "CMC", "C0")):
        spreads = [e["mean_position"][model] for e in levels]
        keep = [k for k, s in enumerate(spreads) if s is not None]
        if not keep:
            continue
        med, lo, hi = (
            np.array([spreads[k][q] * 1e6 for k in keep]) for q in ("median", "p10", "p90")
        )
        ax.plot(x[keep], med, "o-", color=color, label=f"{label} (median)")
        ax.fill_between(x[keep], lo, hi, color=color, alpha=0.25, label=f"{label} (10-90 %)")
    _log_axes(ax, x)
    ax.set_xlabel("position noise std per axis [um]" if noise_axis else "training poses")
    ax.set_ylabel("held-out mean position error [um]")
    trials = max((e["trials"] for e in levels), default=0)
    what = "noise level" if noise_axis else "number of training poses"
    ax.set_title(f"Accuracy against the {what} ({trials} robots per level)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    return buffer.getvalue()


# ------------------------------------------------------------------------------------- fleet
def calibrate_robot(source: ModelSource, name: str, meas: Measurements) -> dict[str, Any]:
    """CMC calibration of one robot with the default options (as ``prru-pin calibrate``).

    Args:
        source: the nominal model.
        name: the robot's name (its file's stem).
        meas: its measurements.

    Returns:
        ``report`` (the ``calibrate --report`` schema, predicted accuracy over
        :data:`ACCURACY_POSES` poses, without ``urdf_out``, ``robot_load`` and
        ``provenance``, which the caller knows), ``urdf`` (the calibrated URDF
        text), ``warnings`` (lines) and ``row`` (:data:`FLEET_COLUMNS`, error in m).

    Raises:
        PrruError: the calibration failed (the robot named).
    """
    clm = source.load()
    try:
        result = cal.calibrate(clm, meas)
        accuracy = cal.predict_accuracy(
            result, sample_workspace(clm, ACCURACY_POSES, seed=0).actuators
        )
    except PrruError as exc:
        raise PrruError(f"{name} ({meas.source}): {exc}") from exc
    report = cal.cmc_report(result, meas, accuracy)
    warnings = [str(w) for w in report.details.get("warnings", [])]  # type: ignore[attr-defined]
    row = {
        "robot": name,
        "file": meas.source,
        "rows": meas.n,
        "kind": meas.kind.name,
        "unknowns": len(report.parameters),
        "training_mean_position": float(report.training_errors.mean_position),
        "converged": int(report.fit.converged),
        "warnings": len(warnings),
    }
    from .export import model_record  # the report's calibrated model, as calibrate writes it

    report_dict = {
        **report.to_dict(),
        **cal.run_record(clm, result, meas, accuracy=accuracy),
        "calibrated_model": model_record(result.model),
    }
    return {
        "report": report_dict,
        "urdf": urdf_string(result.model),
        "warnings": warnings,
        "row": row,
    }


def calibrate_fleet(
    robots: Sequence[tuple[str, Measurements]],
    *,
    source: ModelSource | None = None,
    backend: str = "local",
    workers: int = 1,
    scheduler: str | None = None,
    progress: bool = False,
) -> list[dict[str, Any]]:
    """Calibrate many robots (:func:`calibrate_robot`) on a backend (:func:`parallel_map`).

    Args:
        robots: (name, measurements) per robot.
        source: the nominal model (None: the shipped 3-PRRU).
        backend, workers, scheduler, progress: see :func:`parallel_map`.

    Returns:
        One :func:`calibrate_robot` result per robot, in the order given.

    Raises:
        InvalidValueError: repeated names, or a backend problem.
        PrruError: a calibration failed (the first robot in order that failed).
    """
    names = [n for n, _ in robots]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError("robot names", twice, "one file per robot name (file stem)")
    src = _default_source(source)
    return parallel_map(
        calibrate_robot,
        [(src, n, m) for n, m in robots],
        backend=backend,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        desc="robots",
    )


def fleet_csv(rows: Sequence[Row]) -> str:
    """``fleet.csv``: the :data:`FLEET_COLUMNS` of each robot (floats with ``repr``)."""
    return _csv(rows, FLEET_COLUMNS)


__all__ = [
    "ACCURACY_POSES",
    "AXES",
    "BACKENDS",
    "BASE_POSES",
    "CLUSTER_EXTRA",
    "CONNECT_SECONDS",
    "CONNECT_TIMEOUT",
    "FLEET_COLUMNS",
    "NOISE_LEVELS",
    "ORIENTATION_PER_POSITION",
    "POSE_COUNTS",
    "REFLECTOR",
    "TEST_POSES",
    "TIMING_COLUMNS",
    "TRIAL_COLUMNS",
    "ModelSource",
    "TrialSpec",
    "calibrate_fleet",
    "calibrate_robot",
    "check_plotting",
    "dask_client",
    "fleet_csv",
    "parallel_map",
    "plot_study",
    "run_trial",
    "run_trials",
    "study_design",
    "summarize_study",
    "trial_seeds",
    "trials_csv",
]
