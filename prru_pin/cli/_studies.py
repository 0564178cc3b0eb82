"""The study commands: ``montecarlo`` (accuracy against noise and pose count over random true
robots) and ``calibrate-many`` (a fleet, one file per robot), on local processes or Dask.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .. import studies
from .._json import to_json
from ..exceptions import InvalidValueError
from ..outputs import check_output_folder, check_outputs, write_outputs
from ._calibrate import implausible_fit, refused, units_check
from ._export import load_record
from ._inputs import load_robot, model_inputs, read_file
from ._render import emit, table

#: Largest ``--workers``: more local processes than this is a typo.
MAX_WORKERS = 1024


_STUDY_FILES = ("trials.csv", "summary.json", "accuracy_vs_noise.png", "accuracy_vs_poses.png")


def _backend(args) -> dict:
    """``backend``, ``workers``, ``scheduler`` of :func:`prru_pin.studies.parallel_map` from
    ``--workers`` and ``--scheduler``."""
    if args.scheduler is None:
        return {"backend": "local", "workers": args.workers or 1, "scheduler": None}
    if args.workers is not None:
        raise InvalidValueError(
            "--workers",
            args.workers,
            "left out with --scheduler (the cluster's workers run the jobs)",
        )
    if importlib.util.find_spec("distributed") is None:  # before the work, not at its first job
        raise InvalidValueError(
            "--scheduler",
            args.scheduler,
            f"the optional Dask scheduler client installed: {studies.CLUSTER_EXTRA}",
        )
    return {"backend": "dask", "workers": 1, "scheduler": args.scheduler}


def _backend_text(backend: dict) -> str:
    if backend["scheduler"] is not None:
        return f"Dask scheduler {backend['scheduler']}"
    k = backend["workers"]
    return "this process" if k == 1 else f"{k} local processes"


def _check_folder_outputs(args, names: Sequence[str], inputs) -> tuple[Path, list[Path]]:
    """``--out`` a folder (or missing) and its outputs writable (refused before the work)."""
    folder = check_output_folder(args.out, names)
    paths = [Path(args.out) / n for n in names]
    if folder.is_dir():
        check_outputs(paths, force=args.force, inputs=inputs)
    return folder, paths


def _spread_cell(s: dict | None) -> str:
    if s is None:
        return "-"
    return f"{s['median'] * 1e6:.2f} [{s['p10'] * 1e6:.2f}, {s['p90'] * 1e6:.2f}]"


def _study_text(payload: dict) -> str:
    models = ("nominal", "conventional", "cmc")
    lines = [
        f"Monte Carlo: {payload['trials']} trials ({payload['design']['trials_per_level']} random "
        f"robots per level, seed {payload['seed']}), {payload['design']['kind']} measurements, "
        f"{payload['design']['test_poses']} held-out poses; run on {payload['run_on']}",
        "held-out mean position error against the noise-free truth [um]: median [10 %, 90 %]",
    ]
    for axis, first in (("noise", "noise [um]"), ("poses", "poses")):
        rows = [
            (
                f"{e['noise_position'] * 1e6:g}" if axis == "noise" else e["poses"],
                e["poses"] if axis == "noise" else f"{e['noise_position'] * 1e6:g}",
                *(_spread_cell(e["mean_position"][m]) for m in models),
                "-"
                if e["cmc_better_than_conventional"] is None
                else f"{e['cmc_better_than_conventional']}/{e['trials']}",
            )
            for e in payload[axis]
        ]
        other = "poses" if axis == "noise" else "noise [um]"
        lines += ["", table(rows, (first, other, *models[:2], "CMC", "CMC better"))]
    if payload.get("conventional_not_applicable"):
        lines += ["", f"conventional model not run: {payload['conventional_not_applicable']}"]
    lines += [
        "",
        f"CMC fits converged: {payload['converged']} of {payload['trials']}; failed fits: "
        f"{payload['failed_fits']} (see the error column)",
        f"wrote {', '.join(payload['outputs'])} ({payload['seconds']:.1f} s)",
    ]
    return "\n".join(lines)


def cmd_montecarlo(args: argparse.Namespace) -> int:
    """``prru-pin montecarlo`` with its parsed options (``prru-pin montecarlo --help``).

    Returns:
        The exit code.
    """
    t0 = time.perf_counter()
    clm = load_robot(args)
    inputs = model_inputs(args, clm)
    folder, paths = _check_folder_outputs(args, _STUDY_FILES, inputs)
    backend = _backend(args)
    studies.check_plotting()  # before the work, not after it
    specs = studies.study_design(
        args.trials,
        args.seed,
        noise_levels=args.noise_levels,
        pose_counts=args.pose_counts,
        poses=args.poses,
        kind=args.measure,
        test_poses=args.test_poses,
    )
    source = studies.ModelSource.of(clm)
    rows = studies.run_trials(specs, source=source, progress=not args.json, **backend)
    payload = {
        "seed": args.seed,
        "design": {
            "trials_per_level": args.trials,
            "noise_levels": list(args.noise_levels),
            "orientation_per_position": studies.ORIENTATION_PER_POSITION,
            "pose_counts": list(args.pose_counts),
            "poses": args.poses,
            "kind": args.measure,
            "test_poses": args.test_poses,
        },
        "run_on": _backend_text(backend),
        **studies.summarize_study(rows),
        # None: the conventional model was fitted; else why it does not apply (columns NaN)
        "conventional_not_applicable": studies.why_not_conventional(clm),
        "trials_csv_columns": list(studies.TRIAL_COLUMNS),
        "outputs": [str(p) for p in paths],
    }
    pngs = [studies.plot_study(payload, axis) for axis in studies.AXES]
    payload["seconds"] = time.perf_counter() - t0
    texts: dict[str | os.PathLike[str], str | bytes] = {
        paths[0]: studies.trials_csv(rows),
        paths[1]: to_json(payload) + "\n",
        paths[2]: pngs[0],
        paths[3]: pngs[1],
    }
    folder.mkdir(parents=True, exist_ok=True)
    write_outputs(texts, force=args.force, inputs=inputs)
    emit(args, payload, _study_text(payload))
    return 0


def _fleet_names(files: Sequence[str]) -> list[str]:
    names = [Path(f).stem for f in files]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise InvalidValueError(
            "CSV", twice, "files with distinct names (the outputs are DIR/<name>.json and .urdf)"
        )
    return names


def cmd_calibrate_many(args: argparse.Namespace) -> int:
    """``prru-pin calibrate-many`` with its parsed options (``prru-pin calibrate-many --help``).

    Returns:
        The exit code.
    """
    t0 = time.perf_counter()
    clm = load_robot(args)
    names = _fleet_names(args.files)
    outputs = [f"{n}{ext}" for n in names for ext in (".json", ".urdf")] + ["fleet.csv"]
    inputs = [*args.files, *model_inputs(args, clm)]
    folder, paths = _check_folder_outputs(args, outputs, inputs)
    backend = _backend(args)
    robots = [(n, read_file(f, clm)) for n, f in zip(names, args.files, strict=True)]  # all, first
    implausible = [f"{n}: {why}" for n, m in robots if (why := units_check(clm, m))]
    if implausible and not args.force_write:  # found before the fits: they are not run
        return refused("; ".join(implausible), [str(folder)])
    results = studies.calibrate_fleet(
        robots, source=studies.ModelSource.of(clm), progress=not args.json, **backend
    )
    implausible += [
        f"{r['row']['robot']}: {why}"
        for r in results
        if (why := implausible_fit(r["report"]["details"]))
    ]
    if implausible and not args.force_write:
        return refused("; ".join(implausible), [str(folder)])
    texts: dict[str | os.PathLike[str], str | bytes] = {}
    for k, r in enumerate(results):
        report, urdf = paths[2 * k], paths[2 * k + 1]
        known = load_record(args, clm, args.files[k])
        texts[report] = to_json({**r["report"], "urdf_out": str(urdf), **known}) + "\n"
        texts[urdf] = r["urdf"]
    rows = [r["row"] for r in results]
    texts[paths[-1]] = studies.fleet_csv(rows)
    folder.mkdir(parents=True, exist_ok=True)
    write_outputs(texts, force=args.force, inputs=inputs)
    for r in results:
        for line in r["warnings"]:
            print(f"prru-pin: warning: {r['row']['robot']}: {line}", file=sys.stderr)
    for line in implausible:
        print(f"prru-pin: warning: the fit cannot be right: {line}", file=sys.stderr)
    cells = [
        (
            row["robot"],
            row["rows"],
            row["kind"],
            row["unknowns"],
            f"{row['training_mean_position'] * 1e6:.2f}",
            "yes" if row["converged"] else "no",
            row["warnings"],
        )
        for row in rows
    ]
    header = (
        "robot",
        "rows",
        "kind",
        "unknowns",
        "training mean pos [um]",
        "converged",
        "warnings",
    )
    seconds = time.perf_counter() - t0
    payload = {
        "robots": rows,
        "run_on": _backend_text(backend),
        "outputs": [str(p) for p in paths],
        "seconds": seconds,
    }
    text = "\n".join(
        [
            f"CMC calibration of {len(rows)} robots on {_backend_text(backend)}",
            table(cells, header),
            f"wrote {len(rows)} reports (<robot>.json), {len(rows)} calibrated URDFs "
            f"(<robot>.urdf) and {paths[-1]} ({seconds:.1f} s)",
        ]
    )
    emit(args, payload, text)
    return 0
