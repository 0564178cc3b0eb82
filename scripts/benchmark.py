"""Timing figures of prru_pin on the shipped 3-PRRU, and of its peers measured in the same run.

Run from the repository root (one BLAS thread, so timings do not depend on the machine's load):

    make benchmark          # OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/benchmark.py
    make bench-peers        # create the peers' environments when missing, then their rows
    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/benchmark.py --repeat 5 --json

Every figure is a set of wall-time samples (``time.perf_counter``) taken after warm-up calls; the
tables give the number of samples, the median, the 10th and 90th percentiles and the ratio of the
median to the median of raw forward kinematics measured in the same run and the same environment
(the reference unit: ratios travel between machines better than seconds). All randomness is
seeded. ``--repeat N`` (default 3) scales every sample count: 100 N walk steps, 10 N cold targets,
N calibration seeds, N + 2 UR10 trials, 50 N batches of 1000 raw FK calls.

Our figures (prru_pin, this environment):

1. ``raw_fk``: ``pin.forwardKinematics(model, data, q)`` on the 3-PRRU (timed in batches of calls).
2. ``fk_warm``: ``solve_forward_kinematics(clm, a_next, q_prev)`` along a random walk of 1 mm
   actuator steps (closure to 1e-12); mean Newton iterations in the notes.
3. ``fk_home``: forward kinematics from home by default (no ``q_guess``), random workspace
   actuators. ``fk_batch``: ``solve_forward_kinematics_batch`` of the first 300 targets of the walk
   in one call (the calibration's hot path), per pose; ``dls_warm`` / ``dls_home``: a
   plain-Pinocchio baseline on the targets of ``fk_warm`` / ``fk_home`` (see :func:`make_dls_fk`),
   warm-started along the walk and direct Newton from home; the largest |q - prru_pin's q| in the
   notes (checked < 1e-9); ``fk_warm_python`` / ``fk_home_python``: the same targets and starts
   with the compiled solver switched off (``PRRU_PIN_COMPILED=0``: the Python solver).
4. ``ik_warm`` / ``ik_home``: ``solve_inverse_kinematics`` of the default task (z, rx, ry) with
   ``q_guess`` = the previous configuration of the walk, and from home for workspace targets.
5. ``platform_jacobian``.
6. ``id_jacobian``: ``identification_jacobian(em, clm, q)``, all 108 parameters, per pose;
   ``id_jacobian_fd``: the naive central finite difference of the same (2 x 108 ``em.apply`` +
   warm FK per pose); its max deviation from the analytic one in the notes.
7. ``calibrate_pose``: ``calibrate`` of the minimal unknowns from 100 simulated pose measurements
   at the simulation's noise (given), one sample per seed; ``calibrate_position``: position-only
   data (reflector [0.12, 0.05, 0.03] m), for information; ``calibrate_pose_noise_estimated``:
   the default, the noise estimated from the residuals (a few fits), for information.
8. ``calibrate_conventional``: the conventional (IK-based) calibration on the same pose data.

Peers, on the same targets (the target file, ``bench_out/targets.json``, written in this run: the
URDF, home, the walk's and the cold targets and prru_pin's solutions; see
``scripts/peers/shared.py``), each in its own environment with its own raw-FK unit, checked against
prru_pin's solutions (max platform-position and configuration differences in the notes):

- PlaCo (``.venv-placo``, ``scripts/peers/placo_fk.py``) and MuJoCo (``.venv-mujoco``,
  ``scripts/peers/mujoco_fk.py``): ``raw_fk``, ``fk_warm``, ``fk_home``. A peer whose environment is
  missing says so in its row (``make bench-peers`` creates it).
- toolbox-parallel-robots is not run (it needs ``pin<4`` and a ``pinocchio.casadi`` that no PyPI
  wheel ships); its row says so.
- FIGAROH (``[bench]`` extra, this environment, ``scripts/peers/figaroh_ur10.py``): serial
  calibration of a UR10 on the same data as ``prru_pin.calibrate``: identified parameters,
  held-out error, time, agreement of the two calibrated models.

Then the targets of issue 8 with PASS/FAIL: warm FK <= 40x raw FK, cold FK from home <= 100x,
100-pose calibration <= 100 ms, UR10 identification >= 20x faster than FIGAROH (and the
identification Jacobian's earlier <= 100 us).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import scipy

import prru_pin as pp
from prru_pin.calibration import calibrate, calibrate_conventional, simulate
from prru_pin.conventions import POSE_COMPONENTS
from prru_pin.kinematics import CLOSURE_TOL, COMPILED_ENV, DEFAULT_TASK, workspace
from prru_pin.measures import NOISE_ORIENTATION, NOISE_POSITION

# the peers' modules import one another by their bare names (their environments have no package)
sys.path.insert(0, str(Path(__file__).resolve().parent / "peers"))
import envs
import figaroh_ur10
from shared import read_result as read_peer_result
from shared import time_batches, time_calls, time_walk, write_targets

SEED = 20240611
#: Actuator step of the warm-start trajectory [m] and the box it stays in (limits are +-0.1 m).
STEP = 1e-3
WALK_BOX = 0.09
REFLECTOR = np.array([0.12, 0.05, 0.03])
FD_STEP = 1e-6
#: Targets of one ``solve_forward_kinematics_batch`` call (``fk_batch``).
BATCH = 300
#: Damping of the plain-Pinocchio least-squares Newton baseline, and the largest |q| difference
#: from prru_pin's solutions that it may show.
DLS_DAMPING = 1e-12
DLS_AGREEMENT = 1e-9
#: Where the target file, the peers' results and the UR10 data go (git-ignored by its .gitignore).
OUT = envs.OUT
#: Seconds a peer script may run.
PEER_TIMEOUT = 600
#: toolbox-parallel-robots: why it is not run here.
TOOLBOX_WHY = (
    "needs pin<4 and pinocchio.casadi, which no PyPI wheel ships; docs/benchmarks.md quotes "
    "issue 8's figures (not rerun here)"
)


# ------------------------------------------------------------------------------------------
# Timing helpers (time_calls, time_batches: scripts/peers/shared.py, the peers time the same way)
# ------------------------------------------------------------------------------------------
def walk(clm: pp.ClosedLoopModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n + 1, n_act) random walk from home: steps of norm STEP, random directions, reflected
    into the box +-WALK_BOX around home."""
    a = [clm.q_home[clm.actuated_idx].copy()]
    lo, hi = a[0] - WALK_BOX, a[0] + WALK_BOX
    for _ in range(n):
        d = rng.normal(size=a[0].size)
        nxt = a[-1] + STEP * d / np.linalg.norm(d)
        nxt = np.where(nxt > hi, 2 * hi - nxt, nxt)
        nxt = np.where(nxt < lo, 2 * lo - nxt, nxt)
        a.append(nxt)
    return np.array(a)


