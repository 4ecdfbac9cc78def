"""Draw a swarm: robots, headings, visibility links, obstacles, and scenario overlays."""

from __future__ import annotations

import numpy as np

from swarm_marl.render import require_matplotlib

__all__ = ["SwarmRenderer", "draw_swarm", "draw_trajectories"]


def draw_swarm(ax, pos, vel, adj, *, max_speed=1.0, obstacles=None, overlay=None, title=None,
               headings=None, heading_length=0.3):
    """Draw one swarm (2-D, or the x-y projection of 3-D) on a matplotlib axes.

    Args:
        ax: matplotlib axes.
        pos, vel: ``(n, d)`` positions and velocities.
        adj: ``(n, n)`` boolean visibility links.
        max_speed: scale of the heading arrows.
        obstacles: optional :class:`~swarm_marl.core.ObstacleSet` (shared layout) to draw.
        overlay: optional callable ``overlay(ax)`` for scenario-specific drawing (goal, path).
        title: optional title.
        headings: optional ``(n,)`` unicycle headings θ (radians): each robot gets a black tick
            of ``heading_length`` along ``(cos θ, sin θ)`` (a stopped unicycle still shows where
            it faces; the red arrows are the velocities).
        heading_length: length of the heading ticks, in world units.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Rectangle

    p = pos[:, :2]
    i, j = np.nonzero(np.triu(adj, 1))
    if len(i):
        ax.add_collection(LineCollection(np.stack([p[i], p[j]], axis=1), colors="0.75",
                                         linewidths=0.6, zorder=1))
    if obstacles is not None:
        for c, r in zip(np.atleast_2d(obstacles.disc_centers).reshape(-1, obstacles.dim),
                        np.ravel(obstacles.disc_radii)):
            ax.add_patch(Circle(c[:2], r, color="0.35", zorder=0))
        for lo, hi in zip(np.reshape(obstacles.box_lows, (-1, obstacles.dim)),
                          np.reshape(obstacles.box_highs, (-1, obstacles.dim))):
            ax.add_patch(Rectangle(lo[:2], *(hi - lo)[:2], color="0.35", zorder=0))
        for a, b, w in zip(np.reshape(obstacles.wall_starts, (-1, obstacles.dim)),
                           np.reshape(obstacles.wall_ends, (-1, obstacles.dim)),
                           np.ravel(obstacles.wall_half_widths)):
            ax.plot([a[0], b[0]], [a[1], b[1]], color="0.35", lw=max(2.0, 40 * w), zorder=0,
                    solid_capstyle="round")
    if overlay is not None:
        overlay(ax)
    ax.scatter(p[:, 0], p[:, 1], s=30, c="tab:blue", zorder=3, edgecolors="k", linewidths=0.4)
    if headings is not None and len(p):
        theta = np.asarray(headings, dtype=float).reshape(-1)
        tips = p + heading_length * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        ax.add_collection(LineCollection(np.stack([p, tips], axis=1), colors="k",
                                         linewidths=1.2, zorder=5))
    v = vel[:, :2]
    ax.quiver(p[:, 0], p[:, 1], v[:, 0], v[:, 1], angles="xy", scale_units="xy",
              scale=max(max_speed, 1e-9) * 2.0, color="tab:red", width=0.004, zorder=4)
    if title:
        ax.set_title(title, fontsize=9)


def draw_trajectories(ax, traj, scenario, state, title=None, fontsize=9):
    """Draw robot paths ``traj (T + 1, n, d)`` over the scenario's overlay and obstacles.

    Args:
        ax: matplotlib axes.
        traj: positions over an episode, ``(T + 1, n, d)``.
        scenario: the scenario (its ``render_overlay`` and ``obstacles_for``, when it has them).
        state: the :class:`~swarm_marl.scenarios.SwarmState` (batch of one) the overlay reads.
        title: optional title.
        fontsize: title size (ticks are two points smaller).
    """
    overlay = getattr(scenario, "render_overlay", None)
    if overlay is not None:
        overlay(ax, state, 0)
    obstacles = getattr(scenario, "obstacles_for", None)
    if obstacles is not None:
        n = traj.shape[1]
        draw_swarm(ax, traj[-1], np.zeros_like(traj[-1]), np.zeros((n, n), bool),
                   obstacles=obstacles(state, 0))
    ms = fontsize / 3.0
    for j in range(traj.shape[1]):
        ax.plot(traj[:, j, 0], traj[:, j, 1], lw=0.07 * fontsize)
    ax.plot(traj[0, :, 0], traj[0, :, 1], "o", mfc="none", color="0.3", ms=ms)
    ax.plot(traj[-1, :, 0], traj[-1, :, 1], "o", color="tab:blue", ms=ms)
    ax.set_aspect("equal")
    if title:
        ax.set_title(title, fontsize=fontsize)
    ax.tick_params(labelsize=fontsize - 2)


class SwarmRenderer:
    """Keeps one matplotlib figure and redraws it from a state (``rgb_array`` or ``human``)."""

    def __init__(self, scenario, mode: str = "rgb_array", size_px: int = 480) -> None:
        mpl = require_matplotlib()
        if mode == "rgb_array":
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size_px / 100, size_px / 100), dpi=100)
            FigureCanvasAgg(self.fig)
        else:
            import matplotlib.pyplot as plt

            del mpl
            plt.ion()
            self.fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
        self.ax = self.fig.add_subplot(1, 1, 1)
        self.scenario = scenario
        self.mode = mode

    def draw(self, state, graph, index: int = 0):
        """Draw swarm ``index`` of the batched state; returns ``uint8 (H, W, 3)`` or ``None``."""
        ax = self.ax
        ax.clear()
        sc = self.scenario
        pos, vel = state.pos[index], state.vel[index]
        alive = state.alive[index]
        adj = graph.adj[index] if graph is not None else np.zeros((len(pos),) * 2, bool)
        obstacles = getattr(sc, "obstacles_for", None)
        obstacles = obstacles(state, index) if obstacles else None
        overlay = getattr(sc, "render_overlay", None)
        # frame: the swarm plus a margin of one visibility radius
        lo = pos[alive, :2].min(axis=0) - sc.params.visibility_radius * 0.5 if alive.any() else -np.ones(2)
        hi = pos[alive, :2].max(axis=0) + sc.params.visibility_radius * 0.5 if alive.any() else np.ones(2)
        span = max(float((hi - lo).max()), 1e-6)
        heading = getattr(state, "heading", None)
        draw_swarm(ax, pos[alive], vel[alive], adj[np.ix_(alive, alive)], max_speed=sc.params.max_speed,
                   obstacles=obstacles, overlay=(lambda a: overlay(a, state, index)) if overlay else None,
                   title=f"{sc.name}  t={int(state.t[index])}  n={int(alive.sum())}",
                   headings=None if heading is None else heading[index][alive],
                   heading_length=0.05 * span)
        mid = (lo + hi) / 2
        ax.set_xlim(mid[0] - span / 2, mid[0] + span / 2)
        ax.set_ylim(mid[1] - span / 2, mid[1] + span / 2)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=7)
        if self.mode == "rgb_array":
            self.fig.canvas.draw()
            return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        import matplotlib.pyplot as plt

        self.fig.canvas.draw_idle()
        plt.pause(0.001)
        return None

    def close(self) -> None:
        if self.mode == "human":
            import matplotlib.pyplot as plt

            plt.close(self.fig)
