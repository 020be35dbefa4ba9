"""Drawing the row and the 2-D arenas with matplotlib: frames, animations and trajectory plots.

Headless-safe: "rgb_array" frames are drawn on an Agg canvas directly, without pyplot, so no display
or backend choice is involved. Only "human" mode uses pyplot, and it shows a window only where the
backend is interactive.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from .sim.robot import HULL_CM, RAY_LENGTH_CM
from .tasks.rows import BLUE, DT, RED, STEPS_PER_SECOND

#: Fill of a robot whose LED is off, and the colours of the goal markers.
HULL_OFF = "#d9d9d9"
GOAL_COLOURS = {BLUE: "tab:blue", RED: "tab:red"}
FIGSIZE_IN = (10.0, 2.6)
#: Size of an arena frame, and the margin drawn around the walls (cm).
ARENA_FIGSIZE_IN = (6.0, 5.0)
WALL_MARGIN_CM = 5.0
DPI = 100


def hull_polygons(positions: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """World coordinates (N, 13, 2) of every robot's hull (cm)."""
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x = HULL_CM[None, :, 0] * c - HULL_CM[None, :, 1] * s
    y = HULL_CM[None, :, 0] * s + HULL_CM[None, :, 1] * c
    return np.stack([x, y], axis=-1) + positions[:, None, :]


