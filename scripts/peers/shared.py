"""What ``scripts/benchmark.py`` and its peers share: the target file, the result file, the timing.

Needs only the standard library and NumPy: the peers' virtual environments have no prru_pin (PlaCo's
pins ``pin==3.8.0``), so this module imports nothing of it.

Target file (JSON, ``format`` = :data:`TARGET_FORMAT`), written by ``scripts/benchmark.py`` in each
run from what it has just solved:

- ``urdf``: the 3-PRRU's URDF text (prru_pin's shipped ``urdf/prru.urdf``): every peer builds its
  model from this text, so all solve the same assembly.
- ``joint_names``: the joints of a configuration vector, in its order (all have one coordinate).
- ``actuated``: the actuated joints; every actuator vector is in this order [m].
- ``closures``: ``[[frame_a, frame_b], ...]`` links whose frames coincide in every assembled
  configuration (6-D loop closures).
- ``measured_frame``: the platform link.
- ``q_home``: (nq,) [m or rad] the home configuration (assembled; the start of every solve).
- ``tol``: the closure tolerance [m and rad]: inf-norm of each closure's 6-D log error.
- ``repeat``: the benchmark's sample-count multiplier (the peers' raw-FK sample count uses it).
- ``warm``: the 1 mm random walk from home: ``warmup`` (10, n_act), then ``targets`` (n, n_act),
  each solved from the previous solution; ``q`` (n, nq) [m or rad] and ``platform`` (n, 3) [m]
  are prru_pin's solutions of ``targets`` (platform position in ``base``).
- ``cold``: ``targets`` (m, n_act), each solved from home; ``q`` and ``platform`` as for ``warm``.

Result file (JSON, ``format`` = :data:`RESULT_FORMAT`), written by a peer script: ``peer``,
``environment`` (Python, packages) and ``rows``, each made by :func:`row` (seconds).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

import numpy as np

TARGET_FORMAT = "prru-bench-targets/1"
RESULT_FORMAT = "prru-bench-peer/1"
#: Largest platform-position [m] or configuration [m or rad] difference from prru_pin's solutions
#: for a peer to count as agreeing (the solvers close the loops to 1e-12).
AGREEMENT = 1e-9
#: Raw forward kinematics: samples per ``repeat`` and calls per sample (one call is close to the
#: timer's resolution).
RAW_SAMPLES, RAW_CALLS = 50, 1000


# ------------------------------------------------------------------------------------------
# Timing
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


def time_walk(solve, start, warmup, targets, q_of=lambda out: out[0]) -> tuple[np.ndarray, list]:
    """Time ``solve(a, q)`` along a walk: the ``warmup`` targets solved first, untimed, from
    ``start``, then each target from the previous solution (``q_of(output)``).

    Returns :func:`time_calls`' (n,) per-call seconds and the outputs.
    """
    q = start
    for a in warmup:
        q = q_of(solve(a, q))
    state = {"q": q}

    def step(a):
        out = solve(a, state["q"])
        state["q"] = q_of(out)
        return out

    return time_calls(step, list(targets), warmup=0)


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


def row(name: str, times, raw_median: float | None, notes: str = "", **extra) -> dict:
    """One figure: median, 10th and 90th percentiles [s] of ``times`` and the median's ratio to
    ``raw_median`` (raw forward kinematics in the same environment; None: this is that figure)."""
    t = np.asarray(times, dtype=float)
    median = float(np.median(t))
    return {
        "name": name,
        "samples": int(t.size),
        "median": median,
        "p10": float(np.percentile(t, 10)),
        "p90": float(np.percentile(t, 90)),
        "ratio_to_raw_fk": 1.0 if raw_median is None else median / raw_median,
        "notes": notes,
        **extra,
    }


# ------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------
def _lists(value):
    """JSON-ready copy: arrays to nested lists."""
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


def write_targets(path: Path, **fields) -> Path:
    """Write the target file (fields as in the module docstring)."""
    missing = {"urdf", "joint_names", "actuated", "closures", "q_home", "warm", "cold"} - set(
        fields
    )
    if missing:
        raise ValueError(f"target file without {sorted(missing)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"format": TARGET_FORMAT, **_lists(fields)}))
    return path


def read_targets(path: Path) -> dict:
    """Read a target file; the arrays of ``q_home``, ``warm`` and ``cold`` as float arrays."""
    t = json.loads(Path(path).read_text())
    if t.get("format") != TARGET_FORMAT:
        raise ValueError(f"{path}: format {t.get('format')!r}, expected {TARGET_FORMAT!r}")
    t["q_home"] = np.array(t["q_home"], dtype=float)
    for part in ("warm", "cold"):
        t[part] = {k: np.array(v, dtype=float) for k, v in t[part].items()}
    return t


def environment(*packages: str) -> dict:
    """The facts of this environment that timings depend on, with the versions of ``packages``."""
    versions = {}
    for p in ("numpy", *packages):
        try:
            versions[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            versions[p] = None
    return {
        "python": platform.python_version(),
        "executable": sys.executable,
        "packages": versions,
        "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "unset"),
    }


def write_result(path: Path, peer: str, env: dict, rows: list[dict]) -> None:
    """Write a peer's result file."""
    Path(path).write_text(
        json.dumps({"format": RESULT_FORMAT, "peer": peer, "environment": env, "rows": rows})
    )


