"""Formatting for the HTML report: values with their units, dashes for missing ones, escaped
HTML tables and paragraphs (no plotly)."""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence

#: What a missing (NaN, null) value prints as.
DASH = "\N{EN DASH}"


def num(value: object) -> float | None:
    """A finite float, or None (NaN, inf, null, not a number)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def fmt_length(value: object) -> str:
    """A length [m] in µm, or in mm from 1 mm on; a dash when not finite."""
    v = num(value)
    if v is None:
        return DASH
    return f"{v * 1e3:.4f} mm" if abs(v) >= 1e-3 else f"{v * 1e6:.3f} µm"


def fmt_angle(value: object) -> str:
    """An angle [rad] in µrad, or in mrad from 1 mrad on; a dash when not finite."""
    v = num(value)
    if v is None:
        return DASH
    return f"{v * 1e3:.4f} mrad" if abs(v) >= 1e-3 else f"{v * 1e6:.3f} µrad"


def fmt_si(value: object, unit: str) -> str:
    """A value in its SI unit (``"m"``, ``"rad"``) as :func:`fmt_length` or :func:`fmt_angle`,
    else with 6 significant digits and the unit."""
    if unit == "m":
        return fmt_length(value)
    if unit == "rad":
        return fmt_angle(value)
    v = num(value)
    return DASH if v is None else f"{v:.6g} {unit}".rstrip()


def fmt_number(value: object, digits: int = 4) -> str:
    """A plain number with ``digits`` significant digits; a dash when not finite."""
    v = num(value)
    return DASH if v is None else f"{v:.{digits}g}"


def esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def html_table(
    header: Sequence[str] | None, rows: Iterable[Sequence[object]], numeric: int = 1
) -> str:
    """An HTML table (no header row for None); columns from ``numeric`` on are right-aligned
    (numbers)."""
    head = (
        ""
        if header is None
        else "<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr></thead>"
    )
    body = "".join(
        "<tr>"
        + "".join(
            f'<td class="n">{esc(c)}</td>' if k >= numeric else f"<td>{esc(c)}</td>"
            for k, c in enumerate(row)
        )
        + "</tr>\n"
        for row in rows
    )
    return f"<table>{head}<tbody>\n{body}</tbody></table>\n"


def pairs(rows: Iterable[tuple[str, object]]) -> str:
    """A two-column table of labels (as header cells) and values."""
    body = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>\n" for k, v in rows)
    return f"<table><tbody>\n{body}</tbody></table>\n"


def para(text: str, cls: str = "note") -> str:
    return f'<p class="{cls}">{esc(text)}</p>\n'
