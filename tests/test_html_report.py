"""The HTML calibration report: ``run_record``'s blocks, ``report_html``'s page parsed as HTML5
and opened in headless Chromium with the network blocked.

Two small real calibrations of the shipped 3-PRRU are built once: 20 workspace poses plus 4 more
visits of each of the first 3 (32 rows: ISO 9283 RP exists), level "full" (fixed: no model-size
search), pose readings with the predicted accuracy at 8 poses; and the same rows read as one
reflector's positions, without an accuracy map. The payload is built as the CLI builds it and
read back from its JSON text, as ``prru-pin report report.json --html`` reads it.
"""

from __future__ import annotations

import io
import json
import re
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin._json import to_json
from prru_pin.calibration.report import check_html_supported, run_record
from prru_pin.exceptions import InvalidValueError
from prru_pin.formats.measurements import write_measurements
from prru_pin.html_report import (
    REQUIRED_KEYS,
    check_html_dependencies,
    fmt_length,
    fmt_si,
    report_html,
)
from prru_pin.provenance import provenance

html5lib = pytest.importorskip("html5lib", reason="html5lib (the [test] extra) is not installed")

SEED = 11
N_DISTINCT, N_REPEATED, EXTRA_VISITS = 20, 3, 4
N_ROWS = N_DISTINCT + N_REPEATED * EXTRA_VISITS
N_ACCURACY = 8
REFLECTOR = (0.12, 0.05, 0.03)
ARGV = ["prru-pin", "calibrate", "data.csv", "--level", "full", "--html", "report.html"]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
# Grey-level std of a screenshot (0-255): measured ~35 for the page's first screen (text,
# tables) and ~20 for the errors figure (axes, markers, lines on white); a blank page or figure
# is one colour, std 0.
MIN_PIXEL_STD = 10.0
#: the figures of the pose run and of the position run (no accuracy map)
FIGURES = {
    "pose": (
        "fig-coverage",
        "fig-errors",
        "fig-histogram",
        "fig-workspace-error",
        "fig-correlation",
        "fig-accuracy",
        "fig-iso9283",
    ),
    "position": (
        "fig-coverage",
        "fig-errors",
        "fig-histogram",
        "fig-workspace-error",
        "fig-correlation",
        "fig-iso9283",
    ),
}
RUNS = tuple(FIGURES)


@dataclass(frozen=True)
class Run:
    result: cal.CalibrationResult
    meas: pp.Measurements
    payload: dict
    page: str


def _payload(clm, result, meas, accuracy, csv: Path) -> dict:
    """The report JSON as ``calibrate --report --html`` writes it, read back."""
    payload = {
        **cal.cmc_report(result, meas, accuracy).to_dict(),
        "urdf_out": None,
        **run_record(clm, result, meas, accuracy=accuracy),
        "provenance": provenance(ARGV, {"file": csv, "urdf": None}),
    }
    return json.loads(to_json(payload))


@pytest.fixture(scope="module")
def runs(clm, tmp_path_factory) -> dict[str, Run]:
    ws = pp.sample_workspace(clm, N_DISTINCT + N_ACCURACY, seed=SEED)
    distinct = ws.actuators[:N_DISTINCT]
    act = np.vstack([distinct, np.repeat(distinct[:N_REPEATED], EXTRA_VISITS, axis=0)])
    folder = tmp_path_factory.mktemp("html")
    out = {}
    for name, measure, reflector in (("pose", "pose", None), ("position", "position", REFLECTOR)):
        sim = cal.simulate(clm, seed=SEED, actuators=act, measure=measure, reflector=reflector)
        meas = sim.measurements
        result = cal.calibrate(clm, meas, level="full")
        accuracy = (
            cal.predict_accuracy(result, ws.actuators[N_DISTINCT:]) if name == "pose" else None
        )
        csv = folder / f"{name}.csv"
        write_measurements(csv, meas)
        payload = _payload(clm, result, meas, accuracy, csv)
        out[name] = Run(result, meas, payload, report_html(payload))
    return out


def _without_library(page: str) -> str:
    """The page without its inlined plotly.js, the head's one typed script (4.8 MB that
    html5lib takes seconds to read)."""
    return re.sub(
        r'(<script type="text/javascript">).*?(</script>)', r"\1\2", page, count=1, flags=re.S
    )


def _text(page: str) -> str:
    """The page's visible text: every element's text but the scripts'."""
    doc = html5lib.parse(_without_library(page), treebuilder="etree", namespaceHTMLElements=False)
    for script in doc.iter("script"):
        script.text = None
    return " ".join(doc.find("body").itertext())


