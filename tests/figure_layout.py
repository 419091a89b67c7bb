"""The layout of a figure as drawn: what the fixed margins of our figures (coopfmu.plotting.place_panels) must keep."""
from __future__ import annotations

from matplotlib.backends.backend_agg import FigureCanvasAgg

from coopfmu.plotting import DPI


def _overlaps(a, b, tolerance_px: float = 1.0) -> bool:
    """Whether boxes ``a`` and ``b`` [px] share more than a ``tolerance_px`` wide strip."""
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tolerance_px) and (min(a.y1, b.y1) - max(a.y0, b.y0) > tolerance_px)


def assert_laid_out(fig, name: str) -> None:
    """No panel's drawn texts (tick labels, axis labels, title, legend, annotations) nor the figure's title leave
    ``fig``, and none of a panel's texts run into another panel's plotting area or into the figure's title.

    ``fig`` may be saved and closed: it is drawn again, at the resolution of the saved PNGs, on a canvas of its own.
    """
    fig.set_dpi(DPI)
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    page = fig.bbox
    boxes = [ax.get_tightbbox(renderer) for ax in fig.axes]  # only what is drawn: ticks inside the limits
    named = [(f"panel {k} ({ax.get_title()!r})", box) for k, (ax, box) in enumerate(zip(fig.axes, boxes))]
    suptitle = fig._suptitle.get_window_extent(renderer) if fig._suptitle is not None else None
    if suptitle is not None:
        named.append(("the figure's title", suptitle))
    for what, box in named:
        assert box.x0 >= page.x0 - 1 and box.x1 <= page.x1 + 1 and box.y0 >= page.y0 - 1 \
            and box.y1 <= page.y1 + 1, f"{name}: {what} at {box} leaves the figure {page}"
    for k, decorated in enumerate(boxes):
        for n, other in enumerate(fig.axes):
            assert n == k or not _overlaps(decorated, other.bbox), \
                f"{name}: the texts of panel {k} ({decorated}) run into panel {n} ({other.bbox.extents})"
        assert suptitle is None or not _overlaps(decorated, suptitle), \
            f"{name}: panel {k} runs into the figure's title"
