"""The self-contained HTML report of a calibration run, from its report JSON alone.

:func:`report_html` reads the dictionary ``calibrate --report`` writes (the
:meth:`prru_pin.calibration.CalibrationReport.to_dict` keys, the blocks of
:func:`prru_pin.calibration.report.run_record` and ``provenance``) and returns one HTML5 page:
no model, no Pinocchio, no network. Plotly's library is inlined once in the page's head; each
figure is a ``plotly.io.to_html`` fragment that draws from that copy. Figures use SVG traces only
(no WebGL: a browser without a GPU renders them too). Values may be NaN or None (JSON's null):
both print as a dash.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

# FIGURE_HEIGHT and the fmt_ functions are re-exported: part of this module's API (__all__).
from ._html_figures import FIGURE_HEIGHT, Figures
from ._html_format import esc, fmt_angle, fmt_length, fmt_number, fmt_si, para
from ._html_sections import SECTIONS
from .exceptions import InvalidValueError

#: The top-level keys the page reads, and the command that writes them.
REQUIRED_KEYS = (
    "model",
    "measure",
    "poses",
    "parameters",
    "fit",
    "details",
    "training_errors",
    "device_frame",
    "provenance",
    "robot",
    "data",
    "per_pose",
    "correlation",
    "iso9283",
    "identifiability",
    "accuracy_map",
)
_WRITER = "prru-pin calibrate ... --report REPORT.json (prru_pin 0.1 or later, --model cmc)"
#: Control characters the HTML syntax forbids in a page; plotly.js holds two, inside JavaScript
#: string literals, where the escape ``\xNN`` means the same character.
_CONTROL = re.compile("[\x00-\x08\x0b\x0e-\x1f\x7f-\x9f]")
_CSS = """
body { font-family: system-ui, sans-serif; margin: 0; color: #1d2430; background: #fff; }
main { max-width: 1100px; margin: 0 auto; padding: 1em 2em 4em; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccd; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: .9em; }
th, td { border: 1px solid #ccd; padding: .25em .6em; text-align: left; vertical-align: top; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
th { background: #eef1f6; }
.note { color: #4a5466; font-size: .9em; }
.warn { color: #8a3b00; }
nav ol { columns: 2; }
details > summary { cursor: pointer; margin: .5em 0; }
.figure { margin: 1em 0; border: 1px solid #e3e6ee; }
"""


def check_html_dependencies() -> None:
    """Refuse early, before a fit, when the report's plotting library is missing.

    Raises:
        InvalidValueError: plotly is not installed (the ``prru_pin[report]`` extra).
    """
    try:
        import plotly  # type: ignore[import-untyped]  # noqa: F401  # the [report] extra
    except ImportError as exc:
        raise InvalidValueError(
            "--html",
            "plotly is not installed",
            "the report extra: pip install 'prru_pin[report]'",
        ) from exc


def _inline_js(source: str) -> str:
    """JavaScript source safe to inline: control characters written as ``\\xNN`` escapes."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", source)


def missing_keys(payload: Mapping[str, object]) -> tuple[str, ...]:
    """The :data:`REQUIRED_KEYS` a payload lacks."""
    return tuple(k for k in REQUIRED_KEYS if k not in payload)


def report_html(payload: Mapping[str, object]) -> str:
    """The report of a run as one self-contained HTML5 page (plotly.js inlined once, no request).

    Args:
        payload: the report JSON as a dictionary (``calibrate --report``, read back or built in
            memory; NaN or None for missing values).

    Returns:
        The page's text.

    Raises:
        InvalidValueError: plotly is missing (the ``[report]`` extra); the payload lacks blocks
            (an older report: the message names them and the command that writes them), or is
            not of a CMC fit.
    """
    check_html_dependencies()
    if not isinstance(payload, Mapping):
        raise InvalidValueError("report", type(payload).__name__, "a report JSON object")
    missing = missing_keys(payload)
    if missing:
        raise InvalidValueError(
            "report", f"without {', '.join(missing)}", f"a report written by {_WRITER}"
        )
    if payload["model"] != "cmc":
        raise InvalidValueError(
            "report", f"of model {payload['model']!r}", "a CMC fit (--model cmc)"
        )
    import plotly.offline  # type: ignore[import-untyped]  # the [report] extra

    figs = Figures()
    robot = payload["robot"]
    title = f"Calibration report: {robot['source']}"  # type: ignore[index]
    body = []
    for key, heading, section, with_figures in SECTIONS:
        content = section(payload, figs) if with_figures else section(payload)
        body.append(f'<section id="{key}">\n<h2>{esc(heading)}</h2>\n{content}</section>\n')
    nav = "".join(f'<li><a href="#{k}">{esc(h)}</a></li>' for k, h, _, _ in SECTIONS)
    summary = para(
        f"{payload['poses']} training poses ({payload['measure']}), {len(payload['parameters'])} "  # type: ignore[arg-type]
        f"unknowns; written by prru_pin {payload['provenance']['package']['version']} on "  # type: ignore[index]
        f"{payload['provenance']['date']}."  # type: ignore[index]
    )
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{esc(title)}</title>\n<style>{_CSS}</style>\n"
        f'<script type="text/javascript">{_inline_js(plotly.offline.get_plotlyjs())}</script>\n'
        f"</head>\n<body>\n<main>\n<h1>{esc(title)}</h1>\n{summary}"
        f"<nav><ol>{nav}</ol></nav>\n{''.join(body)}</main>\n</body>\n</html>\n"
    )


__all__ = [
    "FIGURE_HEIGHT",
    "REQUIRED_KEYS",
    "check_html_dependencies",
    "fmt_angle",
    "fmt_length",
    "fmt_number",
    "fmt_si",
    "missing_keys",
    "report_html",
]
