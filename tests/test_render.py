"""Rendering (matplotlib with the Agg backend, selected in ``conftest.py``)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from pettingzoo.test import render_test

import swarm_marl

NAMES = swarm_marl.scenario_names()
SMALL = {"n_agents": 5}

pytestmark = pytest.mark.filterwarnings(
    "ignore:.*non-interactive.*:UserWarning",
    "ignore:.*FigureCanvasAgg is non-interactive.*",
)


def _step(env, value=0.8):
    return env.step({a: np.full(env.action_space(a).shape, value, np.float32) for a in env.agents})


@pytest.mark.parametrize("name", NAMES)
def test_pettingzoo_render_test(name):
    render_test(lambda render_mode=None: swarm_marl.env(name, render_mode=render_mode, **SMALL))


@pytest.mark.parametrize("name", NAMES)
def test_rgb_array_frames(name):
    env = swarm_marl.parallel_env(name, render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray) and first.dtype == np.uint8
    assert first.ndim == 3 and first.shape[2] == 3 and min(first.shape[:2]) >= 64
    assert first.std() > 0  # not a blank canvas
    _step(env)
    second = env.render()
    assert second.shape == first.shape and second.dtype == np.uint8
    assert not np.array_equal(first, second)
    env.close()
    env.close()  # idempotent


def test_unicycle_frames_show_the_headings():
    """Same positions, zero velocity, other headings: the frame differs (the heading ticks)."""
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.5]])
    frames = []
    for theta in (0.0, np.pi / 2):
        env = swarm_marl.parallel_env("aggregation", dynamics="unicycle", render_mode="rgb_array",
                                      **SMALL)
        env.reset(seed=0, options={"initial_positions": pos,
                                   "initial_headings": np.full(5, theta)})
        frames.append(env.render())
        env.close()
    assert frames[0].shape == frames[1].shape
    assert not np.array_equal(frames[0], frames[1])
    # the single integrator has no headings to draw: the same start gives the same frame
    same = []
    for _ in range(2):
        env = swarm_marl.parallel_env("aggregation", render_mode="rgb_array", **SMALL)
        env.reset(seed=0, options={"initial_positions": pos})
        same.append(env.render())
        env.close()
    assert np.array_equal(same[0], same[1])


def test_rgb_array_in_3d_draws_the_xy_projection():
    env = swarm_marl.parallel_env("aggregation", dim=3, render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_render_without_mode_warns_and_returns_none():
    env = swarm_marl.parallel_env("aggregation", **SMALL)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_rendered_env_still_pickles():
    env = swarm_marl.parallel_env("aggregation", render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(clone.render(), env.render())
