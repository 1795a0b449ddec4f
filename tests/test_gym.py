"""The Woods worlds as gymnasium environments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from study.world.gym import WoodsEnv, register_envs


@pytest.fixture(autouse=True, scope="module")
def registered():
    register_envs()


def test_woods2_passes_the_env_checker():
    env = gym.make("study/Woods2-v0")
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space == gym.spaces.MultiBinary(24)
    assert env.action_space == gym.spaces.Discrete(8)


def test_any_map_through_the_map_argument(tmp_path, woods2):
    path = tmp_path / "mine.txt"
    path.write_text("# wrap: no\n" + "\n".join(woods2.rows))
    env = gym.make("study/Woods-v0", map=str(path), max_steps=5)
    assert env.unwrapped.grid.wrap is False
    env.reset(seed=0)
    truncated = False
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(0)
        if terminated:
            break
    assert terminated or truncated


def test_reset_with_a_seed_is_reproducible():
    env = WoodsEnv()
    first = [env.reset(seed=5)[1]["cell"] for _ in range(1)] + [env.reset()[1]["cell"]]
    second = [env.reset(seed=5)[1]["cell"] for _ in range(1)] + [env.reset()[1]["cell"]]
    assert first == second


def test_food_gives_1000_and_terminates():
    env = WoodsEnv()
    env.reset(seed=0)
    env.unwrapped._world.reset(env.grid.cell(0, 3))
    observation, reward, terminated, truncated, _ = env.step(4)
    assert (reward, terminated, truncated) == (1000.0, True, False)
    assert observation.dtype == np.int8


def test_registering_twice_is_harmless():
    register_envs()
    assert "study/Woods2-v0" in gym.registry


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"max_steps": 0}, "max_steps must be an integer of at least 1, got 0"),
    ({"max_steps": 2.5}, "max_steps must be an integer of at least 1, got 2.5"),
    ({"render_mode": "human"}, "render_mode must be None or one of ['ansi'], got 'human'"),
])
# (gymnasium itself only warns of a render mode outside the metadata, and makes the env)
@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes:UserWarning")
def test_bad_arguments_are_refused_when_the_env_is_made(kwargs, message):
    with pytest.raises(ValueError) as refused:
        gym.make("study/Woods2-v0", **kwargs)
    assert str(refused.value) == message


def test_ansi_renders_the_animat_on_the_map():
    env = WoodsEnv(render_mode="ansi")
    _, info = env.reset(seed=3)
    row, col = env.grid.position(info["cell"])
    text = env.render()
    assert text.splitlines()[row][col] == "*" and text.count("*") == 1
    assert env.step(0)[4]["cell"] == env.unwrapped._world.cell
