"""Learning-curve figures: the median over runs with the inter-quartile band, dashed for reuse.

Every RL run has two learning curves (`soaprl.rl.loop.run_policy_search`): the executed
exploration rollouts, one value per episode, and the mean policy evaluated without exploration
every k episodes. `plot_curves` draws the first alone, or both side by side when the
evaluated curves are given: two panels with a shared y axis, so the gap between what the
search executes and what its mean policy does is read off directly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

#: A colour per reward: the paper's four, then soaprl's variants (each -abs near its base hue).
COLOURS = {"soap": "tab:blue", "reirl": "tab:red", "reirlp": "tab:green", "baseline": "tab:gray",
           "bt": "tab:purple", "soap-abs": "tab:cyan", "reirl-abs": "tab:orange",
           "reirlp-abs": "tab:olive", "bt-abs": "tab:pink", "reirl-boularias": "tab:brown",
           "reirlp-boularias": "darkgreen"}
#: A marker per reward, so a curve lying exactly on another (every run at the cap) still shows.
MARKERS = {"soap": "o", "reirl": "s", "reirlp": "^", "baseline": "D", "bt": "v", "soap-abs": "P",
           "reirl-abs": "X", "reirlp-abs": "*", "bt-abs": "h", "reirl-boularias": "<",
           "reirlp-boularias": ">"}
#: Panel titles of the two learning curves.
EXECUTED_TITLE = "executed rollouts (with exploration)"
EVALUATED_TITLE = "mean policy, evaluated without exploration"


@dataclass(frozen=True)
class CurveData:
    """The per-run values of one curve."""

    name: str
    """Curve key within the figure (e.g. ``soap-reuse``)."""
    label: str
    """Legend label."""
    reward: str
    """Reward name (sets the colour)."""
    reuse: bool
    """Dashed when the search started from the taught policy."""
    values: np.ndarray
    """(runs, points)."""
    x: np.ndarray | None = None
    """(points,) the episode of each column (None: 1, 2, ..., points, one per episode)."""


def bands(values: np.ndarray, smooth: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(median, 25th, 75th percentile) over runs of each run's moving average over ``smooth`` points.

    Quantiles of the runs' own values never leave the range the values can take (0 to the step
    cap), as mean +- std does on bounded, bimodal curves.
    """
    v = np.asarray(values, dtype=float)
    if smooth > 1 and v.shape[1] >= smooth:
        kernel = np.ones(smooth) / smooth
        v = np.stack([np.convolve(row, kernel, mode="valid") for row in v])
    q25, med, q75 = np.percentile(v, [25, 50, 75], axis=0)
    return med, q25, q75


