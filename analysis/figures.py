"""The paper's figures: Figure 4 (mean ± SD per method × character for each measure and
media) and Figure 5 (confusion heatmaps). PNG and SVG, byte-stable for the same data."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

from emostudy.vocabulary import HUMAN

if TYPE_CHECKING:
    from matplotlib.typing import RcKeyType

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

__all__ = ["figure_means", "figure_confusion", "save_figure"]

# Colour-blind-safe (Okabe–Ito) per method; human in grey.
METHOD_COLOURS = {
    HUMAN: "#7f7f7f",
    "baseline": "#E69F00",
    "interpolation": "#0072B2",
    "blendshape": "#009E73",
}
_RC: dict[RcKeyType, Any] = {
    "svg.hashsalt": "emostudy",
    "font.size": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
}


def save_figure(fig: plt.Figure, stem: Path) -> list[Path]:
    """Write ``stem.png`` and ``stem.svg`` without timestamps (same data, same bytes)."""
    out = []
    for ext, meta in (("png", {"Software": None}), ("svg", {"Date": None, "Creator": None})):
        path = stem.with_suffix(f".{ext}")
        with plt.rc_context(_RC):
            fig.savefig(path, dpi=150, metadata=meta, bbox_inches="tight")
        out.append(path)
    plt.close(fig)
    return out


def figure_means(
    summary: pd.DataFrame,
    measures: Mapping[str, str],
    panels: Sequence[str],
    x_levels: Sequence[str],
    hue_levels: Sequence[str],
    hue_labels: Mapping[str, str],
    limits: Mapping[str, tuple[float, float]],
    panel_factor: str = "media",
    x: str = "character",
    hue: str = "method",
) -> plt.Figure:
    """Figure 4: rows = panels (media), columns = measures; bars = mean, error bars = SD.

    ``summary`` has columns panel_factor, measure, x, hue, mean, sd (participants' means);
    ``limits`` gives each measure's y range (0..1 for a proportion, the rating scale).
    """
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(
            len(panels),
            len(measures),
            squeeze=False,
            figsize=(3.6 * len(measures), 2.8 * len(panels)),
        )
        width = 0.8 / len(hue_levels)
        xs = np.arange(len(x_levels))
        letters = iter("abcdefghijklmnopqrstuvwxyz")
        for r, panel in enumerate(panels):
            for c, (measure, label) in enumerate(measures.items()):
                ax = axes[r][c]
                part = summary[(summary[panel_factor] == panel) & (summary["measure"] == measure)]
                for h, level in enumerate(hue_levels):
                    cells = part[part[hue] == level].set_index(x).reindex(list(x_levels))
                    ax.bar(
                        xs + (h - (len(hue_levels) - 1) / 2) * width,
                        cells["mean"],
                        width,
                        yerr=cells["sd"],
                        capsize=2,
                        label=hue_labels.get(level, level),
                        color=METHOD_COLOURS.get(level),
                        error_kw={"linewidth": 0.8},
                    )
                ax.set_xticks(xs, [str(v).capitalize() for v in x_levels])
                ax.set_title(f"({next(letters)}) {label} — {panel}", fontsize=9)
                ax.set_ylim(*limits[measure])
                ax.grid(axis="y", linewidth=0.3, alpha=0.6)
        axes[0][0].legend(fontsize=7, frameon=False, loc="upper left")
        fig.tight_layout()
    return fig


def figure_confusion(
    matrices: Mapping[tuple, pd.DataFrame],
    rows: Sequence[str],
    cols: Sequence[str],
    col_labels: Mapping[str, str],
) -> plt.Figure:
    """Figure 5: a heatmap (percent) per (row level, column level), e.g. media × method."""
    with plt.rc_context(_RC):
        fig, axes = plt.subplots(
            len(rows), len(cols), squeeze=False, figsize=(3.3 * len(cols), 3.1 * len(rows))
        )
        letters = iter("abcdefghijklmnopqrstuvwxyz")
        for r, row in enumerate(rows):
            for c, col in enumerate(cols):
                ax = axes[r][c]
                m = matrices.get((row, col))
                ax.set_title(f"({next(letters)}) {col_labels.get(col, col)} — {row}", fontsize=9)
                if m is None:
                    ax.axis("off")
                    continue
                values = m.to_numpy(dtype=float)
                ax.imshow(np.nan_to_num(values), cmap="Blues", vmin=0, vmax=100)
                for (i, j), v in np.ndenumerate(values):
                    if not np.isnan(v) and v >= 0.5:
                        ax.text(
                            j,
                            i,
                            f"{v:.0f}",
                            ha="center",
                            va="center",
                            fontsize=6,
                            color="white" if v > 60 else "black",
                        )
                short = [str(s)[:2].capitalize() for s in m.columns]
                ax.set_xticks(range(len(m.columns)), short, fontsize=7)
                ax.set_yticks(
                    range(len(m.index)), [str(s)[:2].capitalize() for s in m.index], fontsize=7
                )
                ax.set_xlabel("perceived", fontsize=7)
                if c == 0:
                    ax.set_ylabel("intended", fontsize=7)
        fig.tight_layout()
    return fig
