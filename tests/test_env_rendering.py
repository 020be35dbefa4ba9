"""Rendering works headless: frames show the robots in their LED colours; animations and trajectory plots."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from thymio_swarm_env import ColourEnv, DistributeEnv, OmniscientColour, OmniscientDistribute
from thymio_swarm_env.rendering import hull_polygons, plot_trajectories, write_animation
from thymio_swarm_env.rollout import run_episode

BLUE, RED, GREY = (0, 0, 255), (255, 0, 0), (217, 217, 217)


def _has(frame: np.ndarray, rgb: tuple[int, int, int]) -> bool:
    """Whether a hull's worth of pixels (not a few anti-aliased ones) has exactly this colour."""
    return int(np.all(frame == rgb, axis=-1).sum()) > 1000


def test_hulls_are_placed_and_rotated() -> None:
    hulls = hull_polygons(np.array([[10.0, 0.0], [0.0, 5.0]]), np.array([0.0, np.pi / 2]))
    # The front tip (8, 0) of the hull: ahead along +x for the first, along +y for the second.
    np.testing.assert_allclose(hulls[0, 5], [18.0, 0.0])
    np.testing.assert_allclose(hulls[1, 5], [0.0, 13.0], atol=1e-12)


def test_colour_frames_show_the_led_colours() -> None:
    env = ColourEnv(render_mode="rgb_array", render_rays=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    # Ends lit blue and red, inner robots off (grey).
    assert _has(frame, BLUE) and _has(frame, RED) and _has(frame, GREY)
    env.step(OmniscientColour()(None, env))
    assert not _has(env.render(), GREY)


def test_distribute_frames_are_grey_robots_and_human_mode_returns_none() -> None:
    env = DistributeEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert _has(frame, GREY) and not _has(frame, BLUE)
    human = DistributeEnv(render_mode="human")
    human.reset(seed=0)
    assert human.render() is None
    human.close()


def test_episode_animation_and_trajectories(tmp_path: Path) -> None:
    env = DistributeEnv(n_robots=6, render_mode="rgb_array")
    episode = run_episode(env, OmniscientDistribute(), seed=2, render=True)
    assert len(episode.frames) == episode.steps + 1
    gif = write_animation(episode.frames, tmp_path / "run.gif", fps=10)
    assert iio.imread(gif, index=None).shape[0] == len(episode.frames)
    fig = plot_trajectories(episode.positions, episode.goals, path=tmp_path / "traj.png")
    ax = fig.axes[0]
    assert len(ax.lines) == 2 * 6  # one trajectory and one goal line per robot
    np.testing.assert_allclose(ax.lines[0].get_ydata(), episode.positions[:, 0])
    assert (tmp_path / "traj.png").stat().st_size > 0
    with pytest.raises(ValueError, match=r"must end in .gif or .mp4"):
        write_animation(episode.frames, tmp_path / "run.avi")