def _draw(
    ax: plt.Axes, curves: Sequence[CurveData], smooth: int, floor: float | None,
    ceiling: float | None,
) -> None:
    for i, c in enumerate(curves):
        mid, low, high = bands(c.values, smooth)
        x = (np.arange(1, np.asarray(c.values).shape[1] + 1, dtype=float) if c.x is None
             else np.asarray(c.x, dtype=float))
        if smooth > 1 and x.size >= smooth:
            x = x[smooth - 1:]  # each average is plotted at the last episode it covers
        colour = COLOURS.get(c.reward, None)
        # Markers at staggered points (curve i starts i/n of the way into the spacing): curves
        # that coincide show every marker, not only the one drawn last.
        every = max(1, x.size // 10)
        start = (i * every) // max(1, len(curves))
        # Earlier curves drawn wider, so a later one drawn on top leaves their edges visible.
        width = 2.8 - 1.6 * i / max(1, len(curves) - 1)
        (line,) = ax.plot(x, mid, color=colour, linestyle="--" if c.reuse else "-", label=c.label,
                          lw=width, marker=MARKERS.get(c.reward, "x"), ms=4,
                          markevery=(min(start, x.size - 1), every),
                          markerfacecolor="none" if c.reuse else colour)
        colour = line.get_color()  # a reward without a colour of its own: the band follows its line
        low = low if floor is None else np.maximum(low, floor)
        high = high if ceiling is None else np.minimum(high, ceiling)
        ax.fill_between(x, low, high, color=colour, alpha=0.06 if len(curves) > 4 else 0.12, lw=0)
    ax.grid(alpha=0.3)


def plot_curves(
    curves: Sequence[CurveData], path_stem: Path, *, title: str, ylabel: str, smooth: int = 1,
    floor: float | None = None, ceiling: float | None = None,
    evaluated: Sequence[CurveData] | None = None,
) -> list[Path]:
    """Plot the median and inter-quartile band of each curve; writes PNG and SVG; returns the paths.

    ``curves`` are the executed rollouts (each run smoothed over ``smooth`` episodes before the
    quantiles, said in the panel title). With ``evaluated`` (the mean policy's evaluations, each
    with its ``x``) a second panel shows those, unsmoothed: they are already k episodes apart.
    Quantiles stay within the values' range; ``floor`` and ``ceiling`` clip the bands further.
    """
    if evaluated:
        fig, (left, right) = plt.subplots(1, 2, figsize=(11.0, 4.2), sharey=True)
    else:
        fig, left = plt.subplots(figsize=(6.4, 4.2))
        right = None
    _draw(left, curves, smooth, floor, ceiling)
    left.set_xlabel("episodes")
    left.set_ylabel(ylabel)
    left.legend(loc="upper left", fontsize=7, ncol=2, framealpha=0.8)
    note = (f"; median and IQR over runs, moving average over {smooth} episodes" if smooth > 1
            else "; median and IQR over runs, not smoothed")
    if right is None:
        left.set_title(title + note.replace(";", "\n", 1), fontsize=9)
    else:
        left.set_title(EXECUTED_TITLE + note.replace("; ", "\n", 1), fontsize=9)
        _draw(right, evaluated, 1, floor, ceiling)
        right.set_title(EVALUATED_TITLE + "\nmedian and IQR over runs, not smoothed", fontsize=9)
        right.set_xlabel("episodes done")
        fig.suptitle(title)
    fig.tight_layout()
    paths = save_figure(fig, path_stem, dpi=120)
    plt.close(fig)
    return paths


def save_figure(fig: Any, stem: Path, dpi: int = 120) -> list[Path]:
    """Write ``fig`` as ``stem.png`` and ``stem.svg`` (folders made); the two paths."""
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".png"), stem.with_suffix(".svg")]
    for p in paths:
        fig.savefig(p, dpi=dpi)
    return paths


def plot_claim_panels(
    panels: Sequence[tuple[str, Sequence[CurveData], Sequence[CurveData]]], path_stem: Path, *,
    title: str, ylabel: str, smooth: int = 1, ceiling: float | None = None,
) -> list[Path]:
    """One row per comparison a claim makes: its curves, executed (left) and evaluated (right).

    ``panels`` holds (claim text, executed curves, evaluated curves) per row; bands are the
    median and inter-quartile range over runs (within the values' range), clipped to ``ceiling``.
    """
    rows = max(1, len(panels))
    fig, axes = plt.subplots(rows, 2, figsize=(10.0, 2.3 * rows + 0.6), sharey=True, squeeze=False)
    for (text, executed, evaluated), (left, right) in zip(panels, axes, strict=False):
        _draw(left, executed, smooth, None, ceiling)
        _draw(right, evaluated, 1, None, ceiling)
        left.set_title(text, fontsize=8, loc="left")
        left.set_ylabel(ylabel, fontsize=8)
        left.legend(loc="lower right", fontsize=6, framealpha=0.8)
    axes[0][0].set_title(f"{panels[0][0]}\n{EXECUTED_TITLE}, moving average over {smooth}" if panels else "",
                         fontsize=8, loc="left")
    axes[0][1].set_title(EVALUATED_TITLE, fontsize=8)
    axes[-1][0].set_xlabel("episodes")
    axes[-1][1].set_xlabel("episodes done")
    fig.suptitle(title + " (median and IQR over runs)", fontsize=10)
    fig.tight_layout()
    paths = save_figure(fig, path_stem, dpi=72)
    plt.close(fig)
    return paths
