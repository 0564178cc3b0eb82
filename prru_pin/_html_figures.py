"""The HTML report's figures: plotly fragments with stable ids, and device-frame point
projections (plotly, the [report] extra, imported on first use)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ._html_format import esc, num

#: Height of each figure [CSS px].
FIGURE_HEIGHT = 440


class Figures:
    """The page's figures: each a plotly fragment (library not included) with a stable id."""

    def __init__(self) -> None:
        import plotly.io as pio  # type: ignore[import-untyped]  # the [report] extra

        self._pio = pio
        self.ids: list[str] = []

    def html(self, name: str, fig: Any, caption: str) -> str:
        div_id = f"fig-{name}"
        self.ids.append(div_id)
        fig.update_layout(template="plotly_white", margin={"l": 60, "r": 20, "t": 50, "b": 50})
        body = self._pio.to_html(
            fig,
            full_html=False,
            include_plotlyjs=False,
            div_id=div_id,
            default_height=f"{FIGURE_HEIGHT}px",
            default_width="100%",
            config={"displaylogo": False, "responsive": True},
        )
        cap = f'<figcaption class="note">{esc(caption)}</figcaption>'
        return f'<figure class="figure">{body}{cap}</figure>\n'


def plotly_go() -> Any:
    import plotly.graph_objects as go  # type: ignore[import-untyped]  # the [report] extra

    return go


def subplots(**kwargs: Any) -> Any:
    from plotly.subplots import make_subplots  # type: ignore[import-untyped]  # [report] extra

    return make_subplots(**kwargs)


def um(values: Sequence[object]) -> list[float | None]:
    """[m] -> [µm] (None kept: plotly leaves a gap)."""
    return [None if (v := num(x)) is None else v * 1e6 for x in values]


PROJECTIONS = ((0, 1, "x", "y"), (0, 2, "x", "z"), (1, 2, "y", "z"))


def projections(
    figs: Figures,
    name: str,
    points: Sequence[Sequence[float]],
    labels: Sequence[str],
    color: Sequence[object] | None,
    color_title: str,
    caption: str,
) -> str:
    """Three 2-D projections (x-y, x-z, y-z) of device-frame points [m], one trace each, coloured
    by ``color`` when given."""
    go = plotly_go()
    fig = subplots(rows=1, cols=3, subplot_titles=[f"{a}-{b}" for _, _, a, b in PROJECTIONS])
    for k, (i, j, a, b) in enumerate(PROJECTIONS, start=1):
        marker: dict[str, Any] = {"size": 6}
        if color is not None:
            marker.update(
                color=list(color),
                colorscale="Viridis",
                showscale=k == 3,
                colorbar={"title": {"text": color_title}},
            )
        fig.add_trace(
            go.Scatter(
                x=[p[i] for p in points],
                y=[p[j] for p in points],
                mode="markers",
                marker=marker,
                text=list(labels),
                name=f"{a}-{b}",
                showlegend=False,
            ),
            row=1,
            col=k,
        )
        fig.update_xaxes(title_text=f"{a} [m]", row=1, col=k)
        fig.update_yaxes(title_text=f"{b} [m]", row=1, col=k)
    return figs.html(name, fig, caption)
