"""The landscape of a reward over two state dimensions: surface and top view (paper Fig. 6)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from soaprl.errors import SoaprlError
from soaprl.objectives.reward import LinearReward


def resolve_dims(reward: LinearReward, dims: Sequence[str]) -> tuple[int, int]:
    """State indices of two dimension names from the reward spec's ``names``."""
    names = list(reward.spec.names)
    if len(dims) != 2:
        raise SoaprlError(f"--dims needs two names, e.g. theta,x; got {','.join(dims)!r}")
    if not names:
        raise SoaprlError("the reward's feature spec has no dimension names to choose from")
    out = []
    for d in dims:
        if d not in names:
            raise SoaprlError(f"unknown dimension {d!r}; the reward spec has {', '.join(names)}")
        out.append(reward.spec.dims[names.index(d)])
    if out[0] == out[1]:
        raise SoaprlError("--dims needs two different dimensions")
    return out[0], out[1]


def landscape_grid(
    reward: LinearReward,
    dims: tuple[int, int],
    *,
    fixed: Mapping[int, float] | None = None,
    resolution: int = 60,
    margin: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(X, Y, R): the reward on a grid over two state indices, the rest fixed (default 0).

    Each axis spans the spec's centers along that dimension, widened by ``margin`` widths.
    """
    spec = reward.spec
    base = np.zeros(spec.state_size)
    for i, v in (fixed or {}).items():
        base[i] = v
    axes = []
    for d in dims:
        if d in spec.dims:
            k = spec.dims.index(d)
            c, w = spec.centers[k], spec.widths[k]
            axes.append(np.linspace(min(c) - margin * w, max(c) + margin * w, resolution))
        else:  # a state entry the reward ignores: show a unit span around 0
            axes.append(np.linspace(-1.0, 1.0, resolution))
    gx, gy = np.meshgrid(axes[0], axes[1], indexing="xy")
    states = np.repeat(base[None, :], gx.size, axis=0)
    states[:, dims[0]] = gx.ravel()
    states[:, dims[1]] = gy.ravel()
    return gx, gy, reward.batch(states).reshape(gx.shape)


def plot_landscape(
    reward: LinearReward,
    dim_names: Sequence[str],
    *,
    fixed: Mapping[str, float] | None = None,
    resolution: int = 60,
) -> Figure:
    """Surface and top view of the per-step reward over two named dimensions."""
    dims = resolve_dims(reward, dim_names)
    names = list(reward.spec.names)
    fixed_idx = {}
    for name, value in (fixed or {}).items():
        if name not in names:
            raise SoaprlError(f"unknown dimension {name!r}; the reward spec has {', '.join(names)}")
        fixed_idx[reward.spec.dims[names.index(name)]] = float(value)
    gx, gy, r = landscape_grid(reward, dims, fixed=fixed_idx, resolution=resolution)
    # A bare Figure on an Agg canvas: headless, and no pyplot global state to leak.
    fig = Figure(figsize=(11, 4.5))
    FigureCanvasAgg(fig)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax3.plot_surface(gx, gy, r, cmap="viridis", linewidth=0, antialiased=True)
    ax3.set_xlabel(dim_names[0])
    ax3.set_ylabel(dim_names[1])
    ax3.set_zlabel("reward")
    ax3.set_title("(a) reward landscape")
    ax2 = fig.add_subplot(1, 2, 2)
    mesh = ax2.pcolormesh(gx, gy, r, cmap="viridis", shading="auto")
    fig.colorbar(mesh, ax=ax2, label="reward per step")
    ax2.set_xlabel(dim_names[0])
    ax2.set_ylabel(dim_names[1])
    ax2.set_title("(b) top view")
    others = [n for n in names if n not in dim_names]
    held = ", ".join(f"{n}={fixed.get(n, 0.0) if fixed else 0.0:g}" for n in others)
    fig.suptitle(f"{reward.method} reward ({reward.task})" + (f"; {held}" if held else ""))
    fig.tight_layout()
    return fig


def save_landscape(
    reward: LinearReward,
    dim_names: Sequence[str],
    out: str | Path,
    *,
    fixed: Mapping[str, float] | None = None,
    resolution: int = 60,
) -> Path:
    """Plot and write the figure (format from the suffix, e.g. .png, .pdf; none: .png).

    Returns the path written: matplotlib adds ``.png`` to a name without a suffix, so the
    name is completed here and the caller reports the real file.
    """
    out = Path(out)
    if not out.suffix:
        out = out.with_name(out.name + ".png")
    fig = plot_landscape(reward, dim_names, fixed=fixed, resolution=resolution)
    from soaprl.paths import atomic_write, check_output

    check_output(out, "figure", force=True)  # never through a link, nor over a device
    fmt = out.suffix.lstrip(".").lower()
    try:
        atomic_write(out, lambda tmp: fig.savefig(tmp, dpi=120, format=fmt))
    except ValueError as exc:
        raise SoaprlError(f"cannot write {out}: {exc}") from None
    return out