# ------------------------------------------------------------------------------------- run_record
def test_run_record_blocks(runs):
    p = runs["pose"].payload
    for block in (p["data"], p["per_pose"]):
        assert block["rows"] == list(range(1, N_ROWS + 1))
        assert not block["subsampled"] and block["rows_total"] == N_ROWS
    before, after = p["per_pose"]["before"], p["per_pose"]["after"]
    assert len(before["position"]) == len(after["orientation"]) == N_ROWS
    # 1 mm / 1 mrad placement errors: the registered nominal model is ~100 um off, the
    # calibrated one at the noise (10 um per axis); a factor 3 separates them by far
    assert np.mean(before["position"]) > 3 * np.mean(after["position"])
    assert after["summary"]["mean_position"] == pytest.approx(
        p["training_errors"]["mean_position"], rel=1e-9
    )  # the same errors as the report's (one FK per row, same model): rounding only
    corr = np.array(p["correlation"]["matrix"])
    k = len(p["parameters"])
    assert corr.shape == (k, k)
    # C_ij / sqrt(C_ii C_jj) of a symmetric covariance: unit diagonal, symmetric, to rounding
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-9)
    np.testing.assert_allclose(corr, corr.T, atol=1e-9)
    largest = [abs(c["r"]) for c in p["correlation"]["largest"]]
    assert largest == sorted(largest, reverse=True)
    upper = np.abs(corr[np.triu_indices(k, 1)])
    assert largest[0] == pytest.approx(upper.max(), abs=1e-12)
    ident = p["identifiability"]
    assert ident["n_unknowns"] == k
    assert ident["analytic_minimal"] == (
        ident["n_placement"]
        + len(ident["held_at_nominal"])
        + len(ident["removed_for_device_frame"])
    )
    assert ident["n_parameters"] - ident["analytic_minimal"] == len(ident["removed_analytic"])
    assert ident["numeric_identified"] + len(ident["weak"]) == ident["n_placement"]
    assert {r["step"] for r in ident["removed_analytic"]} <= {1, 2, 3}
    assert p["accuracy_map"]["rows_total"] == N_ACCURACY
    assert runs["position"].payload["accuracy_map"] is None
    assert runs["position"].payload["per_pose"]["after"]["orientation"] is None


@pytest.mark.parametrize("name", RUNS, ids=RUNS)
def test_run_record_iso9283_by_hand(runs, name):
    """AP of the first repeated pose from the rows themselves: attained = the readings' point,
    commanded = the calibrated model's predicted point (device frame), mean over the visits."""
    run = runs[name]
    iso = run.payload["iso9283"]
    assert iso["available"] and iso["n_poses"] == N_DISTINCT and iso["n_repeated"] == N_REPEATED
    repeated = [q for q in iso["poses"] if q["n"] > 1]
    expected_rows = [
        [k + 1, *range(N_DISTINCT + k * EXTRA_VISITS + 1, N_DISTINCT + (k + 1) * EXTRA_VISITS + 1)]
        for k in range(N_REPEATED)
    ]
    assert [q["rows"] for q in repeated] == expected_rows
    rows = np.array(expected_rows[0]) - 1
    kind = run.result.unknowns.em.measure(run.result.params)
    commanded = np.mean(
        [
            kind.point(run.result.device_M_base * fk.oMplatform)
            for fk in pp.solve_forward_kinematics_batch(run.result.model, run.meas.actuators[rows])
        ],
        axis=0,
    )
    attained = run.meas.values[rows, :3]
    # AP_P: the barycentre's distance from the commanded point; RP_l = mean + 3 sample stds of
    # the distances from the barycentre
    bary = attained.mean(axis=0)
    dist = np.linalg.norm(attained - bary, axis=1)
    # FK solved to the closure tolerance (1e-12) on both sides: sub-nanometre agreement
    assert repeated[0]["ap_p"] == pytest.approx(np.linalg.norm(bary - commanded), abs=1e-10)
    assert repeated[0]["rp_l"] == pytest.approx(dist.mean() + 3 * dist.std(ddof=1), abs=1e-12)
    assert (repeated[0]["ap_abc"][0] is None) == (name == "position")


def test_run_record_subsample(runs, clm):
    run = runs["pose"]
    first = run_record(clm, run.result, run.meas, max_rows=10)
    again = run_record(clm, run.result, run.meas, max_rows=10)
    for block in ("data", "per_pose"):
        b = first[block]
        assert b["subsampled"] and b["rows_total"] == N_ROWS and len(b["rows"]) == 10
        assert b["rows"] == sorted(set(b["rows"])) and 1 <= b["rows"][0]
        assert b["rows"] == again[block]["rows"]  # seeded
    assert len(first["per_pose"]["after"]["position"]) == 10
    assert len(first["data"]["values"]) == 10
    payload = json.loads(to_json({**run.payload, **first}))
    assert f"10 of {N_ROWS} rows shown" in _text(report_html(payload))


