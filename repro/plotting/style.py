"""One plotting style for every figure: Agg backend, rcParams, paper sizes, UAV colours, atomic save.

Importing this module forces the non-interactive Agg backend (figures are files, never windows),
so it must be imported before ``matplotlib.pyplot`` anywhere in :mod:`repro.plotting`.

Sizes are in paper units (IEEE two-column): a single column is 3.5 in wide, a double column
7.16 in. PNGs are written at 200 dpi; PDFs are vector with TrueType fonts and no creation date,
so re-drawing unchanged data gives identical PDF bytes.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

from repro.io.atomic import atomic_path

matplotlib.use("Agg")  # before pyplot: no display, same output on every machine

import matplotlib.pyplot as plt  # noqa: E402

__all__ = [
    "SINGLE_COLUMN_IN",
    "DOUBLE_COLUMN_IN",
    "PNG_DPI",
    "RC",
    "SHAPE_COLOR",
    "OBSTACLE_COLOR",
    "apply_style",
    "uav_color",
    "uav_colors",
    "new_figure",
    "save",
]

SINGLE_COLUMN_IN = 3.5
"""Width of one IEEE column [in]."""
DOUBLE_COLUMN_IN = 7.16
"""Width of a figure spanning both IEEE columns [in]."""
PNG_DPI = 200
"""Resolution of the PNG copies [dots per inch]."""

SHAPE_COLOR = "#9ecae1"
"""Thick light-blue formation edges (the paper's `fig:UAV_Traj` caption)."""
OBSTACLE_COLOR = "#3b6fb6"
"""Blue obstacle columns (the paper's `fig:UAV_Traj` caption)."""

RC: dict[str, object] = {
    # serif text matching a Times-set paper; STIX ships with matplotlib, DejaVu is the fallback
    "font.family": "serif",
    "font.serif": ["STIXGeneral", "DejaVu Serif"],
    "mathtext.fontset": "stix",
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 6.5,
    "legend.frameon": True,
    "legend.framealpha": 0.85,
    "legend.edgecolor": "0.8",
    "legend.handlelength": 1.6,
    "legend.borderaxespad": 0.3,
    "axes.linewidth": 0.6,
    "axes.grid": True,
    "grid.linewidth": 0.4,
    "grid.alpha": 0.35,
    "lines.linewidth": 1.0,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.direction": "in",
    "ytick.direction": "in",
    "figure.dpi": 100,
    "savefig.dpi": PNG_DPI,
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.02,
    "pdf.fonttype": 42,  # TrueType in the PDF: editable text, accepted by IEEE PDF checks
    "figure.constrained_layout.use": False,
}
"""The rcParams of every figure."""

_UAV_CMAP = "tab10"


def apply_style() -> None:
    """Install :data:`RC` into ``matplotlib.rcParams`` (figure functions call this before drawing)."""
    matplotlib.rcParams.update(RC)


def uav_color(i: int):
    """Colour of UAV index ``i`` (0-based), the same in every figure (tab10, wrapping after 10)."""
    return plt.get_cmap(_UAV_CMAP)(int(i) % 10)


def uav_colors(n: int) -> list:
    """Colours of UAVs 0..n-1."""
    return [uav_color(i) for i in range(n)]


def new_figure(width_in: float = SINGLE_COLUMN_IN, height_in: float = 2.2, **subplots_kw):
    """A styled ``(fig, axes)`` pair from :func:`matplotlib.pyplot.subplots` of the given size [in]."""
    apply_style()
    return plt.subplots(figsize=(width_in, height_in), **subplots_kw)


# no creation date or software stamp: unchanged data redraws to identical bytes
_FORMATS = {"pdf": {"metadata": {"CreationDate": None}},
            "png": {"dpi": PNG_DPI, "metadata": {"Software": None}}}


def save(fig, out_dir: str | Path, stem: str, formats: tuple[str, ...] = ("pdf", "png"), *,
         close: bool = False) -> list[Path]:
    """Write ``fig`` as ``out_dir/stem.pdf`` and ``out_dir/stem.png`` atomically; return the paths.

    Each file is written to a temporary name in ``out_dir`` and renamed, so a reader never sees a
    half-written figure and an interrupted run leaves the previous version in place. ``close`` closes
    the figure afterwards (also when a write fails), for callers that draw many figures.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    try:
        for fmt in formats:
            path = out_dir / f"{stem}.{fmt}"
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format=fmt, **_FORMATS.get(fmt, {}))
            paths.append(path)
    finally:
        if close:
            plt.close(fig)
    return paths
