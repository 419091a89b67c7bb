"""What every scenario's plots share: a headless pyplot and writing a figure without leaving it open."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: runs write PNG files, nothing is shown

import matplotlib.pyplot as plt  # noqa: E402

#: resolution of every PNG we write [dots per inch]
DPI = 110


def save_figure(fig, out_path: Path) -> Path:
    """Write ``fig`` as ``out_path`` (creating its folder) and close it, also when writing fails."""
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out_path, dpi=DPI)
    finally:
        plt.close(fig)
    return out_path
