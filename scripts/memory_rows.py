"""Peak memory and time of ``prru-pin calibrate`` (and ``validate``) against the pose rows.

For each N, N simulated 3-PRRU pose rows along a continuous trajectory (one true robot and
device frame, seeded, noise 10 um and 20 urad) are written to a CSV a chunk of rows at a time
(the generation never holds more than one chunk). Then ``prru-pin calibrate FILE --out U
--report R`` runs in a subprocess with its defaults (the noise estimated, the model size chosen
by cross-validation, the predicted accuracy at 50 poses), with ``OPENBLAS_NUM_THREADS=1``. Its
wall time (``time.perf_counter`` around the child: start-up, reading and the report included)
and peak resident set size (``os.wait4``'s ``ru_maxrss`` of that child alone, kB on Linux;
1 MB = 10^6 bytes here) are printed in a table, with its CPU seconds (user + system: the time
per row without the share other processes take of a loaded machine) per 1,000 rows;
``--validate`` also runs ``prru-pin validate FILE`` (the nominal model, the device frame
registered) on each file.

Targets (issue 18, "Memory bounded by the unknowns"): 100,000 rows in under 1 GB peak RSS and
1,000,000 rows in under 2 GB, the time linear in the rows.

Run from the repository root:

    .venv/bin/python scripts/memory_rows.py                      # 10,000 and 100,000 rows
    .venv/bin/python scripts/memory_rows.py --rows 1000000 --validate
    .venv/bin/python scripts/memory_rows.py --rows 2000 --keep /tmp/rows   # keep the files

Work files go to a temporary directory (``--keep DIR`` keeps them in DIR instead, and reuses
the row files a run wrote there before: the same rows for the same N and seed).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scaling import cli_command, run_child  # the same child runner: wall, peak RSS, CPU

DEFAULT_ROWS = (10_000, 100_000)
#: Rows simulated and written per chunk of the CSV.
CHUNK_ROWS = 20_000
#: Peak RSS targets [MB] by row count (issue 18).
TARGETS_MB = {100_000: 1000.0, 1_000_000: 2000.0}


def trajectory(clm, start: int, stop: int) -> np.ndarray:
    """(stop - start, n_act) [m or rad] rows ``start .. stop`` of a continuous trajectory, as a
    tracker in continuous mode logs it: each actuator a sine over 90 % of its range, periods of
    997, 1499, 2003 .. rows (incommensurate: the rows cover the box), so that each row is a
    small step from the last (the batch forward kinematics chains them)."""
    lim = clm.actuator_limits
    mid, half = lim.mean(axis=1), 0.45 * (lim[:, 1] - lim[:, 0])
    periods = np.array([997.0, 1499.0, 2003.0, 2503.0, 3001.0, 3499.0])[: len(mid)]
    phase = np.linspace(0.0, np.pi, len(mid), endpoint=False)
    t = np.arange(start, stop, dtype=float)[:, None]
    return mid + half * np.sin(2 * np.pi * t / periods + phase)


def write_rows(path: Path, n: int, seed: int, chunk: int = CHUNK_ROWS) -> float:
    """Write n simulated pose rows of the shipped 3-PRRU (:func:`trajectory`) to ``path``,
    ``chunk`` rows at a time (one true robot and one device frame for all, drawn from ``seed``;
    each chunk's noise seeded by its index). Returns the seconds it took."""
    import prru_pin as pp
    from prru_pin.calibration import simulate
    from prru_pin.formats.measurements import measurements_csv

    t0 = time.perf_counter()
    clm = pp.load_model()
    first = None
    part = path.with_name(path.name + ".part")  # a run stopped midway leaves no row file to reuse
    with open(part, "w", encoding="utf-8") as out:
        for k, start in enumerate(range(0, n, chunk)):
            acts = trajectory(clm, start, min(start + chunk, n))
            if first is None:
                first = sim = simulate(clm, seed=seed, actuators=acts)
                out.write(measurements_csv(sim.measurements))
                continue
            sim = simulate(
                clm,
                seed=seed + 1000 * k,
                actuators=acts,
                params_true=first.params_true,
                device_M_base=first.device_M_base,
            )
            out.write(measurements_csv(sim.measurements).split("\n", 1)[1])
    os.replace(part, path)
    return time.perf_counter() - t0


def measure(n: int, work: Path, cli: list[str], seed: int, validate: bool, reuse: bool) -> dict:
    """Write n rows (``reuse``: unless the file is there), calibrate them (and validate the
    nominal model on them)."""
    csv, urdf, report = (
        work / f"rows_{n}_seed{seed}.csv",
        work / f"cal_{n}.urdf",
        work / f"report_{n}.json",
    )
    write_s = 0.0 if reuse and csv.exists() else write_rows(csv, n, seed)
    cal_s, cal_mb, cal_cpu = run_child(
        [*cli, "calibrate", str(csv), "--out", str(urdf), "--report", str(report), "--force"],
        work / f"calibrate_{n}.log",
    )
    doc = json.loads(report.read_text())
    selection = doc["details"].get("model_selection") or {}
    out = {
        "rows": n,
        "write_seconds": write_s,
        "seconds": cal_s,
        "peak_rss_mb": cal_mb,
        "cpu_seconds": cal_cpu,
        "fit_seconds": float(doc["fit"]["seconds"]),
        "kept": selection.get("label", "-"),
        "selection_poses": selection.get("selection_poses", n),
        "training_rms_um": 1e6 * float(doc["training_errors"]["mean_position"]),
    }
    if validate:
        out["validate_seconds"], out["validate_peak_rss_mb"], _ = run_child(
            [*cli, "validate", str(csv)], work / f"validate_{n}.log"
        )
    return out


def table(results: list[dict]) -> list[str]:
    """The printed table and the verdicts against :data:`TARGETS_MB`."""
    head = ["rows", "calibrate [s]", "CPU [s]", "CPU s / 1000 rows", "peak RSS [MB]", "kept"]
    head.append("chosen on")
    validated = any("validate_seconds" in r for r in results)
    if validated:
        head += ["validate [s]", "validate RSS [MB]"]
    lines = []
    cells = []
    for r in results:
        row = [
            str(r["rows"]),
            f"{r['seconds']:.1f}",
            f"{r['cpu_seconds']:.1f}",
            f"{1000 * r['cpu_seconds'] / r['rows']:.3f}",
            f"{r['peak_rss_mb']:.0f}",
            r["kept"],
            f"{r['selection_poses']} poses",
        ]
        if validated:
            row += [
                f"{r.get('validate_seconds', float('nan')):.1f}",
                f"{r.get('validate_peak_rss_mb', float('nan')):.0f}",
            ]
        cells.append(row)
    width = [max(len(c[i]) for c in [head, *cells]) for i in range(len(head))]
    lines.append("  ".join(h.rjust(w) for h, w in zip(head, width, strict=True)))
    lines.append("-" * (sum(width) + 2 * (len(width) - 1)))
    lines.extend("  ".join(c.rjust(w) for c, w in zip(row, width, strict=True)) for row in cells)
    for r in results:
        target = TARGETS_MB.get(r["rows"])
        if target is not None:
            verdict = "PASS" if r["peak_rss_mb"] < target else "MISS"
            lines.append(
                f"{r['rows']} rows: {r['peak_rss_mb']:.0f} MB peak RSS "
                f"(target < {target:.0f} MB): {verdict}"
            )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rows", type=int, nargs="+", default=None, help="pose row counts")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulation (default 0)")
    parser.add_argument("--validate", action="store_true", help="also run prru-pin validate")
    parser.add_argument(
        "--keep",
        default=None,
        metavar="DIR",
        help="keep the work files in DIR (and reuse the row files written there before)",
    )
    args = parser.parse_args(argv)
    rows = sorted(set(args.rows or DEFAULT_ROWS))
    if rows[0] < 100:
        parser.error("--rows must be >= 100 (the model-size choice needs that many poses)")
    cli = cli_command()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="prru_rows_"))
    work.mkdir(parents=True, exist_ok=True)
    results = []
    try:
        for n in rows:
            results.append(measure(n, work, cli, args.seed, args.validate, bool(args.keep)))
            r = results[-1]
            print(
                f"  ... {n} rows: written in {r['write_seconds']:.1f} s; calibrate "
                f"{r['seconds']:.1f} s, {r['peak_rss_mb']:.0f} MB",
                file=sys.stderr,
                flush=True,
            )
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print(
        f"python {sys.version.split()[0]}, OPENBLAS_NUM_THREADS=1 in the children, seed {args.seed}"
    )
    for line in table(results):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