class RowRenderer:
    """Draws frames of a row of robots.

    Args:
        human: draw in a pyplot window (shown where the backend is interactive) instead of an
            off-screen canvas.
        fps: frames per second of the window's refresh in human mode.
    """

    def __init__(self, human: bool = False, fps: float = STEPS_PER_SECOND) -> None:
        self.human = human
        self.fps = fps
        if human:
            import matplotlib
            import matplotlib.pyplot as plt

            self._plt = plt
            self._interactive = matplotlib.get_backend().lower() not in {"agg", "pdf", "ps", "svg", "cairo", "template"}
            self.figure = plt.figure(figsize=FIGSIZE_IN, dpi=DPI)
        else:
            self.figure = Figure(figsize=FIGSIZE_IN, dpi=DPI)
            FigureCanvasAgg(self.figure)
        self.ax = self.figure.add_subplot()

    def draw(
        self,
        state: dict[str, Any],
        led: np.ndarray | None = None,
        rays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        show_messages: bool = True,
        title: str = "",
        goal_x: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """Draw one frame from a `state_dict()`; returns it as (H, W, 3) uint8, or None in human mode.

        Args:
            state: the env's `state_dict()`.
            led: (N, 3) LED colours in [0, 1]; black (off) is drawn as a grey hull.
            rays: (sensor points (N, 7, 2), sensor axes (N, 7), ray distances (N, 7, 5)) to draw
                each sensor's central ray up to its first hit.
            show_messages: write each robot's broadcast payload above it.
            goal_x: where to draw the goal markers (in their goal colours); the goals by default.
        """
        ax = self.ax
        ax.clear()
        positions, goals = state["positions"], state["goals"]
        n = len(goals)
        led = np.zeros((n, 3)) if led is None else led
        for hull, colour in zip(hull_polygons(positions, state["angles"]), led):
            face = HULL_OFF if not np.any(colour) else tuple(colour)
            ax.add_patch(Polygon(hull, closed=True, facecolor=face, edgecolor="black", linewidth=0.8))
        for goal, colour in zip(goals if goal_x is None else goal_x, state["goal_colours"]):
            ax.plot([goal], [-8.0], marker="^", color=GOAL_COLOURS[int(colour)], markersize=5)
        if rays is not None:
            points, axes, distances = rays
            reach = distances[:, :, distances.shape[2] // 2]
            ends = points + reach[..., None] * np.stack([np.cos(axes), np.sin(axes)], axis=-1)
            for p, e, d in zip(points.reshape(-1, 2), ends.reshape(-1, 2), reach.reshape(-1)):
                ax.plot([p[0], e[0]], [p[1], e[1]], color="tab:orange" if d < RAY_LENGTH_CM else "0.8", linewidth=0.5)
        if show_messages:
            for (x, y), m in zip(positions, state["messages"]):
                ax.text(x + 2.5, y + 7.5, str(int(m)), ha="center", va="bottom", fontsize=7)
        ax.set_yticks([])
        ax.set_xlabel("x (cm)")
        ax.set_title(title, fontsize=9)
        self.figure.tight_layout()
        self._set_limits(positions[:, 0])
        if self.human:
            self.figure.canvas.draw_idle()
            if self._interactive:
                self._plt.pause(1.0 / self.fps)
            return None
        self.figure.canvas.draw()
        return np.asarray(self.figure.canvas.buffer_rgba())[..., :3].copy()

    def _set_limits(self, x: np.ndarray) -> None:
        """Show the whole row (and 11 cm above and below it) at the same scale on both axes."""
        box = self.ax.get_position()
        width_in, height_in = self.figure.get_size_inches()
        aspect = (box.height * height_in) / (box.width * width_in)
        lo, hi = x.min() - 8.0, x.max() + 13.0
        half_height = max(11.0, (hi - lo) * aspect / 2)
        half_width = half_height / aspect
        centre = (lo + hi) / 2
        self.ax.set_xlim(centre - half_width, centre + half_width)
        self.ax.set_ylim(-half_height, half_height)

    def close(self) -> None:
        if self.human:
            self._plt.close(self.figure)


class ArenaRenderer(RowRenderer):
    """Draws frames of one arena of a 2-D task (`ArenaCore`): its walls and obstacles, the hulls
    in their LED colours, the message links of the last step (a thin line from each sender to each
    robot that heard it strongest on some sensor) and the payloads, and the task's marks (the
    goals of "spread", the marked robot of "hops")."""

    def __init__(self, human: bool = False, fps: float = STEPS_PER_SECOND) -> None:
        super().__init__(human, fps)
        self.figure.set_size_inches(*ARENA_FIGSIZE_IN)

    def draw_arena(self, core: Any, b: int = 0, show_messages: bool = True, title: str = "") -> np.ndarray | None:
        """Draw arena `b` of `core`; returns the frame as (H, W, 3) uint8, or None in human mode."""
        from matplotlib.patches import Circle as CirclePatch
        from matplotlib.patches import Rectangle as RectanglePatch

        ax = self.ax
        ax.clear()
        layout = core.layouts[b]
        n, (width, height) = int(core.n[b]), core.size[b]
        positions, angles = core.positions()[b, :n], core.angles()[b, :n]
        ax.add_patch(RectanglePatch((0, 0), width, height, fill=False, edgecolor="black", linewidth=2.5))
        for o in layout.obstacles:
            polygon = o.polygon()
            style = {"facecolor": "0.45", "edgecolor": "black"}
            ax.add_patch(CirclePatch((o.x, o.y), o.radius, **style) if polygon is None else Polygon(polygon, closed=True, **style))
        goals = getattr(core, "goals", None)
        if goals is not None and goals.ndim == 3:
            ax.plot(goals[b, :n, 0], goals[b, :n, 1], "x", color="0.3", markersize=6)
        sender = core.message_sender[b, :n]
        for i in range(n):
            for j in set(sender[i][sender[i] >= 0].tolist()):
                p, q = positions[j], positions[i]
                ax.plot([p[0], q[0]], [p[1], q[1]], color="tab:orange", linewidth=0.5, alpha=0.6, zorder=1)
        led = core.world.led_top[core.flat[b, :n]]
        for hull, colour in zip(hull_polygons(positions, angles), led):
            face = HULL_OFF if not np.any(colour) else tuple(colour)
            ax.add_patch(Polygon(hull, closed=True, facecolor=face, edgecolor="black", linewidth=0.8, zorder=2))
        source = getattr(core, "source", None)
        if source is not None:
            for x, y in positions[source[b, :n, 0] > 0]:
                ax.add_patch(CirclePatch((x, y), 11.0, fill=False, edgecolor="black", linestyle="--", zorder=3))
        if show_messages:
            sent = core.world.comm_tx[core.flat[b, :n]]
            for (x, y), m in zip(positions, sent):
                ax.text(x, y + 9.0, str(int(m)), ha="center", va="bottom", fontsize=6, zorder=4)
        ax.set_aspect("equal")
        ax.set_xlim(-WALL_MARGIN_CM, width + WALL_MARGIN_CM)
        ax.set_ylim(-WALL_MARGIN_CM, height + WALL_MARGIN_CM)
        ax.set_xlabel("x (cm)")
        ax.set_title(title, fontsize=9)
        self.figure.tight_layout()
        if self.human:
            self.figure.canvas.draw_idle()
            if self._interactive:
                self._plt.pause(1.0 / self.fps)
            return None
        self.figure.canvas.draw()
        return np.asarray(self.figure.canvas.buffer_rgba())[..., :3].copy()


def write_animation(frames: Sequence[np.ndarray], path: str | Path, fps: float = STEPS_PER_SECOND) -> Path:
    """Write RGB frames (H, W, 3) uint8 as an animated GIF, or as an MP4 when `path` ends in .mp4.

    MP4 needs the optional package ``imageio-ffmpeg``; GIF needs only Pillow.
    """
    import imageio.v3 as iio

    path = Path(path)
    if not frames:
        raise ValueError("write_animation needs at least one frame")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ValueError("writing .mp4 needs the package imageio-ffmpeg; write a .gif instead or install it") from None
        iio.imwrite(path, np.stack(frames), fps=fps, codec="libx264")
    elif path.suffix.lower() == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
    else:
        raise ValueError(f"path must end in .gif or .mp4, got {path.name!r}")
    return path


def plot_trajectories(
    positions: np.ndarray, goals: np.ndarray, dt: float = DT, title: str = "", path: str | Path | None = None
) -> Figure:
    """Plot the x of every robot over time, with the goals dashed; save it when `path` is given.

    Args:
        positions: (T, N) x in cm, one row per observation (reset included).
        goals: (N,) goal x in cm.
        dt: seconds per step.
    """
    positions = np.asarray(positions)
    fig = Figure(figsize=(6.0, 4.0), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    t = np.arange(len(positions)) * dt
    for i in range(positions.shape[1]):
        line = ax.plot(t, positions[:, i], linewidth=1.2)[0]
        ax.axhline(goals[i], color=line.get_color(), linestyle="--", linewidth=0.7)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("x (cm)")
    ax.set_title(title)
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    return fig
