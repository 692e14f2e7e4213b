"""Charts drawn with matplotlib: the library the people who read them write papers with.

matplotlib is the optional extra ``dipd[tools]``, not part of the vehicle's install, so it is
imported only when a chart is drawn: :func:`figure` raises :class:`MissingExtraError` with the
install command when it is absent.  Figures are made with :class:`matplotlib.figure.Figure`
and the Agg canvas directly (no pyplot: no global state, no GUI backend, safe in a thread).

:func:`line_chart` is the evaluation's "hit rate against pointing error"; ``dipd plot`` builds
its own panels with :func:`figure` and writes them with :func:`save`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dipd.errors import DipdError, OutputError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FORMATS = ("png", "svg", "pdf")
DPI = 100
INSTALL_HINT = "pip install 'dipd[tools]' (or: pip install matplotlib)"
# Colour-blind-safe (Okabe–Ito): blue, vermillion, bluish green, orange, purple, sky blue.
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#E69F00", "#CC79A7", "#56B4E9")
GREY = "#6E6E6E"


class MissingExtraError(DipdError):
    """matplotlib (the ``tools`` extra) is not installed."""


@dataclass(frozen=True)
class Series:
    """One line; ``colour`` None takes the palette by position, an empty label skips the legend."""

    label: str
    x: Sequence[float]
    y: Sequence[float]
    dashed: bool = False
    markers: bool = True
    colour: str | None = None


def figure(width_px: int, height_px: int, *, what: str = "this chart",
           layout: str | None = "constrained") -> Figure:
    """An empty figure of exactly ``width_px`` × ``height_px`` (at :data:`DPI`) on Agg."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingExtraError(f"{what} needs matplotlib, which is not installed: "
                                f"{INSTALL_HINT}") from None
    fig = Figure(figsize=(width_px / DPI, height_px / DPI), dpi=DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def check_format(fmt: str) -> str:
    """``fmt`` lower-cased if it is one of :data:`FORMATS`, else a one-line error."""
    f = fmt.lower().lstrip(".")
    if f not in FORMATS:
        raise DipdError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    return f


def save(fig: Figure, stem: Path, fmt: str = "png") -> Path:
    """Write ``fig`` to ``stem.<fmt>``; a file that cannot be written is an OutputError."""
    f = check_format(fmt)
    path = stem.with_name(f"{stem.name}.{f}")
    meta: dict[str, Any] = {"Software": "dipd"} if f == "png" else {}
    try:
        fig.savefig(path, format=f, dpi=DPI, metadata=meta or None)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write the plot ({exc.strerror or exc})") from None
    return path


def line_chart(series: Sequence[Series], *, title: str, xlabel: str, ylabel: str,
               xlim: tuple[float, float], ylim: tuple[float, float] = (0.0, 1.0),
               xticks: Sequence[float] = (), yticks: Sequence[float] = (),
               percent: bool = True, size: tuple[int, int] = (960, 600),
               subtitle: str = "") -> Figure:
    """A line chart; y values are fractions shown as percent when ``percent``."""
    fig = figure(*size, what="the evaluation's plot")
    ax = fig.add_subplot()
    for i, s in enumerate(series):
        ax.plot(s.x, s.y, label=s.label or None, color=s.colour or PALETTE[i % len(PALETTE)],
                linestyle="--" if s.dashed else "-", marker="o" if s.markers else None,
                markersize=3, linewidth=1.8)
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    if xticks:
        ax.set_xticks(list(xticks))
    if yticks:
        ax.set_yticks(list(yticks))
    if percent:
        from matplotlib.ticker import PercentFormatter

        ax.yaxis.set_major_formatter(PercentFormatter(1.0, decimals=0))
    ax.grid(True, color="#E1E1E1")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    fig.suptitle(title + (f"\n{subtitle}" if subtitle else ""), fontsize=11)
    if any(s.label for s in series):
        ax.legend(loc="lower left", fontsize=9)  # hit rates fall as the error grows
    return fig