def read_result(path: Path) -> dict:
    """Read a peer's result file."""
    r = json.loads(Path(path).read_text())
    if r.get("format") != RESULT_FORMAT:
        raise ValueError(f"{path}: format {r.get('format')!r}, expected {RESULT_FORMAT!r}")
    return r


# ------------------------------------------------------------------------------------------
# The closed-loop FK figures of a peer
# ------------------------------------------------------------------------------------------
def _solution_row(name, times, outs, part, check, raw_median, what: str) -> dict:
    """A timed FK figure with its agreement with prru_pin's solutions (``part`` of the target
    file); ``check(q) -> (platform position (3,) [m], closure residual)`` in the peer's model."""
    q = np.array([o[0] for o in outs])
    iters = np.array([o[1] for o in outs], dtype=float)
    failed = int(sum(not o[2] for o in outs))
    checked = [check(qk) for qk in q]
    positions = np.array([p for p, _ in checked])
    dp = float(np.abs(positions - part["platform"]).max())
    dq = float(np.abs(q - part["q"]).max())
    residual = float(max(r for _, r in checked))
    agree = "agree" if max(dp, dq) <= AGREEMENT else f"DISAGREE (> {AGREEMENT:g})"
    return row(
        name,
        times,
        raw_median,
        f"{what}; {iters.mean():.2f} it/solve, closure <= {residual:.0e}, "
        f"{failed} not converged; vs prru_pin: max |dp| {dp:.1e} m, max |dq| {dq:.1e} ({agree})",
        mean_iterations=float(iters.mean()),
        not_converged=failed,
        max_residual=residual,
        max_position_deviation=dp,
        max_q_deviation=dq,
        agrees=bool(max(dp, dq) <= AGREEMENT),
    )


def fk_rows(t: dict, solve, check, raw_fk, raw_note: str, how: str) -> list[dict]:
    """The figures every closed-loop FK peer reports: ``raw_fk``, ``fk_warm``, ``fk_home``.

    Args:
        t: the target file (:func:`read_targets`).
        solve: ``solve(actuators (n_act,), q_start (nq,)) -> (q (nq,), iterations, converged)``,
            configurations in ``t["joint_names"]`` order.
        check: ``check(q) -> (platform position (3,) [m], closure residual [m and rad])``,
            untimed.
        raw_fk: one raw forward-kinematics call of the peer's library on the same model.
        raw_note: what ``raw_fk`` is.
        how: how the peer closes the loops (the notes of its FK rows).
    """
    raw = row("raw_fk", time_batches(raw_fk, RAW_SAMPLES * t["repeat"], RAW_CALLS), None, raw_note)
    home = t["q_home"]
    # the warm-up steps of prru_pin's fk_warm, on the peer's own solutions
    times, outs = time_walk(solve, home, t["warm"]["warmup"], t["warm"]["targets"])
    warm = _solution_row("fk_warm", times, outs, t["warm"], check, raw["median"], how)
    times, outs = time_calls(lambda a: solve(a, home), list(t["cold"]["targets"]), warmup=2)
    cold = _solution_row(
        "fk_home", times, outs, t["cold"], check, raw["median"], how + ", direct from home"
    )
    return [raw, warm, cold]
