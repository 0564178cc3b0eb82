"""The demo (``prru_pin.demo.run_demo`` and ``prru-pin demo``): outputs, report, model ranking.

The heavy checks use a small demo through the Python API (30 D-optimal training poses from a pool
of 60, 20 held-out poses); one CLI run uses the default sizes without Monte Carlo (~10 s).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import prru_pin as pp
from prru_pin.cli import main
from prru_pin.demo import (
    _OUTPUTS,
    _plot_monte_carlo,
    _summarise_monte_carlo,
    format_report,
    monte_carlo,
    run_demo,
)
from prru_pin.exceptions import OutputExistsError
from prru_pin.formats.measurements import read_measurements

SMALL = {"n_train": 30, "n_test": 20, "pool": 60}
SEED = 1
MODELS = (
    "nominal (true device frame)",
    "nominal (registration fitted)",
    "conventional",
    "CMC",
    "CMC, position only",
)
# Held-out CMC error against the noise-free truth: noise 10 um / 20 urad per axis and 30 training
# poses give ~10 um (observed 10.5 um); 50 um still fails for any uncalibrated model (~mm).
CMC_HELD_OUT_POSITION = 5e-5
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[dict, str, Path]:
    out = tmp_path_factory.mktemp("demo")
    payload, text = run_demo(out=out, seed=SEED, trials=0, progress=False, **SMALL)
    return payload, text, out


def _rows(payload: dict) -> dict[str, dict]:
    return {r["model"]: r for r in payload["held_out_vs_truth"]}


def test_outputs_listed_exist(demo):
    payload, _, out = demo
    listed = {Path(p).name for p in payload["outputs"]}
    # trials=0: no Monte Carlo plot; everything else is written, the report included
    assert listed == set(_OUTPUTS) - {"monte_carlo.png"}
    assert not (out / "monte_carlo.png").exists()
    for p in map(Path, payload["outputs"]):
        assert p.parent == out
        assert p.is_file() and p.stat().st_size > 0, p
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG_MAGIC, p


def test_html_report_is_the_demo_run(demo):
    payload, _, out = demo
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "ISO 9283:1998" in page and '<section id="iso9283">' in page
    # the report's run is the demo's CMC calibration: its training pose count is on the page
    assert f"{payload['train_poses']} training poses" in page


@pytest.mark.parametrize(
    "name", ["calibrated_cmc.urdf", "calibrated_conventional.urdf"], ids=["cmc", "conventional"]
)
def test_urdf_outputs_load(demo, clm, name):
    model = pp.load_model(demo[2] / name)
    assert model.actuated_joints == clm.actuated_joints
    assert len(model.closures) == 2
    # the calibrated model differs from the nominal one (errors of ~1 mm were identified)
    a = np.array([0.02, -0.01, 0.03])
    d = np.abs(
        pp.solve_forward_kinematics(model, a).oMplatform.translation
        - pp.solve_forward_kinematics(clm, a).oMplatform.translation
    ).max()
    assert d > 1e-5


def test_report_json_matches_payload(demo, clm):
    payload, _, out = demo
    report = json.loads((out / "report.json").read_text())
    assert report["outputs"] == payload["outputs"]
    assert report["train_poses"] == SMALL["n_train"]
    assert report["test_poses"] == SMALL["n_test"]
    assert report["seed"] == SEED
    assert report["monte_carlo"] == {}
    assert report["compensation_targets"] == min(30, SMALL["n_test"])
    assert [r["model"] for r in report["held_out_vs_truth"]] == list(MODELS)
    # position-only row: no orientation error, NaN written as null
    assert report["held_out_vs_truth"][-1]["mean_orientation"] is None
    for mine, written in zip(
        payload["held_out_vs_truth"], report["held_out_vs_truth"], strict=True
    ):
        assert written["mean_position"] == mine["mean_position"]  # JSON repr: exact
    meas = read_measurements(out / "measurements.csv", clm)
    assert meas.n == SMALL["pool"] + SMALL["n_test"]


def test_text_has_the_five_model_rows(demo):
    payload, text, _ = demo
    lines = text.split("Compensation on the true robot")[0].splitlines()  # the first table
    for name in MODELS:
        matching = [line for line in lines if line.startswith(f"| {name} ")]
        assert len(matching) == 1, name
    cells = next(line for line in lines if line.startswith("| CMC, position only "))
    assert cells.split("|")[4].strip() == "-"  # no orientation for position-only data
    cmc = _rows(payload)["CMC"]
    assert f"{cmc['mean_position'] * 1e3:.4f}" in next(
        line for line in lines if line.startswith("| CMC ")
    )
    assert "outputs: " in text and "report.json" in text
    assert "Compensation on the true robot (20 task targets" in text
    assert "Monte Carlo" not in text  # trials=0


def test_text_tables_line_up(demo):
    """Each Markdown table has lines of one length (readable as plain text)."""
    text = demo[1]
    tables, current = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            current.append(line)
        elif current:
            tables.append(current)
            current = []
    assert len(tables) == 2
    for table in tables:
        assert len({len(line) for line in table}) == 1, table


def test_cmc_beats_conventional_and_nominal(demo):
    rows = _rows(demo[0])
    cmc = rows["CMC"]["mean_position"]
    assert cmc < CMC_HELD_OUT_POSITION
    assert cmc < rows["conventional"]["mean_position"]
    assert cmc < rows["nominal (true device frame)"]["mean_position"]
    assert cmc < rows["nominal (registration fitted)"]["mean_position"]
    assert rows["CMC, position only"]["mean_position"] < CMC_HELD_OUT_POSITION
    assert rows["CMC"]["mean_orientation"] < rows["conventional"]["mean_orientation"]
    # the uncalibrated robot is millimetres off (1 mm / 1 mrad placement errors)
    assert rows["nominal (true device frame)"]["mean_position"] > 1e-3


def test_compensation_cmc_beats_nominal(demo):
    comp = demo[0]["compensation_task_errors"]
    assert set(comp) == {"nominal", "conventional", "CMC"}
    # CMC commands reach z within ~10 um (noise level); the nominal ones miss by millimetres
    assert comp["CMC"]["mean_abs_z"] < 5e-5
    assert comp["CMC"]["mean_abs_z"] < comp["nominal"]["mean_abs_z"]
    assert comp["CMC"]["mean_abs_tilt"] < comp["nominal"]["mean_abs_tilt"]


@pytest.mark.parametrize(
    "existing",
    ["measurements.csv", "report.json", "monte_carlo.png"],
    ids=["csv", "report", "stale-plot"],
)
def test_existing_outputs_without_force(tmp_path, existing):
    (tmp_path / existing).write_text("sentinel\n")
    with pytest.raises(OutputExistsError, match=rf"{existing} exists"):
        run_demo(out=tmp_path, trials=0, progress=False, **SMALL)
    assert (tmp_path / existing).read_text() == "sentinel\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [existing]


def test_monte_carlo_one_trial(clm, tmp_path):
    mc = monte_carlo(clm, 1, seed=2, n_train=30, n_test=10, progress=False)
    assert len(mc) == 1
    r = mc[0]
    assert r["seed"] == 2000
    assert r["CMC"]["mean_position"] < CMC_HELD_OUT_POSITION
    assert r["CMC"]["mean_position"] < r["nominal"]["mean_position"]
    assert r["CMC"]["mean_position"] < r["conventional"]["mean_position"]
    summary = _summarise_monte_carlo(mc)
    assert summary["trials"] == 1
    assert summary["cmc_better_than_conventional"] == 1
    assert summary["mean_position"]["CMC"]["median"] == r["CMC"]["mean_position"]
    _plot_monte_carlo(tmp_path / "mc.png", mc)
    assert (tmp_path / "mc.png").read_bytes()[:8] == PNG_MAGIC


def test_format_report_with_monte_carlo(demo):
    payload = dict(demo[0])
    mc = [
        {
            name: {
                "mean_position": v,
                "mean_orientation": v,
                "max_position": v,
                "max_orientation": v,
            }
            for name, v in zip(("nominal", "conventional", "CMC"), vals, strict=True)
        }
        | {"cmc_seconds": 1.0, "seed": k}
        for k, vals in enumerate([(4e-3, 3e-3, 1e-5), (5e-3, 1e-5, 2e-5)])
    ]
    payload["monte_carlo"] = _summarise_monte_carlo(mc)
    text = format_report(payload)
    assert "Monte Carlo over 2 random true robots" in text
    assert "- CMC better than conventional in 1 of 2 trials" in text
    assert "- CMC: 0.0150 [0.0100, 0.0200]" in text  # median [min, max] in mm
    assert math.isclose(payload["monte_carlo"]["cmc_seconds_median"], 1.0)


def test_cli_demo_smoke(capsys, demo_run):
    """``prru-pin demo --trials 0`` with the default sizes (~10 s, the session's run)."""
    out = demo_run.folder
    assert demo_run.rc == 0, demo_run.err
    for name in MODELS:
        assert f"| {name} " in demo_run.out
    assert "Held-out poses (100)" in demo_run.out
    assert (out / "report.json").is_file()
    report = json.loads((out / "report.json").read_text())
    rows = _rows(report)
    assert rows["CMC"]["mean_position"] < rows["conventional"]["mean_position"]
    assert rows["CMC"]["mean_position"] < CMC_HELD_OUT_POSITION
    # a second run refuses to overwrite: exit 2, one line
    rc = main(["demo", "--out", str(out), "--trials", "0"])
    captured = capsys.readouterr()
    assert rc == 2
    assert captured.err.strip().count("\n") == 0 and "exists" in captured.err
