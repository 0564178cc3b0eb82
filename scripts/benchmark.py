"""Timing figures of prru_pin on the shipped 3-PRRU (a script that prints numbers, not a test).

Run from the repository root (one BLAS thread, so timings do not depend on the machine's load):

    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/benchmark.py
    OPENBLAS_NUM_THREADS=1 .venv/bin/python scripts/benchmark.py --repeat 5 --json

Every figure is a set of wall-time samples (``time.perf_counter``) taken after warm-up calls; the
table gives the median, the 10th and 90th percentiles and the ratio of the median to the median of
raw ``pinocchio.forwardKinematics`` on the same model, measured in the same run (the reference
unit: ratios travel between machines better than seconds). All randomness is seeded.

Figures:

1. ``raw_fk``: ``pin.forwardKinematics(model, data, q)`` (timed in batches of calls: one call is
   close to the timer's resolution).
2. ``fk_warm``: ``solve_forward_kinematics(clm, a_next, q_prev)`` along a random walk of 1 mm
   actuator steps (closure to 1e-12); mean Newton iterations in the notes. Target <= 50 us.
3. ``fk_home``: forward kinematics with continuation from home, random workspace actuators.
   ``fk_batch``: ``solve_forward_kinematics_batch`` of the first 300 targets of the walk in one
   call (the calibration's hot path), per pose; ``dls_warm`` / ``dls_home``: a plain-Pinocchio
   baseline on the targets of ``fk_warm`` / ``fk_home`` (see :func:`make_dls_fk`), warm-started
   along the walk and direct Newton from home; the largest |q - prru_pin's q| in the notes
   (checked < 1e-9).
4. ``ik_warm`` / ``ik_home``: ``solve_inverse_kinematics`` of the default task (z, rx, ry) with
   ``q_guess`` = the previous configuration of the walk, and from home for workspace targets.
5. ``platform_jacobian``.
6. ``id_jacobian``: ``identification_jacobian(em, clm, q)``, all 108 parameters, per pose
   (target <= 100 us); ``id_jacobian_fd``: the naive central finite difference of the same
   (2 x 108 ``em.apply`` + warm FK per pose); its max deviation from the analytic one in the notes.
7. ``calibrate_pose``: ``calibrate`` of 60 unknowns from 100 simulated pose measurements, one
   sample per seed (target <= 0.3 s); ``calibrate_position``: position-only data (reflector
   [0.12, 0.05, 0.03] m), for information.
8. ``calibrate_conventional``: the conventional (IK-based) calibration on the same pose data.

``--repeat N`` (default 3) scales every sample count: N calibration seeds, 100 N walk steps, ...
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np
import pinocchio as pin
import scipy

import prru_pin as pp
from prru_pin.calibration import calibrate, calibrate_conventional, simulate
from prru_pin.conventions import POSE_COMPONENTS
from prru_pin.kinematics import CLOSURE_TOL, DEFAULT_TASK, workspace

SEED = 20240611
#: Actuator step of the warm-start trajectory [m] and the box it stays in (limits are +-0.1 m).
STEP = 1e-3
WALK_BOX = 0.09
REFLECTOR = np.array([0.12, 0.05, 0.03])
FD_STEP = 1e-6
TARGETS = {"fk_warm": 50e-6, "id_jacobian": 100e-6, "calibrate_pose": 0.3}
#: Targets of one ``solve_forward_kinematics_batch`` call (``fk_batch``).
BATCH = 300
#: Damping of the plain-Pinocchio least-squares Newton baseline, and the largest |q| difference
#: from prru_pin's solutions that it may show.
DLS_DAMPING = 1e-12
DLS_AGREEMENT = 1e-9


# ------------------------------------------------------------------------------------------
# Timing helpers
# ------------------------------------------------------------------------------------------
def time_calls(fn, inputs, warmup: int = 3) -> tuple[np.ndarray, list]:
    """Time ``fn(x)`` once per input (after ``warmup`` untimed calls on the first inputs).

    Returns the (n,) per-call seconds and the outputs.
    """
    for x in inputs[:warmup]:
        fn(x)
    times, outs = [], []
    for x in inputs:
        t0 = time.perf_counter()
        out = fn(x)
        times.append(time.perf_counter() - t0)
        outs.append(out)
    return np.array(times), outs


def time_batches(fn, samples: int, number: int, warmup: int = 100) -> np.ndarray:
    """Per-call seconds of ``fn()``, each sample the mean of a batch of ``number`` calls."""
    for _ in range(warmup):
        fn()
    out = np.empty(samples)
    for s in range(samples):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        out[s] = (time.perf_counter() - t0) / number
    return out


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
                "target": TARGETS.get(name),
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
    )

    # 2. warm-started FK along a 1 mm random walk
    n_walk = 100 * repeat
    # the first 10 steps are the warm-up; a longer walk (for fk_batch) starts the same way
    acts = walk(clm, max(n_walk, BATCH) + 10, rng)
    qs = [clm.q_home]
    for a in acts[1:11]:
        qs.append(pp.solve_forward_kinematics(clm, a, qs[-1], tol=CLOSURE_TOL).q)
    state = {"q": qs[-1]}

    def fk_step(a):
        fk = pp.solve_forward_kinematics(clm, a, state["q"], tol=CLOSURE_TOL)
        state["q"] = fk.q
        return fk

    times, fks = time_calls(fk_step, list(acts[11 : 11 + n_walk]), warmup=0)
    iters = np.array([fk.iterations for fk in fks])
    worst = max(fk.closure_residual for fk in fks)
    walk_q = np.array([fk.q for fk in fks])
    figs.add(
        "fk_warm",
        times,
        f"{iters.mean():.2f} Newton it/solve, closure <= {worst:.0e}",
        mean_iterations=float(iters.mean()),
        mean=float(times.mean()),
    )

    # 3. FK from home (continuation)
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
        "home_targets": samples.actuators[2:],
        "home_q": np.array([fk.q for fk in fks[2:]]),
    }
    return walk_q, samples, ref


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
    q = clm.q_home
    for a in acts[1:11]:  # the same warm-up steps as fk_warm, on the baseline's own solutions
        q = dls(a, q)[0]
    state = {"q": q}

    def dls_step(a):
        out = dls(a, state["q"])
        state["q"] = out[0]
        return out

    cases = (
        ("dls_warm", "fk_warm", dls_step, acts[11 : 11 + len(walk_q)], walk_q, 0),
        (
            "dls_home",
            "fk_home",
            lambda a: dls(a, clm.q_home),
            ref["home_targets"],
            ref["home_q"],
            2,
        ),
    )
    for name, ours, fn, targets, q_ours, warmup in cases:
        times, outs = time_calls(fn, list(targets), warmup=warmup)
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
    calibrate(clm, sims[0].measurements)  # warm-up
    for name, data, reflector, what in (
        ("calibrate_pose", sims, None, "poses"),
        ("calibrate_position", sims_pos, REFLECTOR, "points"),
    ):
        times, res = time_calls(
            lambda s, r=reflector: calibrate(clm, s.measurements, reflector=r), data, warmup=0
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


def run(repeat: int, progress) -> tuple[dict, list[dict]]:
    clm = pp.load_model()
    em = pp.build_error_model(clm)
    rng = np.random.default_rng(SEED)
    figs = Figures(progress)
    walk_q, samples, ref = forward_figures(figs, clm, rng, repeat)
    baseline_figures(figs, clm, ref, repeat)
    inverse_figures(figs, clm, walk_q, samples)
    jacobian_figures(figs, clm, em, walk_q, samples, repeat)
    calibration_figures(figs, clm, repeat)

    ref = figs.rows[0]["median"]
    for f in figs.rows:
        if "median" in f:
            f["ratio_to_raw_fk"] = f["median"] / ref
            tgt = f["target"]
            f["verdict"] = None if tgt is None else ("PASS" if f["median"] <= tgt else "MISS")
    return facts(), figs.rows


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


def print_table(info: dict, figs: list[dict], wall: float) -> None:
    print("machine: " + ", ".join(f"{k}={v}" for k, v in info.items()))
    if info["OPENBLAS_NUM_THREADS"] == "unset":
        print("warning: OPENBLAS_NUM_THREADS is unset (BLAS threads may distort small timings)")
    head = ("figure", "n", "median", "p10", "p90", "x raw FK", "target", "verdict", "notes")
    rows = []
    for f in figs:
        if "median" not in f:
            rows.append((f["name"], "-", "-", "-", "-", "-", "-", "SKIP", f["skipped"]))
            continue
        rows.append(
            (
                f["name"],
                str(f["samples"]),
                fmt_time(f["median"]),
                fmt_time(f["p10"]),
                fmt_time(f["p90"]),
                f"{f['ratio_to_raw_fk']:.3g}",
                "-" if f["target"] is None else "<= " + fmt_time(f["target"]),
                f["verdict"] or "-",
                f["notes"],
            )
        )
    width = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]

    def line(r):  # name and notes left-aligned, numbers right-aligned
        cells = zip(r, width, strict=True)
        return "  ".join(
            c.ljust(w) if i in (0, 8) else c.rjust(w) for i, (c, w) in enumerate(cells)
        ).rstrip()

    print(line(head))
    print("-" * len(line(head)))
    for r in rows:
        print(line(r))
    print(f"total wall time {wall:.1f} s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="sample-count multiplier (default 3)")
    parser.add_argument(
        "--json", action="store_true", help="print a JSON object instead of the table"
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
    info, figs = run(args.repeat, progress)
    wall = time.perf_counter() - t0
    if args.json:
        print(
            json.dumps(
                {
                    "machine": info,
                    "repeat": args.repeat,
                    "wall_seconds": wall,
                    "unit": "seconds",
                    "figures": figs,
                },
                indent=2,
            )
        )
    else:
        print_table(info, figs, wall)
    return 0


if __name__ == "__main__":
    sys.exit(main())
