"""Monte Carlo studies and fleet calibration: independent calibrations on many processes.

The tier's parts, behind this module: trials and the study design (``_trials``), the backends
(``_backends``), the outputs (``_summaries``), fleet calibration (``_fleet``).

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

**Backends** (:func:`run_trials`, :func:`calibrate_fleet`, both through :func:`parallel_map`)
are a registry (:func:`register_backend`, :func:`backends`): ``"local"`` runs ``workers``
processes (spawned, BLAS limited to one thread each; ``workers=1``: a loop in this process),
``"inprocess"`` a loop in this process, ``"dask"`` a Dask cluster
(``distributed.Client(scheduler)``; without a scheduler address a ``LocalCluster`` of ``workers``
processes for the call; reaching a scheduler is bounded by :data:`CONNECT_SECONDS`).
``distributed`` is optional (``pip install "prru_pin[cluster]"``); the cluster's workers need
prru_pin (the client's version) but not the URDF file: the model travels as its text
(:class:`ModelSource`). Results come back in the order of the specs (sorted by trial index),
whatever finished first. Spawned processes import the caller's main module: a script that runs
with ``workers > 1`` needs the ``if __name__ == "__main__":`` guard (the ``prru-pin`` command
has it).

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

from ._backends import (
    BACKENDS,
    CLUSTER_EXTRA,
    CONNECT_SECONDS,
    CONNECT_TIMEOUT,
    Backend,
    DaskBackend,
    InProcessBackend,
    LocalBackend,
    backends,
    dask_client,
    outcome,
    parallel_map,
    register_backend,
)
from ._fleet import ACCURACY_POSES, FLEET_COLUMNS, calibrate_fleet, calibrate_robot, fleet_csv
from ._summaries import check_plotting, plot_study, summarize_study, trials_csv
from ._trials import (
    AXES,
    BASE_POSES,
    NOISE_LEVELS,
    ORIENTATION_PER_POSITION,
    POSE_COUNTS,
    REFLECTOR,
    TEST_POSES,
    TIMING_COLUMNS,
    TRIAL_COLUMNS,
    ModelSource,
    TrialSpec,
    run_trial,
    run_trials,
    study_design,
    trial_seeds,
    why_not_conventional,
)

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
    "Backend",
    "DaskBackend",
    "InProcessBackend",
    "LocalBackend",
    "ModelSource",
    "TrialSpec",
    "backends",
    "calibrate_fleet",
    "calibrate_robot",
    "check_plotting",
    "dask_client",
    "fleet_csv",
    "outcome",
    "parallel_map",
    "plot_study",
    "register_backend",
    "run_trial",
    "run_trials",
    "study_design",
    "summarize_study",
    "trial_seeds",
    "trials_csv",
    "why_not_conventional",
]
