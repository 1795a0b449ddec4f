"""Woods worlds as ``gymnasium`` environments (optional extra: ``pip install 'ics-study[gym]'``).

Registration is explicit, not an import side effect::

    import gymnasium as gym
    from study.world.gym import register_envs

    register_envs()
    env = gym.make("study/Woods2-v0")                       # the built-in Woods2
    env = gym.make("study/Woods-v0", map="path/to/map.txt")  # any map

Description
    An animat on a Woods map moves to one of its eight neighbours each step, looking for food.
Action space
    ``Discrete(8)``: move N, NE, E, SE, S, SW, W, NW.
Observation space
    ``MultiBinary(24)``: the eight neighbours clockwise from north, three bits each (blank 000,
    O 010, Q 011, F 110, G 111).
Rewards
    1000 on reaching food, 0 otherwise.
Episode end
    Terminated on food; truncated after ``max_steps`` (default 50).
Info
    ``{"cell": ...}`` from ``reset`` and ``step``: the animat's cell (row-major index).
Arguments
    ``map`` (name or path, default ``woods2``), ``max_steps`` (at least 1), ``render_mode``
    (``None`` or ``"ansi"``).
Version history
    v0: first version.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from study.world.env import Woods
from study.world.grid import N_ACTIONS, SENSOR_BITS, load_map

_BIT_WEIGHTS = 1 << np.arange(SENSOR_BITS - 1, -1, -1, dtype=np.int64)


def observation_bits(observation: int) -> np.ndarray:
    """The 24-bit sensor integer as a 0/1 int8 array, north's bits first."""
    return ((observation & _BIT_WEIGHTS) != 0).astype(np.int8)


class WoodsEnv(gymnasium.Env):
    """A Woods map as a gymnasium environment."""

    metadata = {"render_modes": ["ansi"], "render_fps": 4}

    def __init__(self, map: str = "woods2", max_steps: int = 50,
                 render_mode: str | None = None) -> None:
        # (refused here, not at the first reset: gym.make's caller made the mistake)
        if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) \
                or max_steps < 1:
            raise ValueError(f"max_steps must be an integer of at least 1, got {max_steps!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of "
                             f"{self.metadata['render_modes']}, got {render_mode!r}")
        self.grid = load_map(map)
        self.max_steps = int(max_steps)
        self.render_mode = render_mode
        self.action_space = spaces.Discrete(N_ACTIONS)
        self.observation_space = spaces.MultiBinary(SENSOR_BITS)
        self._world: Woods | None = None

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode on a random blank cell; return its observation and ``{"cell": ...}``."""
        super().reset(seed=seed)
        self._world = Woods(self.grid, max_steps=self.max_steps, rng=self.np_random)
        observation = self._world.reset()
        return observation_bits(observation), {"cell": self._world.cell}

    def step(self, action) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move to the neighbour ``action`` names (0 = N, clockwise); the gymnasium 5-tuple."""
        if self._world is None:
            raise RuntimeError("WoodsEnv.step() called before reset(); call env.reset() first")
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an integer in 0..{N_ACTIONS - 1}, got {action!r}")
        observation, reward, terminated, truncated = self._world.step(int(action))
        return observation_bits(observation), reward, terminated, truncated, {
            "cell": self._world.cell}

    def render(self) -> str | None:
        """With ``render_mode="ansi"``: the map as text, the animat as ``*``; else None."""
        if self.render_mode != "ansi" or self._world is None:
            return None
        row, col = self._world.position
        lines = [list(r) for r in self.grid.rows]
        lines[row][col] = "*"
        return "\n".join("".join(line) for line in lines)


def register_envs() -> None:
    """Register ``study/Woods2-v0`` and ``study/Woods-v0`` (any map via ``map=``); idempotent."""
    for env_id, kwargs in (("study/Woods2-v0", {"map": "woods2"}), ("study/Woods-v0", {})):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="study.world.gym:WoodsEnv", kwargs=kwargs)