@pytest.mark.parametrize("max_rows", [0, -3, 2.5, True], ids=["zero", "negative", "float", "bool"])
def test_run_record_refuses_bad_max_rows(runs, clm, max_rows):
    run = runs["pose"]
    with pytest.raises(InvalidValueError, match=r"max_rows = .* is invalid; expected an integer"):
        run_record(clm, run.result, run.meas, max_rows=max_rows)


# ------------------------------------------------------------------------------------------ page
@pytest.mark.parametrize("name", RUNS, ids=RUNS)
def test_page_parses_strictly_and_is_self_contained(runs, name):
    page = runs[name].page
    # raises on any parse error (an unclosed tag, a stray control character); the library is
    # read in full once (the pose run), each page without it (seconds saved)
    html5lib.HTMLParser(strict=True).parse(page if name == "pose" else _without_library(page))
    assert page.startswith("<!DOCTYPE html>")
    import plotly.offline

    head = plotly.offline.get_plotlyjs()[:400]
    assert page.count(head) == 1  # the library inlined once
    assert len(_without_library(page)) < len(page) // 2
    outside_scripts = re.sub(r"<script\b.*?</script>", "", page, flags=re.S)
    # nothing to fetch: no external script, stylesheet, font, image or link
    assert not re.search(r"\b(src|href)\s*=\s*[\"']?(https?:)?//", outside_scripts)
    assert "<link" not in outside_scripts and "@import" not in outside_scripts
    assert "url(" not in outside_scripts


@pytest.mark.parametrize("name", RUNS, ids=RUNS)
def test_page_holds_the_run_numbers(runs, name):
    run = runs[name]
    text = _text(run.page)
    assert f"{N_ROWS} training poses ({run.meas.kind.name})" in text
    iso = run.payload["iso9283"]
    assert f"{fmt_length(iso['ap_p']['mean'])} / {fmt_length(iso['ap_p']['max'])}" in text
    assert fmt_length(iso["rp_l"]["mean"]) in text
    # a parameter's value, from the in-memory result (not the payload)
    k = int(np.argmax(np.abs(run.result.x)))
    unit = run.result.unknown_units[k]
    assert fmt_si(float(run.result.x[k]), unit) in text
    assert fmt_si(float(run.result.std[k]), unit) in text
    assert run.result.unknown_names[k] in text
    assert "ISO 9283:1998" in text and "RP_l = l̄ + 3 S_l" in text
    assert "commanded pose: the calibrated model's prediction" in text  # the mapping, stated
    for block in ("Provenance", "Identifiability", "Outliers", "Predicted accuracy"):
        assert block in text
    assert " ".join(ARGV) in text


def test_page_escapes_names(runs):
    payload = dict(runs["pose"].payload)
    payload["robot"] = {**payload["robot"], "source": "<script>alert('x')</script>&"}
    page = report_html(payload)
    html5lib.HTMLParser(strict=True).parse(_without_library(page))
    assert "<script>alert" not in page
    assert "<script>alert('x')</script>&" in _text(page)


def test_page_of_an_in_memory_payload_with_nan(runs, clm):
    """NaN (not yet nulled by the JSON writer) prints as a dash, like null."""
    run = runs["position"]
    payload = {
        **cal.cmc_report(run.result, run.meas).to_dict(),
        **run_record(clm, run.result, run.meas),
        "provenance": provenance(ARGV, {}),
    }
    assert np.isnan(payload["training_errors"]["mean_orientation"])
    text = _text(report_html(payload))
    assert "training error, mean / max orientation \N{EN DASH} / \N{EN DASH}" in text


@pytest.mark.parametrize(
    "missing",
    [("iso9283",), ("robot", "per_pose"), ("provenance",)],
    ids=["iso", "robot-per-pose", "provenance"],
)
def test_missing_blocks_are_named(runs, missing):
    payload = {k: v for k, v in runs["pose"].payload.items() if k not in missing}
    with pytest.raises(InvalidValueError, match=rf"without {', '.join(missing)}.*calibrate"):
        report_html(payload)
    assert set(missing) <= set(REQUIRED_KEYS)


def test_a_conventional_report_is_refused(runs):
    with pytest.raises(InvalidValueError, match=r"of model 'conventional'.*--model cmc"):
        report_html({**runs["pose"].payload, "model": "conventional"})
    with pytest.raises(InvalidValueError, match=r"--html = 'with --model conventional'"):
        check_html_supported("conventional")
    check_html_supported("cmc")


def test_missing_plotly_names_the_extra(monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "plotly", None)  # import plotly: ImportError
    with pytest.raises(InvalidValueError, match=r"plotly is not installed.*prru_pin\[report\]"):
        check_html_dependencies()


# --------------------------------------------------------------------------------------- browser
@dataclass(frozen=True)
class Opened:
    requests: list[str]
    console_errors: list[str]
    page_errors: list[str]
    figures: list[dict]
    screenshot: bytes
    figure_screenshot: bytes


