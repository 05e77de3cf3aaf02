"""Figures of one episode: start poses, targets, final poses and reference-point trajectories."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coord.errors import CoordError
from coord.sim.geometry import transform
from coord.sim.loop import Episode


def plot_episode(episode: Episode, path: str | Path, title: str = "") -> None:
    """Draw the episode (as the paper's Fig. 4) into a PNG/PDF/SVG file."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon as Patch

    world, traj = episode.world, episode.trajectory
    fig, ax = plt.subplots(figsize=(6, 6), dpi=150)
    colors = plt.cm.tab20(np.linspace(0, 1, max(world.n, 2), endpoint=False))
    for i, poly in enumerate(world.polygons):
        c = colors[i % len(colors)]
        ax.add_patch(Patch(transform(poly.vertices, episode.start[i]), closed=True, fc=c,
                           alpha=0.25, ec="none"))
        ax.add_patch(Patch(transform(poly.vertices, world.targets[i]), closed=True, fc="none",
                           ec=c, ls="--", lw=0.8))
        ax.add_patch(Patch(transform(poly.vertices, world.poses[i]), closed=True, fc=c,
                           alpha=0.8, ec="k", lw=0.5))
        if traj is not None:
            ax.plot(traj[:, i, 0], traj[:, i, 1], color=c, lw=0.8)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    rec = episode.record
    ax.set_title(title or f"{rec['method']} seed {rec['seed']}: {rec['outcome']}, "
                 f"{100 * rec['robot_convergence']:.0f}% robots at target", fontsize=9)
    try:
        fig.savefig(path, bbox_inches="tight")
    except (OSError, ValueError) as exc:
        raise CoordError(f"cannot write the figure ({exc})", file=str(path)) from None
    finally:
        plt.close(fig)