def fd_identification_jacobian(em, a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Naive central difference of the local twist of the measured frame: 2 n perturbed models
    (``em.apply``), each solved by warm-started FK from ``q``."""
    M0 = pp.solve_forward_kinematics(em.clm, a, q).oMplatform
    J = np.empty((6, em.n))
    for i in range(em.n):
        tw = []
        for h in (FD_STEP, -FD_STEP):
            p = np.zeros(em.n)
            p[i] = h
            M = pp.solve_forward_kinematics(em.apply(p), a, q).oMplatform
            tw.append(pin.log6(M0.actInv(M)).vector)
        J[:, i] = (tw[0] - tw[1]) / (2 * FD_STEP)
    return J


def make_dls_fk(clm: pp.ClosedLoopModel, tol: float = CLOSURE_TOL, max_iter: int = 50):
    """Closed-loop FK as a plain Pinocchio user writes it: the baseline of ``dls_*``.

    One ``pin.RigidConstraintModel`` (CONTACT_6D, LOCAL) per 6-D loop closure, on the parent
    joints and placements of its two frames; the error is ``log6(c1Mc2)`` (``calc``), its
    Jacobian ``-Jlog6(c1Mc2) Ad(c2Mc1) J`` with ``J`` from ``pin.getConstraintsJacobian`` (the
    velocity of c1 minus that of c2, in c1; Pinocchio 4 has no ``computeConstraintJacobian``);
    damped least-squares Newton on the passive joints, full steps, ``pin.integrate``. Nothing of
    prru_pin's solvers is used. Returns ``solve(actuators, q_start) -> (q, residual, iterations)``
    (iterations: Jacobian evaluations, i.e. Newton steps).
    """
    model, data = clm.model, clm.model.createData()
    cms, cds = pin.StdVec_RigidConstraintModel(), pin.StdVec_RigidConstraintData()
    for c in clm.closures:
        fa, fb = model.frames[c.frame_a_id], model.frames[c.frame_b_id]
        cm = pin.RigidConstraintModel(
            pin.ContactType.CONTACT_6D,
            model,
            fa.parentJoint,
            fa.placement,
            fb.parentJoint,
            fb.placement,
            pin.ReferenceFrame.LOCAL,
        )
        cms.append(cm)
        cds.append(cm.createData())
    act, pas = list(clm.actuated_idx), list(clm.passive_idx)
    damping = DLS_DAMPING * np.eye(6 * len(cms))

    def solve(actuators, q_start):
        q, v = q_start.copy(), np.zeros(model.nv)
        q[act] = actuators
        for it in range(max_iter + 1):
            pin.computeJointJacobians(model, data, q)  # forward kinematics and joint Jacobians
            for cm, cd in zip(cms, cds, strict=True):
                cm.calc(model, data, cd)
            err_vec = np.concatenate([pin.log6(cd.c1Mc2).vector for cd in cds])
            err = np.abs(err_vec).max()
            if err <= tol or it == max_iter:
                break
            J = pin.getConstraintsJacobian(model, data, cms, cds)
            for k, cd in enumerate(cds):
                rows = slice(6 * k, 6 * k + 6)
                J[rows] = -pin.Jlog6(cd.c1Mc2) @ cd.c1Mc2.inverse().action @ J[rows]
            Jp = J[:, pas]
            v[pas] = -Jp.T @ np.linalg.solve(Jp @ Jp.T + damping, err_vec)
            q = pin.integrate(model, q, v)
        if err > tol:
            raise RuntimeError(f"DLS baseline: closure residual {err:.1e} after {it} iterations")
        return q, err, it

    return solve


# ------------------------------------------------------------------------------------------
# Figures
# ------------------------------------------------------------------------------------------
class Figures:
    """The figures of one run, in table order; ``add`` reports each one to ``progress``."""

    def __init__(self, progress):
        self.rows: list[dict] = []
        self.progress = progress

    def add(self, name, times, notes="", **extra):
        t = np.asarray(times, dtype=float)
        self.rows.append(
            {
                "name": name,
                "samples": int(t.size),
                "median": float(np.median(t)),
                "p10": float(np.percentile(t, 10)),
                "p90": float(np.percentile(t, 90)),
                "notes": notes,
                **extra,
            }
        )
        self.progress(name)


def forward_figures(
    figs: Figures, clm: pp.ClosedLoopModel, rng: np.random.Generator, repeat: int
) -> tuple[np.ndarray, pp.WorkspaceSamples, dict]:
    """Figures 1-3 (raw FK, warm FK, FK from home); returns the walk's configurations, the
    workspace samples that the later figures reuse, and the targets and solutions of the warm and
    home figures (for the baselines)."""
    # 1. raw Pinocchio forward kinematics (reference unit), on its own Pinocchio data
    q = clm.q_home.copy()
    data = clm.model.createData()
    figs.add(
        "raw_fk",
        time_batches(lambda: pin.forwardKinematics(clm.model, data, q), 50 * repeat, 1000),
        f"pin {pin.__version__} forwardKinematics",
    )

    # 2. warm-started FK along a 1 mm random walk
    n_walk = 100 * repeat
    # the first 10 steps are the warm-up; a longer walk (for fk_batch) starts the same way
    acts = walk(clm, max(n_walk, BATCH) + 10, rng)
    times, walk_fks = time_walk(
        lambda a, q: pp.solve_forward_kinematics(clm, a, q, tol=CLOSURE_TOL),
        clm.q_home,
        acts[1:11],
        acts[11 : 11 + n_walk],
        q_of=lambda fk: fk.q,
    )
    iters = np.array([fk.iterations for fk in walk_fks])
    worst = max(fk.closure_residual for fk in walk_fks)
    walk_q = np.array([fk.q for fk in walk_fks])
    figs.add(
        "fk_warm",
        times,
        f"{iters.mean():.2f} Newton it/solve, closure <= {worst:.0e}",
        mean_iterations=float(iters.mean()),
        mean=float(times.mean()),
    )

    # 3. FK from home (the default start: no q_guess)
    n_ws = 10 * repeat
    samples = pp.sample_workspace(clm, n_ws + 2, seed=SEED + 1)
    times, fks = time_calls(
        lambda a: pp.solve_forward_kinematics(clm, a), list(samples.actuators), warmup=2
    )
    iters = np.array([fk.iterations for fk in fks])
    figs.add(
        "fk_home",
        times[2:],
        f"{iters[2:].mean():.1f} Newton it/solve",
        mean_iterations=float(iters[2:].mean()),
    )
    ref = {
        "walk": acts,
        "walk_q": walk_q,
        "walk_platform": np.array([fk.oMplatform.translation for fk in walk_fks]),
        "home_targets": samples.actuators[2:],
        "home_q": np.array([fk.q for fk in fks[2:]]),
        "home_platform": np.array([fk.oMplatform.translation for fk in fks[2:]]),
    }
    return walk_q, samples, ref


def python_solver_figures(figs: Figures, clm: pp.ClosedLoopModel, ref: dict) -> None:
    """Figures 3c: ``fk_warm_python`` / ``fk_home_python``: the targets and starts of ``fk_warm``
    / ``fk_home`` with the compiled solver switched off (a copy of the model whose workspace is
    made with PRRU_PIN_COMPILED=0: the Python solver, the reference and fallback), checked
    against the compiled solutions."""
    saved = os.environ.get(COMPILED_ENV)
    os.environ[COMPILED_ENV] = "0"
    try:
        twin = dataclasses.replace(clm)
        if workspace(twin).kernel is not None:
            raise RuntimeError(f"{COMPILED_ENV}=0 did not switch the compiled solver off")
    finally:
        if saved is None:
            del os.environ[COMPILED_ENV]
        else:
            os.environ[COMPILED_ENV] = saved
    acts, walk_q = ref["walk"], ref["walk_q"]
    # the warm-up steps of fk_warm, then its walk; from home after one untimed solve
    walk_timed = time_walk(
        lambda a, q: pp.solve_forward_kinematics(twin, a, q),
        clm.q_home,
        acts[1:11],
        acts[11 : 11 + len(walk_q)],
        q_of=lambda fk: fk.q,
    )
    home_timed = time_calls(
        lambda a: pp.solve_forward_kinematics(twin, a), list(ref["home_targets"]), warmup=1
    )
    cases = (
        ("fk_warm_python", "fk_warm", walk_timed, walk_q),
        ("fk_home_python", "fk_home", home_timed, ref["home_q"]),
    )
    medians = {f["name"]: f["median"] for f in figs.rows}
    for name, ours, (times, fks), q_ours in cases:
        dev = float(np.abs(np.array([fk.q for fk in fks]) - q_ours).max())
        iters = np.mean([fk.iterations for fk in fks])
        figs.add(
            name,
            times,
            f"PRRU_PIN_COMPILED=0; {iters:.2f} Newton it/solve, max |q - {ours}'s q| {dev:.1e}, "
            f"{np.median(times) / medians[ours]:.2f}x {ours}",
            max_q_difference=dev,
        )


def baseline_figures(figs: Figures, clm: pp.ClosedLoopModel, ref: dict, repeat: int) -> None:
    """Figures 3b: ``fk_batch`` and the plain-Pinocchio baseline ``dls_warm`` / ``dls_home`` on the
    targets of ``fk_warm`` / ``fk_home``, checked against prru_pin's solutions."""
    acts, walk_q = ref["walk"], ref["walk_q"]
    medians = {f["name"]: f["median"] for f in figs.rows}
    warm_mean = next(f["mean"] for f in figs.rows if f["name"] == "fk_warm")
    batch = acts[11 : 11 + BATCH]
    per_pose, fks = time_calls(
        lambda _: pp.solve_forward_kinematics_batch(clm, batch), [None] * (5 * repeat), warmup=1
    )
    n = min(len(walk_q), BATCH)
    dev = np.abs(np.array([fk.q for fk in fks[0][:n]]) - walk_q[:n]).max()
    figs.add(
        "fk_batch",
        per_pose / BATCH,
        f"{BATCH} walk targets per call, per pose (fk_warm's mean: {fmt_time(warm_mean)}); "
        f"max |q - fk_warm's q| {dev:.1e}",
        max_q_difference=float(dev),
    )

    dls = make_dls_fk(clm)
    # the same warm-up steps as fk_warm, on the baseline's own solutions
    walk_timed = time_walk(dls, clm.q_home, acts[1:11], acts[11 : 11 + len(walk_q)])
    home_timed = time_calls(lambda a: dls(a, clm.q_home), list(ref["home_targets"]), warmup=2)
    cases = (
        ("dls_warm", "fk_warm", walk_timed, walk_q),
        ("dls_home", "fk_home", home_timed, ref["home_q"]),
    )
    for name, ours, (times, outs), q_ours in cases:
        iters = np.array([o[2] for o in outs])
        dev = np.abs(np.array([o[0] for o in outs]) - q_ours).max()
        if not dev < DLS_AGREEMENT:
            raise AssertionError(f"{name}: max |q - prru_pin's q| = {dev:.1e} >= {DLS_AGREEMENT}")
        figs.add(
            name,
            times,
            f"{iters.mean():.2f} DLS it/solve, max |q - {ours}'s q| {dev:.1e}, "
            f"{np.median(times) / medians[ours]:.2f}x {ours}",
            mean_iterations=float(iters.mean()),
            max_q_difference=float(dev),
        )


def inverse_figures(
    figs: Figures, clm: pp.ClosedLoopModel, walk_q: np.ndarray, samples: pp.WorkspaceSamples
) -> None:
    """Figure 4: inverse kinematics, warm (walk targets, guess = previous q) and from home."""
    idx = [POSE_COMPONENTS.index(c) for c in DEFAULT_TASK]
    data = workspace(clm).data  # the Pinocchio data the kinematics writes into

    def task_of(qk):
        pin.framesForwardKinematics(clm.model, data, qk)
        return pp.pose_components(data.oMf[clm.measured_frame_id])[idx]

    tasks = [task_of(qk) for qk in walk_q]
    pairs = list(zip(tasks[1:], walk_q[:-1], strict=True))
    times, iks = time_calls(lambda p: pp.solve_inverse_kinematics(clm, p[0], q_guess=p[1]), pairs)
    iters = np.array([ik.iterations for ik in iks])
    figs.add(
        "ik_warm", times, f"{iters.mean():.2f} Newton it/solve", mean_iterations=float(iters.mean())
    )
    home_tasks = [task_of(qk) for qk in samples.q]
    times, iks = time_calls(lambda t: pp.solve_inverse_kinematics(clm, t), home_tasks, warmup=2)
    iters = np.array([ik.iterations for ik in iks[2:]])
    figs.add(
        "ik_home",
        times[2:],
        f"{iters.mean():.1f} Newton it/solve",
        mean_iterations=float(iters.mean()),
    )


def jacobian_figures(
    figs: Figures,
    clm: pp.ClosedLoopModel,
    em: pp.ErrorModel,
    walk_q: np.ndarray,
    samples: pp.WorkspaceSamples,
    repeat: int,
) -> None:
    """Figures 5-6: platform Jacobian, identification Jacobian and its finite difference."""
    # 5. platform Jacobian
    times, _ = time_calls(lambda qk: pp.platform_jacobian(clm, qk), list(walk_q))
    figs.add("platform_jacobian", times)

    # 6. identification Jacobian (analytic, 108 parameters) and its naive finite difference
    times, jacs = time_calls(lambda qk: pp.identification_jacobian(em, clm, qk), list(samples.q))
    figs.add("id_jacobian", times, f"{em.n} parameters, per pose")
    analytic_median = float(np.median(times))
    n_fd = max(2, repeat)
    fd_in = list(zip(samples.actuators[: n_fd + 1], samples.q[: n_fd + 1], strict=True))
    times, fds = time_calls(lambda p: fd_identification_jacobian(em, p[0], p[1]), fd_in, warmup=1)
    dev = max(np.abs(fd - j).max() for fd, j in zip(fds, jacs, strict=False))
    figs.add(
        "id_jacobian_fd",
        times[1:],
        f"central FD, 2x{em.n} apply+FK: {np.median(times[1:]) / analytic_median:.0f}x the "
        f"analytic one; max |FD-analytic| {dev:.1e}",
        max_deviation=float(dev),
    )


def calibration_figures(figs: Figures, clm: pp.ClosedLoopModel, repeat: int) -> None:
    """Figures 7-8: calibrations, one sample per seed (data simulated outside the timing)."""
    seeds = [SEED + 10 + k for k in range(repeat)]
    sims = [simulate(clm, 100, seed=s) for s in seeds]
    sims_pos = [simulate(clm, 100, seed=s, measure="position", reflector=REFLECTOR) for s in seeds]
    # the fit at the simulation's (a tracker's stated) noise, as timed since issue 8; the default
    # estimates the noise from the residuals, a few more fits (calibrate_pose_noise_estimated)
    given = {"noise_position": NOISE_POSITION, "noise_orientation": NOISE_ORIENTATION}
    calibrate(clm, sims[0].measurements, **given)  # warm-up
    for name, data, reflector, what, noise in (
        ("calibrate_pose", sims, None, "poses", given),
        ("calibrate_position", sims_pos, REFLECTOR, "points", given),
        ("calibrate_pose_noise_estimated", sims, None, "poses, noise estimated", {}),
    ):
        times, res = time_calls(
            lambda s, r=reflector, n=noise: calibrate(clm, s.measurements, reflector=r, **n),
            data,
            warmup=0,
        )
        it = [r.fit.iterations for r in res]
        nfev = [r.fit.nfev for r in res]
        figs.add(
            name,
            times,
            f"{res[0].unknowns.n} unknowns, 100 {what}; LM jac evals {min(it)}-{max(it)}, "
            f"nfev {min(nfev)}-{max(nfev)}",
            iterations=it,
            nfev=nfev,
            n_unknowns=res[0].unknowns.n,
        )
    try:
        calibrate_conventional(clm, sims[0].measurements, max_nfev=3)  # warm-up (imports, caches)
        times, res = time_calls(
            lambda s: calibrate_conventional(clm, s.measurements), sims, warmup=0
        )
        it = [r.fit.iterations for r in res]
        converged = [bool(r.fit.converged) for r in res]
        figs.add(
            "calibrate_conventional",
            times,
            f"{len(res[0].unknown_names)} unknowns; solver it {min(it)}-{max(it)}, "
            f"success {sum(converged)}/{len(res)}",
            iterations=it,
            success=converged,
        )
    except Exception as exc:  # being finished elsewhere: report, do not fail the benchmark
        msg = f"calibrate_conventional skipped: {type(exc).__name__}: {exc}"
        print(msg, file=sys.stderr)
        figs.rows.append({"name": "calibrate_conventional", "skipped": msg})


def target_file(clm: pp.ClosedLoopModel, ref: dict, repeat: int, path: Path) -> Path:
    """Write the target file of this run (format: ``scripts/peers/shared.py``): the URDF, home,
    the warm walk (its 10 warm-up steps, then the timed targets) and the cold targets with
    prru_pin's solutions of them."""
    model = clm.model
    n = len(ref["walk_q"])
    return write_targets(
        path,
        urdf=pp.locate_urdf().read_text(),  # what pp.load_model() read: the shipped prru.urdf
        joint_names=[model.names[j] for j in range(1, model.njoints)],
        actuated=list(clm.actuated_joints),
        closures=[
            [model.frames[c.frame_a_id].name, model.frames[c.frame_b_id].name] for c in clm.closures
        ],
        measured_frame=model.frames[clm.measured_frame_id].name,
        q_home=clm.q_home,
        tol=CLOSURE_TOL,
        repeat=repeat,
        warm={
            "warmup": ref["walk"][1:11],
            "targets": ref["walk"][11 : 11 + n],
            "q": ref["walk_q"],
            "platform": ref["walk_platform"],
        },
        cold={"targets": ref["home_targets"], "q": ref["home_q"], "platform": ref["home_platform"]},
    )


def peer_figures(targets: Path, progress) -> list[dict]:
    """Run every peer whose environment exists on the target file; one entry per peer: its
    status, environment and rows (names prefixed with the peer's), or why there are none."""
    out = []
    for name, (_, script, why) in envs.PEERS.items():
        state, detail = envs.status(name)
        entry = {"peer": name, "status": state, "detail": detail, "own_env_because": why}
        if state == "installed":
            result = OUT / f"peer_{name}.json"
            result.unlink(missing_ok=True)
            cmd = [str(envs.python_of(name)), str(envs.PEERS_DIR / script), str(targets)]
            try:
                p = subprocess.run(
                    [*cmd, str(result)], capture_output=True, text=True, timeout=PEER_TIMEOUT
                )
                if p.returncode != 0:
                    tail = [ln for ln in p.stderr.splitlines() if ln.strip()][-1:]
                    raise RuntimeError(f"exit {p.returncode}: {' '.join(tail)}")
                r = read_peer_result(result)
            except (RuntimeError, OSError, ValueError, subprocess.TimeoutExpired) as exc:
                entry.update(status="failed", detail=f"{script} failed: {exc}")
            else:
                entry["environment"] = r["environment"]
                entry["rows"] = [dict(f, name=f"{name} {f['name']}") for f in r["rows"]]
        out.append(entry)
        progress(f"peer {name}")
    out.append({"peer": "toolbox-parallel-robots", "status": "not run", "detail": TOOLBOX_WHY})
    return out


def ur10_figures(repeat: int, progress) -> dict:
    """The UR10 comparison with FIGAROH (scripts/peers/figaroh_ur10.py), or why it did not run."""
    why = figaroh_ur10.unavailable()
    if why is not None:
        return {"status": "not installed", "detail": why, "rows": []}
    with tempfile.TemporaryDirectory(prefix="ur10_", dir=OUT) as tmp:
        rows = figaroh_ur10.compare(repeat, Path(tmp))
    progress("ur10")
    return {"status": "ran", "detail": "", "rows": rows}


def _by_name(rows: list[dict], name: str) -> dict | None:
    return next((f for f in rows if f["name"] == name and "median" in f), None)


def evaluate_targets(figs: list[dict], ur10: dict | None) -> list[dict]:
    """Issue 8's targets (and the identification Jacobian's earlier one) against this run."""
    out = []
    for key, what, limit, unit in (
        ("fk_warm", "warm FK <= 40x raw FK", 40.0, "x"),
        ("fk_home", "cold FK from home (default) <= 100x raw FK", 100.0, "x"),
        ("calibrate_pose", "100-pose calibration <= 100 ms", 0.1, "s"),
        ("id_jacobian", "identification Jacobian <= 100 us (earlier target)", 100e-6, "s"),
    ):
        f = _by_name(figs, key)
        value = None if f is None else (f["ratio_to_raw_fk"] if unit == "x" else f["median"])
        out.append(
            {
                "target": key,
                "what": what,
                "limit": limit,
                "unit": unit,
                "value": value,
                "why": "not measured in this run (--only-peers)",
            }
        )
    speedup = None
    why = "not measured in this run (--only-peers)" if ur10 is None else ur10["detail"]
    if ur10 is not None and ur10["rows"]:
        speedup = (
            _by_name(ur10["rows"], "ur10 FIGAROH")["median"]
            / _by_name(ur10["rows"], "ur10 prru_pin")["median"]
        )
    out.append(
        {
            "target": "ur10_vs_figaroh",
            "what": "UR10 identification >= 20x faster than FIGAROH",
            "limit": 20.0,
            "unit": "x",
            "value": speedup,
            "at_least": True,
            "why": why,
        }
    )
    for t in out:
        v, lim = t["value"], t["limit"]
        if v is None:
            t["verdict"] = "NOT RUN"
        elif t.get("at_least"):
            t["verdict"] = "PASS" if v >= lim else f"FAIL ({lim / v:.2f}x short)"
        else:
            t["verdict"] = "PASS" if v <= lim else f"FAIL ({v / lim:.2f}x over)"
    return out


def run(repeat: int, progress, only_peers: bool = False) -> dict:
    """Every figure of one run (``only_peers``: the forward figures the target file needs and
    the peers)."""
    if pp.locate_urdf().suffix != ".urdf":  # the peers read URDF text, not a xacro
        raise RuntimeError(f"the shipped model is {pp.locate_urdf()}, not a .urdf")
    clm = pp.load_model()
    rng = np.random.default_rng(SEED)
    figs = Figures(progress)
    walk_q, samples, ref = forward_figures(figs, clm, rng, repeat)
    targets = target_file(clm, ref, repeat, envs.ignored_dir(OUT) / "targets.json")
    if not only_peers:
        em = pp.build_error_model(clm)
        baseline_figures(figs, clm, ref, repeat)
        python_solver_figures(figs, clm, ref)
        inverse_figures(figs, clm, walk_q, samples)
        jacobian_figures(figs, clm, em, walk_q, samples, repeat)
        calibration_figures(figs, clm, repeat)
    raw = figs.rows[0]["median"]
    for f in figs.rows:
        if "median" in f:
            f["ratio_to_raw_fk"] = f["median"] / raw
    peers = peer_figures(targets, progress)
    ur10 = None if only_peers else ur10_figures(repeat, progress)
    return {
        "figures": figs.rows,
        "peers": peers,
        "ur10": ur10,
        "targets": evaluate_targets(figs.rows, ur10),
        "target_file": str(
            targets.relative_to(Path.cwd()) if targets.is_relative_to(Path.cwd()) else targets
        ),
    }


def facts() -> dict:
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = None
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "cpu_count": os.cpu_count(),
        "cpu_affinity": affinity,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pinocchio": pin.__version__,
        "prru_pin": pp.__version__,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
        "load_average_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }


# ------------------------------------------------------------------------------------------
# Output
# ------------------------------------------------------------------------------------------
def fmt_time(s: float | None) -> str:
    if s is None:
        return "-"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("us", 1e-6)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s / 1e-9:.3g} ns"


