"""The Woods environment: an animat that senses its eight neighbours and moves towards food.

Description
    The animat stands on a blank cell of a Woods map. Each step it moves to one of the eight
    neighbouring cells. A move into a rock (or, without wrap-around, off the map) leaves it in
    place and still costs a step. Moving onto food ends the problem.
Observation
    The 24-bit sensor string as an ``int``: the 8 neighbours clockwise from north, 3 bits each
    (blank 000, O 010, Q 011, F 110, G 111), north's bits most significant.
Actions
    0..7 = move N, NE, E, SE, S, SW, W, NW.
Rewards
    1000 for moving onto food, 0 for every other step.
Problem end
    ``terminated`` on food; ``truncated`` after ``max_steps`` steps (default 50).
Start
    A uniformly random blank cell, drawn from the environment's own generator.
"""

from __future__ import annotations

import numpy as np

from study.world.grid import FOOD_REWARD, GridMap, WorldTables, grid_tables


class Woods:
    """A Woods world stepped one move at a time (plain Python, a few list lookups per step)."""

    def __init__(self, grid: GridMap, *, max_steps: int = 50, rng: np.random.Generator) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps must be at least 1, got {max_steps}")
        self.grid = grid
        self.tables: WorldTables = grid_tables(grid)
        self.max_steps = max_steps
        self.rng = rng
        # Python lists: indexing them is several times cheaper than indexing numpy arrays.
        self._sensors: list[int] = self.tables.sensors.tolist()
        self._moves: list[list[int]] = self.tables.moves.tolist()
        self._food: list[bool] = self.tables.food.tolist()
        self._free: np.ndarray = self.tables.free_cells
        self.cell = int(self._free[0])
        self.steps = 0

    def draw_start(self, rng: np.random.Generator | None = None) -> int:
        """Draw a uniformly random blank start cell from ``rng`` (default: the environment's
        generator)."""
        return int(self._free[(self.rng if rng is None else rng).integers(self._free.size)])

    def reset(self, cell: int | None = None) -> int:
        """Start a new problem on ``cell`` (default: a random blank cell); return the
        observation."""
        self.cell = self.draw_start() if cell is None else cell
        self.steps = 0
        return self._sensors[self.cell]

    def step(self, action: int) -> tuple[int, float, bool, bool]:
        """Move; return ``(observation, reward, terminated, truncated)``."""
        cell = self._moves[self.cell][action]
        self.cell = cell
        self.steps += 1
        if self._food[cell]:
            return self._sensors[cell], FOOD_REWARD, True, False
        return self._sensors[cell], 0.0, False, self.steps >= self.max_steps

    @property
    def observation(self) -> int:
        """The sensor string of the current cell."""
        return self._sensors[self.cell]

    @property
    def position(self) -> tuple[int, int]:
        """(row, col) of the animat."""
        return self.grid.position(self.cell)
