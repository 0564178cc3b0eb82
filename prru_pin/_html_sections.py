"""The HTML report's sections, one function per section of the report JSON, and their order
(:data:`SECTIONS`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from ._html_figures import FIGURE_HEIGHT, Figures, plotly_go, projections, subplots, um
from ._html_format import (
    DASH,
    esc,
    fmt_angle,
    fmt_length,
    fmt_number,
    fmt_si,
    html_table,
    num,
    pairs,
    para,
)


def _provenance(p: Mapping[str, Any]) -> str:
    prov = p["provenance"]
    deps = {**prov.get("dependencies", {}), **prov.get("optional", {})}
    rows = [
        ("command", prov.get("command", "")),
        ("date (UTC)", prov.get("date", "")),
        ("package", f"{prov['package']['name']} {prov['package']['version']}"),
        ("Python", prov.get("python", "")),
        ("platform", prov.get("platform", "")),
        ("dependencies", ", ".join(f"{k} {v or 'not installed'}" for k, v in deps.items())),
    ]
    if p.get("urdf_out"):
        rows.append(("calibrated URDF written", p["urdf_out"]))
    inputs = prov.get("inputs", {})
    out = pairs(rows)
    if inputs:
        out += "<h3>Input files</h3>\n" + html_table(
            ("role", "path", "bytes", "sha256"),
            [(r, f["path"], f["bytes"], f["sha256"]) for r, f in inputs.items()],
            numeric=2,
        )
    return out


def _robot(p: Mapping[str, Any]) -> str:
    r = p["robot"]
    rows = [
        ("source", r["source"]),
        ("measured frame", r["measured_frame"]),
        ("measurement", r["measure"]),
        ("reflector (measured frame)", DASH if r["reflector"] is None else r["reflector"]),
        ("actuated joints", ", ".join(f"{a['name']} ({a['kind']})" for a in r["actuated_joints"])),
        ("passive joints", f"{len(r['passive_joints'])}: {', '.join(r['passive_joints'])}"),
        ("error-model parameters", r["n_parameters"]),
    ]
    out = pairs(rows)
    out += "<h3>Loop closures</h3>\n"
    out += (
        html_table(
            ("closure", "type", "frame a", "frame b"),
            [(c["name"], c["type"], c["frame_a"], c["frame_b"]) for c in r["closures"]],
            numeric=4,
        )
        if r["closures"]
        else para("none (a serial robot)")
    )
    if r["held_joints"]:
        out += "<h3>Joints held fixed</h3>\n" + html_table(
            ("joint", "value", "why"),
            [(h["joint"], fmt_number(h["value"], 6), h["reason"]) for h in r["held_joints"]],
        )
    return out


def _subsample_note(block: Mapping[str, Any]) -> str:
    if not block.get("subsampled"):
        return ""
    return para(
        f"{len(block['rows'])} of {block['rows_total']} rows shown: a subsample drawn with seed "
        f"{block['subsample_seed']} (the figures and tables below are of these rows)",
        "warn",
    )


def _data(p: Mapping[str, Any], figs: Figures) -> str:
    d = p["data"]
    cols = ", ".join(f"{c} [{u}]" for c, u in zip(d["columns"], d["units"], strict=True))
    acts = ", ".join(
        f"{j} [{u}]" for j, u in zip(d["actuated_joints"], d["actuator_units"], strict=True)
    )
    rows = [
        ("source", d["source"]),
        ("rows (training poses)", d["rows_total"]),
        ("measurement", d["measure"]),
        ("columns", cols),
        ("actuators", acts),
    ]
    if d["held_joints"]:
        rows.append(("joints held", ", ".join(f"{j} = {v:g}" for j, v in d["held_joints"].items())))
    labels = [f"row {r}" for r in d["rows"]]
    out = pairs(rows) + _subsample_note(d)
    out += projections(
        figs,
        "coverage",
        d["locations"],
        labels,
        None,
        "",
        f"Workspace coverage: {d['locations_are']}, one marker per row, in three projections.",
    )
    header = [
        "row",
        *(f"{j} [{u}]" for j, u in zip(d["actuated_joints"], d["actuator_units"], strict=True)),
    ]
    header += [f"{c} [{u}]" for c, u in zip(d["columns"], d["units"], strict=True)]
    table = html_table(
        header,
        (
            [r, *(f"{a:.9g}" for a in act), *(f"{v:.9g}" for v in val)]
            for r, act, val in zip(d["rows"], d["actuators"], d["values"], strict=True)
        ),
    )
    return (
        out + f"<details><summary>The data ({len(d['rows'])} rows)</summary>\n{table}</details>\n"
    )


def _identifiability(p: Mapping[str, Any]) -> str:
    i = p["identifiability"]
    n_removed = len(i["removed_analytic"])
    rows = [
        ("error-model parameters", i["n_parameters"]),
        ("analytic minimal set (base frame included)", i["analytic_minimal"]),
        ("removed by the derivation", n_removed),
        ("handed to the device registration", len(i["removed_for_device_frame"])),
        ("held at nominal (not identified at the start)", len(i["held_at_nominal"])),
        ("unknown set (level)", f"{i['level']}: {i['level_from']}"),
        (
            "unknowns fitted",
            f"{i['n_unknowns']} ({i['n_placement']} placement + {i['n_device']} device frame)",
        ),
        ("numerically identified placement directions", i["numeric_identified"]),
        ("weak directions held near the prior", len(i["weak"])),
        ("effective unknowns (trace of the hat matrix)", fmt_number(i["effective_unknowns"])),
        ("condition number", fmt_number(i["condition_number"])),
    ]
    out = pairs(rows) + para(i["rule"])
    removed = [*i["removed_analytic"], *i["removed_for_device_frame"]]
    out += (
        f"<details><summary>The {len(removed)} removed directions, with the step that removed "
        "each</summary>\n"
        + html_table(
            ("parameter", "step", "step", "by", "reason"),
            [
                (r["name"], r["step"], r["step_description"], r["joint"], r["reason"])
                for r in removed
            ],
            numeric=1,
        )
        + "</details>\n"
    )
    if i["held_at_nominal"]:
        out += para("held at nominal: " + ", ".join(i["held_at_nominal"]))
    if i["weak"]:
        out += "<h3>Weak directions (held near the prior)</h3>\n" + html_table(
            ("direction (prior units)", "posterior std / prior std"),
            [(w["direction"], fmt_number(w["std_relative_to_prior"], 3)) for w in i["weak"]],
        )
    return out


def _fit(p: Mapping[str, Any]) -> str:
    fit, det = p["fit"], p["details"]
    check = det.get("noise_check") or {}
    noise = det.get("noise_estimate") or {}
    given = det.get("noise_given") or {}
    rows = [
        ("model", p["model"]),
        ("training rows", p["poses"]),
        ("unknowns", len(p["parameters"])),
        ("solver / loss", f"{det.get('solver', DASH)} / {det.get('loss', DASH)}"),
        ("converged", f"{fit['converged']}: {fit['message']}"),
        ("iterations (Jacobians) / residual evaluations", f"{fit['iterations']} / {fit['nfev']}"),
        (
            "cost (0.5 chi-square) start → end",
            f"{fmt_number(fit['cost_initial'])} → {fmt_number(fit['cost_final'])}",
        ),
        ("wall time", f"{fmt_number(fit['seconds'], 3)} s"),
        ("noise estimate, position", fmt_length(noise.get("m"))),
        ("noise estimate, orientation", fmt_angle(noise.get("rad"))),
        (
            "noise given",
            ", ".join(
                f"{u}: {'estimated' if v is None else fmt_si(v, u)}" for u, v in given.items()
            )
            or DASH,
        ),
        ("noise fits (rounds)", det.get("noise_rounds", DASH)),
        ("reduced chi-square", fmt_number(check.get("reduced_chi_square"))),
        ("degrees of freedom", fmt_number(check.get("dof"))),
        ("noise plausible", check.get("plausible", DASH)),
        ("MAP fit (prior used)", det.get("map_fit", DASH)),
        ("condition number", fmt_number(p.get("condition_number"))),
        ("observability index O1", fmt_number(p.get("observability_index"))),
    ]
    tr = p["training_errors"]
    rows += [
        (
            "training error, mean / max position",
            f"{fmt_length(tr['mean_position'])} / {fmt_length(tr['max_position'])}",
        ),
        (
            "training error, mean / max orientation",
            f"{fmt_angle(tr['mean_orientation'])} / {fmt_angle(tr['max_orientation'])}",
        ),
    ]
    out = pairs(rows)
    for w in det.get("warnings") or []:
        out += para(f"warning: {w}", "warn")
    sel = det.get("model_selection")
    out += "<h3>Model size</h3>\n"
    if sel:
        out += html_table(
            (
                "candidate",
                "unknowns",
                "effective",
                "train RMS position",
                "CV RMS position",
                "CV RMS orientation",
                "CV score",
                "kept",
                "why",
            ),
            [
                (
                    r["label"],
                    r["unknowns"],
                    fmt_number(r["effective_unknowns"]),
                    fmt_length(r["training_rms_position"]),
                    fmt_length(r["cv_rms_position"]),
                    fmt_angle(r["cv_rms_orientation"]),
                    fmt_number(r["score"]),
                    "yes" if r["chosen"] else "",
                    r["why"],
                )
                for r in sel["table"]
            ],
        ) + para(f"{sel['folds']} folds, seed {sel['seed']}; rule: {sel['rule']}")
    else:
        out += para("the level was given (calibrate --level): no model-size table")
    return out


def _errors(p: Mapping[str, Any], figs: Figures) -> str:
    pp, d = p["per_pose"], p["data"]
    before, after = pp["before"], pp["after"]
    rows = pp["rows"]
    go = plotly_go()
    has_o = before["orientation"] is not None and after["orientation"] is not None
    fig = subplots(rows=2 if has_o else 1, cols=1, shared_xaxes=True)
    for name, block, color in (("before", before, "#d62728"), ("after", after, "#1f77b4")):
        fig.add_trace(
            go.Scatter(
                x=rows,
                y=um(block["position"]),
                mode="markers+lines",
                name=f"{name}: position",
                line={"color": color, "width": 1},
            ),
            row=1,
            col=1,
        )
        if has_o:
            fig.add_trace(
                go.Scatter(
                    x=rows,
                    y=um(block["orientation"]),
                    mode="markers+lines",
                    name=f"{name}: orientation",
                    line={"color": color, "width": 1, "dash": "dot"},
                ),
                row=2,
                col=1,
            )
    fig.update_yaxes(type="log", title_text="position error [µm]", row=1, col=1)
    if has_o:
        fig.update_yaxes(type="log", title_text="orientation error [µrad]", row=2, col=1)
    fig.update_xaxes(title_text="data row", row=2 if has_o else 1, col=1)
    out = _subsample_note(pp)
    out += para(f"before: {before['model']}; after: {after['model']}.")
    out += figs.html("errors", fig, "Per-pose error before and after calibration (log scale).")
    hist = go.Figure()
    for name, block, color in (("before", before, "#d62728"), ("after", after, "#1f77b4")):
        hist.add_trace(
            go.Histogram(x=um(block["position"]), name=name, opacity=0.6, marker={"color": color})
        )
    hist.update_layout(barmode="overlay", xaxis_title="position error [µm]", yaxis_title="rows")
    out += figs.html("histogram", hist, "Histogram of the per-pose position errors.")
    out += projections(
        figs,
        "workspace-error",
        d["locations"],
        [f"row {r}: {fmt_length(e)}" for r, e in zip(rows, after["position"], strict=True)],
        um(after["position"]),
        "µm",
        "The calibrated model's position error over the workspace (colour: error [µm]).",
    )
    stats = [
        (
            name,
            fmt_length(b["summary"]["mean_position"]),
            fmt_length(b["summary"]["max_position"]),
            fmt_angle(b["summary"]["mean_orientation"]),
            fmt_angle(b["summary"]["max_orientation"]),
        )
        for name, b in (("before", before), ("after", after))
    ]
    out += html_table(
        ("model", "mean position", "max position", "mean orientation", "max orientation"), stats
    )
    header = ["row", "before: position", "after: position"]
    if has_o:
        header += ["before: orientation", "after: orientation"]
    markers = after["points"] or {}
    header += [f"after: {m}" for m in markers]
    table_rows = []
    for k, r in enumerate(rows):
        cells: list[object] = [
            r,
            fmt_length(before["position"][k]),
            fmt_length(after["position"][k]),
        ]
        if has_o:
            cells += [fmt_angle(before["orientation"][k]), fmt_angle(after["orientation"][k])]
        cells += [fmt_length(v[k]) for v in markers.values()]
        table_rows.append(cells)
    return out + (
        f"<details><summary>Per-pose errors ({len(rows)} rows)</summary>\n"
        + html_table(header, table_rows)
        + "</details>\n"
    )


def _parameters(p: Mapping[str, Any], figs: Figures) -> str:
    out = html_table(
        ("parameter", "value", "std", "unit"),
        [
            (q["name"], fmt_si(q["value"], q["unit"]), fmt_si(q["std"], q["unit"]), q["unit"])
            for q in p["parameters"]
        ],
        numeric=1,
    )
    c = p["correlation"]
    go = plotly_go()
    heat = go.Figure(
        go.Heatmap(
            z=c["matrix"],
            x=c["names"],
            y=c["names"],
            zmin=-1,
            zmax=1,
            colorscale="RdBu",
            reversescale=True,
            colorbar={"title": {"text": "r"}},
        )
    )
    heat.update_layout(
        yaxis={"autorange": "reversed"}, height=max(FIGURE_HEIGHT, 12 * len(c["names"]))
    )
    out += figs.html("correlation", heat, f"Correlation of the unknowns: {c['source']}.")
    out += "<h3>Largest correlations</h3>\n" + html_table(
        ("parameter", "parameter", "r"),
        [(x["a"], x["b"], f"{x['r']:+.4f}") for x in c["largest"]],
        numeric=2,
    )
    return out


def _outliers(p: Mapping[str, Any]) -> str:
    rows = p["details"].get("outliers") or []
    if not rows:
        return para("no training row beyond the outlier threshold")
    return html_table(
        ("row", "largest normalised residual [noise stds]"),
        [(o["row"], fmt_number(o["normalised_residual"])) for o in rows],
    )


def _accuracy(p: Mapping[str, Any], figs: Figures) -> str:
    a = p["accuracy_map"]
    if a is None:
        return para("not computed: calibrate with --accuracy-poses N to predict it")
    s = a["summary"]
    out = pairs(
        [
            ("configurations", a["rows_total"]),
            (
                "point std, mean / median / max",
                " / ".join(fmt_length(s[k]) for k in ("mean_point", "median_point", "max_point")),
            ),
            (
                "frame origin std, mean / max",
                f"{fmt_length(s['mean_position'])} / {fmt_length(s['max_position'])}",
            ),
            (
                "orientation std, mean / max",
                f"{fmt_angle(s['mean_orientation'])} / {fmt_angle(s['max_orientation'])}",
            ),
        ]
    ) + _subsample_note(a)
    point = a["point"] if all(num(v) is not None for v in a["point"]) else a["position"]
    return out + projections(
        figs,
        "accuracy",
        a["location"],
        [f"{fmt_length(v)}" for v in point],
        um(point),
        "std [µm]",
        "Predicted position std of the calibrated model (first order, from the fit's covariance) "
        "over the workspace sample (colour: std [µm]).",
    )


def _iso(p: Mapping[str, Any], figs: Figures) -> str:
    iso = p["iso9283"]
    defs = iso["definitions"]
    out = (
        "<p>"
        + esc(defs["standard"])
        + ".</p>\n<ul>\n"
        + "".join(
            f"<li>{esc(defs[k])}</li>\n" for k in ("AP_P", "AP_abc", "RP_l", "RP_abc", "cycles")
        )
        + "</ul>\n"
        + para("In calibration terms: " + iso["mapping"] + ".")
    )
    if not iso["available"]:
        return out + para(f"not available: {iso['why']}", "warn")
    rp = iso["rp_l"]
    out += pairs(
        [
            ("commanded poses", iso["n_poses"]),
            ("poses repeated (RP computed)", iso["n_repeated"]),
            (
                "AP_P mean / max",
                f"{fmt_length(iso['ap_p']['mean'])} / {fmt_length(iso['ap_p']['max'])}",
            ),
            (
                "RP_l mean / max",
                f"{DASH} (no pose repeats)"
                if rp is None
                else f"{fmt_length(rp['mean'])} / {fmt_length(rp['max'])}",
            ),
        ]
    )
    go = plotly_go()
    poses = iso["poses"]
    labels = [f"pose {k + 1}" for k in range(len(poses))]
    fig = go.Figure(go.Bar(x=labels, y=um([q["ap_p"] for q in poses]), name="AP_P"))
    repeated = [(lab, q) for lab, q in zip(labels, poses, strict=True) if q["n"] >= 2]
    if repeated:
        fig.add_trace(
            go.Bar(
                x=[lab for lab, _ in repeated], y=um([q["rp_l"] for _, q in repeated]), name="RP_l"
            )
        )
    fig.update_layout(yaxis_title="[µm]", barmode="group")
    out += figs.html("iso9283", fig, "ISO 9283 AP_P per commanded pose, and RP_l where it repeats.")
    header = ["pose", "rows", "n", "AP_P", "AP_x", "AP_y", "AP_z", "RP_l"]
    if iso["orientation"]:
        header += ["AP_a", "AP_b", "AP_c", "RP_a", "RP_b", "RP_c"]
    rows = []
    for lab, q in zip(labels, poses, strict=True):
        cells: list[object] = [lab, ", ".join(map(str, q["rows"])), q["n"], fmt_length(q["ap_p"])]
        cells += [fmt_length(v) for v in q["ap_xyz"]] + [fmt_length(q["rp_l"])]
        if iso["orientation"]:
            cells += [fmt_angle(v) for v in q["ap_abc"]]
            cells += [DASH if num(v) is None else "±" + fmt_angle(v) for v in q["rp_abc"]]
        rows.append(cells)
    return out + (
        f"<details><summary>Per commanded pose ({len(poses)})</summary>\n"
        + html_table(header, rows, numeric=2)
        + "</details>\n"
    )


def _exports(p: Mapping[str, Any]) -> str:
    rows = p.get("exports") or []
    if not rows:
        return para(
            "none in this run: calibrate --export KIND=PATH, or prru-pin export REPORT.json --as "
            "KIND --out PATH (each reloaded and compared with the calibrated model)"
        )
    return html_table(
        (
            "kind",
            "file",
            "poses compared",
            "largest position difference",
            "largest orientation difference",
            "reloaded by",
        ),
        [
            (
                r["kind"],
                r["path"],
                r["poses"],
                fmt_si(r["max_position_m"], "m"),
                fmt_si(r["max_orientation_rad"], "rad"),
                r["reloaded_by"],
            )
            for r in rows
        ],
        numeric=2,
    ) + "".join(para(note) for r in rows for note in r.get("notes", []))


#: The page's sections in order: id, heading, the function writing it, whether it takes the
#: :class:`Figures`.
SECTIONS: tuple[tuple[str, str, Callable[..., str], bool], ...] = (
    ("provenance", "Provenance", _provenance, False),
    ("robot", "Robot", _robot, False),
    ("data", "Data", _data, True),
    ("identifiability", "Identifiability", _identifiability, False),
    ("fit", "Fit", _fit, False),
    ("errors", "Per-pose errors before and after", _errors, True),
    ("parameters", "Parameters and correlations", _parameters, True),
    ("outliers", "Outliers", _outliers, False),
    ("accuracy", "Predicted accuracy", _accuracy, True),
    ("iso9283", "ISO 9283 pose accuracy and repeatability", _iso, True),
    ("exports", "Exports (reloaded and compared)", _exports, False),
)