def _table(rows: list[dict], first: str = "figure") -> list[str]:
    """Lines of a table of figures (a row without ``median`` prints its ``skipped`` text)."""
    head = (first, "n", "median", "p10", "p90", "x raw FK", "notes")
    cells = []
    for f in rows:
        if "median" not in f:
            cells.append((f["name"], "-", "-", "-", "-", "-", f["skipped"]))
            continue
        cells.append(
            (
                f["name"],
                str(f["samples"]),
                fmt_time(f["median"]),
                fmt_time(f["p10"]),
                fmt_time(f["p90"]),
                f"{f['ratio_to_raw_fk']:.3g}",
                f["notes"],
            )
        )
    width = [max(len(r[i]) for r in [head, *cells]) for i in range(len(head))]

    def line(r):  # name and notes left-aligned, numbers right-aligned
        return "  ".join(
            c.ljust(w) if i in (0, 6) else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, width, strict=True))
        ).rstrip()

    return [line(head), "-" * len(line(head)), *(line(r) for r in cells)]


def _peer_rows(peers: list[dict]) -> list[dict]:
    """The peers' rows, a status row for each peer without figures; environments in the notes
    of each peer's first row."""
    rows = []
    for p in peers:
        if "rows" not in p:
            rows.append({"name": p["peer"], "skipped": f"{p['status']}: {p['detail']}"})
            continue
        env = p["environment"]
        versions = ", ".join(f"{k} {v}" for k, v in env["packages"].items())
        first, *rest = p["rows"]
        venv = Path(env["executable"]).parents[1].name
        rows.append(
            dict(first, notes=f"{first['notes']} [{venv}: python {env['python']}, {versions}]")
        )
        rows += rest
    return rows