_FIGURES_JS = """
() => Array.from(document.querySelectorAll('.js-plotly-plot')).map(gd => ({
    id: gd.id,
    lengths: gd.data.map(t => (t.type === 'heatmap' ? t.z : t.x).length),
    points: gd.querySelectorAll('.scatterlayer .point').length,
    bars: gd.querySelectorAll('.barlayer .point').length,
    images: gd.querySelectorAll('.heatmaplayer image').length,
}))
"""


def _only(url: str, refused: list[str]):
    """A route handler that lets ``url`` through and aborts (and records) every other request
    (playwright passes the handler the route alone: one parameter)."""

    def handler(route):
        if route.request.url == url:
            route.continue_()
        else:
            refused.append(route.request.url)
            route.abort()

    return handler


@pytest.fixture(scope="module")
def opened(runs, tmp_path_factory) -> dict[str, Opened]:
    if not CHROMIUM.is_file():
        pytest.skip(f"no browser: {CHROMIUM} is missing (.ci/run installs Debian's chromium)")
    sync_api = pytest.importorskip(
        "playwright.sync_api", reason="playwright (the [test] extra) is not installed"
    )
    folder = tmp_path_factory.mktemp("pages")
    out = {}
    profile = tempfile.mkdtemp(prefix="chromium-profile-")
    try:
        with sync_api.sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                profile, executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
            )
            for name, run in runs.items():
                path = folder / f"{name}.html"
                path.write_text(run.page, encoding="utf-8")
                url = path.as_uri()
                requests: list[str] = []
                console: list[str] = []
                errors: list[str] = []

                context.route("**/*", _only(url, requests))
                page = context.new_page()
                page.on(
                    "console",
                    lambda m, console=console: (
                        console.append(m.text) if m.type == "error" else None
                    ),
                )
                page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
                page.goto(url, wait_until="load")
                figures = page.evaluate(_FIGURES_JS)
                out[name] = Opened(
                    requests,
                    console,
                    errors,
                    figures,
                    page.screenshot(),
                    page.locator("#fig-errors").screenshot(),
                )
                page.close()
                context.unroute("**/*")
            context.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    return out


@pytest.mark.parametrize("name", RUNS, ids=RUNS)
def test_browser_loads_with_no_request_and_no_error(opened, name):
    o = opened[name]
    assert o.requests == []
    assert o.console_errors == []
    assert o.page_errors == []


@pytest.mark.parametrize("name", RUNS, ids=RUNS)
def test_browser_renders_every_figure_with_the_run_data(opened, runs, name):
    figures = {f["id"]: f for f in opened[name].figures}
    assert tuple(figures) == FIGURES[name]
    n = N_ROWS
    has_o = name == "pose"
    k = len(runs[name].result.x)
    expected = {
        "fig-coverage": [n] * 3,
        "fig-errors": [n] * (4 if has_o else 2),
        "fig-histogram": [n, n],
        "fig-workspace-error": [n] * 3,
        "fig-correlation": [k],
        "fig-accuracy": [N_ACCURACY] * 3,
        "fig-iso9283": [N_DISTINCT, N_REPEATED],
    }
    for fid, f in figures.items():
        assert f["lengths"] == expected[fid], fid
    # drawn, not only declared: one SVG marker per scatter point, one bar per AP and RP value,
    # the heat map's image, histogram bins
    for fid in ("fig-coverage", "fig-errors", "fig-workspace-error", "fig-accuracy"):
        if fid in figures:
            assert figures[fid]["points"] == sum(expected[fid]), fid
    assert figures["fig-iso9283"]["bars"] == N_DISTINCT + N_REPEATED
    assert figures["fig-histogram"]["bars"] >= 2
    assert figures["fig-correlation"]["images"] == 1


@pytest.mark.parametrize("name", RUNS, ids=RUNS)
def test_browser_screenshot_is_not_blank(opened, name):
    from PIL import Image

    for png in (opened[name].screenshot, opened[name].figure_screenshot):
        pixels = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)
        assert pixels.std() > MIN_PIXEL_STD


def test_exports_of_the_run_are_listed(runs):
    none = runs["pose"].page
    assert "none in this run" in none
    check = {
        "kind": "xacro-yaml",
        "path": "/out/prru_calibrated.yaml",
        "poses": 20,
        "max_position_m": 2.5e-16,
        "max_orientation_rad": 1.0e-15,
        "reloaded_by": "xacro",
        "notes": ["xacro prru.urdf.xacro calibration:=prru_calibrated.yaml"],
    }
    page = report_html({**runs["pose"].payload, "exports": [check]})
    section = page.split('<section id="exports">')[1].split("</section>")[0]
    assert "/out/prru_calibrated.yaml" in section and "calibration:=prru_calibrated.yaml" in section
    assert "none in this run" not in section
