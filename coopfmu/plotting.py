"""What every scenario's plots share: a headless pyplot, fixed panel margins and writing a figure without leaving
it open."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: runs write PNG files, nothing is shown

import matplotlib.pyplot as plt  # noqa: E402

#: resolution of every PNG we write [dots per inch]
DPI = 110


def place_panels(fig, *, left_in: float, right_in: float, top_in: float, bottom_in: float,
                 wgap_in: float = 0.0, hgap_in: float = 0.0) -> None:
    """Put the subplot grid of ``fig`` at fixed margins from the figure's edges and fixed gaps between its panels
    [inches], instead of ``fig.tight_layout()``.

    tight_layout measures every text of the figure (a whole draw without pixels) before the save draws it again:
    a third of a circle run's plotting time. A figure's margins are chosen once for its labels, with room for tick
    labels a few characters longer than a run's; tests/test_plots.py checks that no text of a figure leaves it or
    runs into another panel.
    """
    width_in, height_in = fig.get_size_inches()
    rows, cols = fig.axes[0].get_subplotspec().get_gridspec().get_geometry()
    left, right = left_in / width_in, 1.0 - right_in / width_in
    bottom, top = bottom_in / height_in, 1.0 - top_in / height_in
    # matplotlib's gaps are fractions of the mean panel width (height)
    panel_w_in = (width_in * (right - left) - (cols - 1) * wgap_in) / cols
    panel_h_in = (height_in * (top - bottom) - (rows - 1) * hgap_in) / rows
    fig.subplots_adjust(left=left, right=right, bottom=bottom, top=top,
                        wspace=wgap_in / panel_w_in, hspace=hgap_in / panel_h_in)


def save_figure(fig, out_path: Path) -> Path:
    """Write ``fig`` as ``out_path`` (creating its folder) and close it, also when writing fails."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out_path, dpi=DPI)
    finally:
        plt.close(fig)
    return out_path