def _target_lines(targets: list[dict]) -> list[str]:
    def show(v, unit):
        return "-" if v is None else (f"{v:.3g}x" if unit == "x" else fmt_time(v))

    cells = [
        (t["what"], show(t["value"], t["unit"]), show(t["limit"], t["unit"]), t["verdict"])
        for t in targets
    ]
    head = ("target", "measured", "limit", "verdict")
    width = [max(len(r[i]) for r in [head, *cells]) for i in range(4)]

    def line(r):
        return "  ".join(
            c.ljust(w) if i in (0, 3) else c.rjust(w)
            for i, (c, w) in enumerate(zip(r, width, strict=True))
        ).rstrip()

    lines = [line(head), "-" * len(line(head)), *(line(r) for r in cells)]
    lines += [f"  {t['target']}: {t['why']}" for t in targets if t["value"] is None and t["why"]]
    return lines


def print_tables(info: dict, result: dict, wall: float, repeat: int) -> None:
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    if info["OPENBLAS_NUM_THREADS"] == "unset":
        print("warning: OPENBLAS_NUM_THREADS is unset (BLAS threads may distort small timings)")
    print(
        f"repeat={repeat}: n = samples per figure; medians, 10th/90th percentiles; x raw FK = "
        "median / raw FK median of the same environment"
    )
    print()
    print("prru_pin, this environment")
    print("\n".join(_table(result["figures"])))
    print()
    print(f"peers, each in its own environment, on the same targets ({result['target_file']})")
    print("\n".join(_table(_peer_rows(result["peers"]), "peer figure")))
    ur10 = result["ur10"]
    if ur10 is not None:
        print()
        print("serial calibration, UR10, 100 poses, same data (this environment, [bench] extra)")
        rows = ur10["rows"] or [{"name": "ur10 FIGAROH", "skipped": ur10["detail"]}]
        print("\n".join(_table(rows, "ur10 figure")))
    print()
    print("\n".join(_target_lines(result["targets"])))
    print(f"total wall time {wall:.1f} s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="sample-count multiplier (default 3)")
    parser.add_argument(
        "--json", action="store_true", help="print a JSON object instead of the tables"
    )
    parser.add_argument(
        "--only-peers",
        action="store_true",
        help="only the forward figures the target file needs, then the peers (make bench-peers)",
    )
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")
    t0 = time.perf_counter()
    progress = (
        (lambda name: None)
        if args.json or not sys.stderr.isatty()
        else (
            lambda name: print(
                f"  ... {name} done ({time.perf_counter() - t0:.1f} s)", file=sys.stderr
            )
        )
    )
    info = facts()
    result = run(args.repeat, progress, args.only_peers)
    info["load_average_1min_end"] = facts()["load_average_1min"]
    wall = time.perf_counter() - t0
    if args.json:
        out = {"machine": info, "repeat": args.repeat, "wall_seconds": wall, "unit": "seconds"}
        print(json.dumps({**out, **result}, indent=2))
    else:
        print_tables(info, result, wall, args.repeat)
    return 0


if __name__ == "__main__":
    sys.exit(main())
