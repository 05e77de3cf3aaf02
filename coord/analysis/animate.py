"""Animations of one episode (GIF): walls, robots with their ids, targets (moving attractors
too), the user and its path, the time, method and seed on every frame, a disturbed piece
outlined with its event, a collision marked where it happened. matplotlib's FuncAnimation with the Pillow writer, at a fixed figure size
(a tight bounding box would change frame sizes), subsampled to at most `max_frames` frames."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coord.errors import CoordError
from coord.sim.geometry import transform
from coord.sim.loop import Episode


def frame_steps(n_states: int, max_frames: int) -> np.ndarray:
    """The states drawn: evenly spaced over all n_states, the first and the last included."""
    if max_frames < 2:
        raise CoordError(f"need at least 2 frames, got {max_frames}", field="max_frames")
    return np.unique(np.round(np.linspace(0, n_states - 1, min(n_states, max_frames))).astype(int))


def _bounds(episode: Episode) -> tuple[float, float, float, float]:
    world, traj = episode.world, episode.trajectory
    if world.workspace is not None:
        x0, x1, y0, y1 = world.workspace
        pad = 0.3
        return x0 - pad, x1 + pad, y0 - pad, y1 + pad
    r = max(p.circumradius for p in world.polygons)
    xy = np.concatenate([traj[..., :2].reshape(-1, 2), episode.targets[..., :2].reshape(-1, 2)])
    lo, hi = xy.min(0) - r - 0.2, xy.max(0) + r + 0.2
    return lo[0], hi[0], lo[1], hi[1]


def animate_episode(episode: Episode, path: str | Path, *, max_frames: int = 300,
                    fps: int = 20, dpi: int = 60, width_in: float = 8.0) -> int:
    """Write the episode (kept with its trajectory) as a GIF; returns the number of frames."""
    if episode.trajectory is None or episode.targets is None:
        raise CoordError("the episode has no trajectory (run it with keep_trajectory)")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as Patch

    world, traj, targets, user = episode.world, episode.trajectory, episode.targets, episode.user
    rec = episode.record
    steps = frame_steps(len(traj), max_frames)
    dt = float(world.dt or 0.0)
    x0, x1, y0, y1 = _bounds(episode)
    height = width_in * (y1 - y0) / (x1 - x0) + 0.5
    fig = plt.figure(figsize=(width_in, height), dpi=dpi)
    ax = fig.add_axes((0.02, 0.02, 0.96, 0.96 * (height - 0.5) / height))
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for poly, pose in world.walls:
        ax.add_patch(Patch(transform(poly.vertices, np.asarray(pose, float)), closed=True,
                           fc="0.55", ec="0.3", lw=0.5))
    colors = plt.cm.tab20(np.linspace(0, 1, max(world.n, 2), endpoint=False))
    goal_patches, body_patches, labels = [], [], []
    for i, poly in enumerate(world.polygons):
        c = colors[i % len(colors)]
        goal_patches.append(ax.add_patch(Patch(transform(poly.vertices, targets[0, i]),
                                               closed=True, fc="none", ec=c, ls="--", lw=0.8)))
        body_patches.append(ax.add_patch(Patch(transform(poly.vertices, traj[0, i]), closed=True,
                                               fc=c, alpha=0.85, ec="k", lw=0.5)))
        labels.append(ax.text(*traj[0, i, :2], str(i), ha="center", va="center", fontsize=7))
    disc = trace = None
    if user is not None:
        ax.plot(user[:, 0], user[:, 1], color="tab:red", lw=0.6, ls=":", alpha=0.6)
        trace, = ax.plot(user[:1, 0], user[:1, 1], color="tab:red", lw=1.2)
        disc = ax.add_patch(Circle(user[0], world.user.radius, fc="tab:red", alpha=0.6,
                                   ec="darkred"))
    title = fig.text(0.5, 1.0 - 0.25 / height, "", ha="center", va="center", fontsize=9)
    mark = ax.plot([], [], "x", color="red", ms=14, mew=3)[0]
    contact = episode.contact
    last = len(traj) - 1

    def draw(k: int):
        s = steps[k]
        for i, poly in enumerate(world.polygons):
            body_patches[i].set_xy(transform(poly.vertices, traj[s, i]))
            goal_patches[i].set_xy(transform(poly.vertices, targets[s, i]))
            labels[i].set_position(traj[s, i, :2])
        if disc is not None:
            disc.center = tuple(user[s])
            trace.set_data(user[:s + 1, 0], user[:s + 1, 1])
        events = [e for e in rec.get("disturbances") or []
                  if e["t"] <= s * dt < e["t"] + e["duration"]]
        for i, patch in enumerate(body_patches):  # a disturbed piece: orange, with the event
            hit = [e["kind"] for e in events if e["piece"] == i]
            patch.set_edgecolor("orange" if hit else "k")
            patch.set_linewidth(2.5 if hit else 0.5)
            labels[i].set_text(f"{i} {hit[0]}" if hit else str(i))
        status = ""
        if s == last and contact is not None:
            kind, a, b = contact
            where = traj[s, a, :2]
            if kind == "robot" and b >= 0:
                where = 0.5 * (where + traj[s, b, :2])
            elif kind == "user" and user is not None:
                where = 0.5 * (where + user[s])
            mark.set_data([where[0]], [where[1]])
            body_patches[a].set_edgecolor("red")
            body_patches[a].set_linewidth(2.0)
            status = f"  collision with {'robot ' + str(b) if kind == 'robot' else kind}"
        elif s == last:
            status = f"  {rec.get('outcome', '')}"
        title.set_text(f"{rec.get('method', '')}  seed {rec.get('seed', '')}  "
                       f"t = {s * dt:5.1f} s{status}")
        return []

    anim = FuncAnimation(fig, draw, frames=len(steps), blit=False)
    try:
        anim.save(str(path), writer=PillowWriter(fps=fps))
    except (OSError, ValueError) as exc:
        raise CoordError(f"cannot write the animation ({exc})", file=str(path)) from None
    finally:
        plt.close(fig)
    return len(steps)
