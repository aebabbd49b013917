"""A picture like the paper's Figure 5: the potential field as a heat map in the target frame, obstacles, the
target (red), the formation points and the robots (blue). Saved as PNG, never shown."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fleet.core import FleetCore


def plot_plan(core: FleetCore, path: str | Path, title: str = "") -> Path:
    """Draw `core`'s last plan to `path` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    snap = core.last
    if snap is None:
        raise ValueError("no plan yet: call FleetCore.step first")
    grid = core.map.grid
    extent = (-grid.half, grid.half, -grid.half, grid.half)
    fig, ax = plt.subplots(figsize=(6.4, 6.0), dpi=120)
    if snap.field is not None:
        cost = core.field.cost_grid(snap.field, snap.points)
        im = ax.imshow(cost.T, origin="lower", extent=extent, cmap="viridis", vmax=np.nanpercentile(cost, 95))
        fig.colorbar(im, ax=ax, label="F = F_ro + F_ra + F_a (admissible cells)")
    occ = np.ma.masked_equal(snap.occupancy.T, 0.0)
    ax.imshow(occ, origin="lower", extent=extent, cmap="Greys", vmin=0.0, vmax=1.0, alpha=0.9)
    ax.plot(*snap.robots.T, "o", color="tab:blue", label="robots")
    ax.plot(*snap.goals.T, "x", color="tab:cyan", ms=9, mew=2, label="goals")
    for r, g in zip(snap.robots, snap.goals, strict=True):
        ax.annotate("", g, r, arrowprops={"arrowstyle": "->", "color": "tab:blue", "lw": 0.8})
    ax.plot(0.0, 0.0, "o", color="red", ms=9, label="target")
    ax.annotate("", (0.6, 0.0), (0.0, 0.0), arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5})
    ax.set_xlabel("x along the target's heading (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"formation plan {core.seq} ({core.mode})")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_aspect("equal")
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
