"""Top-down picture of one episode: geometry, and the trajectories of robots, target, pedestrians and scripted
robots, with collisions marked. Saved as PNG, never shown."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402

from sim_hil.world.geometry import StaticMap  # noqa: E402
from sim_hil.world.recording import EpisodeRecord  # noqa: E402

# tab10 indices for robots: orange, red and purple are the pedestrians', the target's and the scripted
# robots'.
ROBOT_COLOURS = (0, 2, 5, 6, 7, 8, 9)


def plot_episode(
    path: str | Path,
    static: StaticMap,
    rec: EpisodeRecord,
    title: str = "",
    robot_radius: float = 0.2,
    target_radius: float = 0.25,
    bounds=None,
) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(8, 8))
    segs = static.segments.reshape(-1, 2, 2)
    ax.add_collection(LineCollection(segs, colors="black", linewidths=2.0))
    for cx, cy, r in static.circles:
        ax.add_patch(CirclePatch((cx, cy), r, color="dimgray"))
    for p in range(rec.pedestrians.shape[1]):
        ax.plot(rec.pedestrians[:, p, 0], rec.pedestrians[:, p, 1], color="tab:orange", lw=0.7, alpha=0.5)
        ax.add_patch(
            CirclePatch(
                tuple(rec.pedestrians[-1, p]), float(rec.pedestrian_radius[p]), color="tab:orange", alpha=0.6
            )
        )
    for m in range(rec.scripted.shape[1]):
        ax.plot(rec.scripted[:, m, 0], rec.scripted[:, m, 1], color="tab:purple", lw=1.0, ls="--")
    ax.plot(rec.target[:, 0], rec.target[:, 1], color="tab:red", lw=2.0, label="target")
    ax.add_patch(CirclePatch(tuple(rec.target[-1, :2]), target_radius, color="tab:red"))
    tab10 = plt.get_cmap("tab10")
    for i in range(rec.robots.shape[1]):
        c = tab10(ROBOT_COLOURS[i % len(ROBOT_COLOURS)])
        ax.plot(rec.robots[:, i, 0], rec.robots[:, i, 1], color=c, lw=1.5, label=f"robot {i}")
        ax.add_patch(CirclePatch(tuple(rec.robots[-1, i, :2]), robot_radius, color=c))
        hit = rec.collisions[:, i].any(axis=-1)
        ax.plot(rec.robots[hit, i, 0], rec.robots[hit, i, 1], "x", color="black", ms=8)
    if rec.pedestrians.shape[1]:
        ax.plot([], [], color="tab:orange", label="pedestrians")
    if rec.scripted.shape[1]:
        ax.plot([], [], color="tab:purple", ls="--", label="scripted robots")
    if bounds is not None:
        ax.set_xlim(bounds.xmin, bounds.xmax)
        ax.set_ylim(bounds.ymin, bounds.ymax)
    else:
        ax.autoscale()
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"episode, {rec.times[-1]:.1f} s (x = collision)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
