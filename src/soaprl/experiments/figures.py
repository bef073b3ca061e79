"""Learning-curve figures in the paper's style: mean +- 1 std per curve, dashed for reuse."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLOURS = {"soap": "tab:blue", "reirl": "tab:red", "reirlp": "tab:green", "baseline": "tab:gray"}


@dataclass(frozen=True)
class CurveData:
    """The per-run, per-episode values of one curve."""

    name: str
    """Curve key within the figure (e.g. ``soap-reuse``)."""
    label: str
    """Legend label."""
    reward: str
    """Reward name (sets the colour)."""
    reuse: bool
    """Dashed when the search started from the taught policy."""
    values: np.ndarray
    """(runs, episodes)."""


def plot_curves(
    curves: Sequence[CurveData], path_stem: Path, *, title: str, ylabel: str, smooth: int = 1,
    floor: float | None = None, ceiling: float | None = None,
) -> list[Path]:
    """Plot mean +- std of each curve; writes PNG and SVG; returns the paths.

    ``floor`` and ``ceiling`` clip the band (steps balanced lie in [0, the step cap]).
    """
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for c in curves:
        v = np.asarray(c.values, dtype=float)
        mean, std = v.mean(axis=0), v.std(axis=0)
        if smooth > 1:
            kernel = np.ones(smooth) / smooth
            mean = np.convolve(mean, kernel, mode="valid")
            std = np.convolve(std, kernel, mode="valid")
        x = np.arange(1, mean.size + 1) + (smooth - 1)
        colour = COLOURS.get(c.reward, None)
        ax.plot(x, mean, color=colour, linestyle="--" if c.reuse else "-", label=c.label, lw=1.6)
        low = mean - std if floor is None else np.maximum(mean - std, floor)
        high = mean + std if ceiling is None else np.minimum(mean + std, ceiling)
        ax.fill_between(x, low, high, color=colour, alpha=0.06 if len(curves) > 4 else 0.12, lw=0)
    ax.set_xlabel("episodes")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=7, ncol=2, framealpha=0.8)
    fig.tight_layout()
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [path_stem.with_suffix(".png"), path_stem.with_suffix(".svg")]
    for p in paths:
        fig.savefig(p, dpi=120)
    plt.close(fig)
    return paths
