"""Simulated teachers that know the map: the oracle, the noisy oracle and the scripted teacher."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from study.teachers.base import MachineTiming, Situation
from study.world import N_ACTIONS, WorldTables


class OracleTeacher(MachineTiming):
    """Drives the animat along a shortest path to food (breadth-first distances of the map).

    Where several moves are shortest, one is drawn with the teacher's own generator.
    """

    name = "oracle"

    def __init__(self, tables: WorldTables, rng: np.random.Generator) -> None:
        self.tables = tables
        self.rng = rng
        # For each cell, the tuple of actions that start a shortest path.
        self._optimal = [tuple(a for a in range(N_ACTIONS) if mask >> a & 1)
                         for mask in tables.optimal.tolist()]

    def optimal_actions(self, cell: int) -> tuple[int, ...]:
        """Actions that start a shortest path to food from ``cell``."""
        return self._optimal[cell]

    def is_optimal(self, cell: int, action: int) -> bool:
        """Whether ``action`` from ``cell`` is on a shortest path."""
        return action in self._optimal[cell]

    def judges_wrong(self, cell: int, action: int) -> bool:
        """A move is wrong when it is not on a shortest path to food."""
        return bool(self._optimal[cell]) and action not in self._optimal[cell]

    def instruct(self, situation: Situation) -> int | None:
        """A shortest-path move; declines only on a cell with no path (not a blank cell)."""
        choices = self._optimal[situation.cell]
        if not choices:
            return None
        if len(choices) == 1:
            return choices[0]
        return choices[int(self.rng.integers(len(choices)))]

    def reset(self) -> None:
        """The oracle keeps no per-problem state."""


class NoisyOracleTeacher(OracleTeacher):
    """An oracle that makes a wrong move (off every shortest path) with probability
    ``error_rate``."""

    name = "noisy-oracle"

    def __init__(self, tables: WorldTables, rng: np.random.Generator, *,
                 error_rate: float) -> None:
        if not 0.0 <= error_rate <= 1.0:
            raise ValueError(f"error_rate must be a probability in [0, 1], got {error_rate}")
        super().__init__(tables, rng)
        self.error_rate = error_rate

    def instruct(self, situation: Situation) -> int | None:
        """A shortest-path move, or with probability ``error_rate`` a uniformly drawn wrong one."""
        good = self._optimal[situation.cell]
        if not good:
            return None
        if self.rng.random() < self.error_rate:
            wrong = [a for a in range(N_ACTIONS) if a not in good]
            if wrong:
                return wrong[int(self.rng.integers(len(wrong)))]
        return good[int(self.rng.integers(len(good)))] if len(good) > 1 else good[0]


class ScriptedTeacher(MachineTiming):
    """Plays a fixed list of moves, one per request, then declines (for tests and demos).

    ``None`` entries in the list decline that request.
    """

    name = "scripted"

    def __init__(self, moves: Sequence[int | None], *, restart_each_problem: bool = False) -> None:
        for move in moves:
            if move is not None and not 0 <= move < N_ACTIONS:
                raise ValueError(f"scripted moves must be in 0..{N_ACTIONS - 1}, got {move}")
        self.moves = list(moves)
        self.restart_each_problem = restart_each_problem
        self._next = 0

    def instruct(self, situation: Situation) -> int | None:
        """The next scripted move, or None when the script is used up."""
        if self._next >= len(self.moves):
            return None
        move = self.moves[self._next]
        self._next += 1
        return move

    def reset(self) -> None:
        """Start the script again, if it restarts every problem."""
        if self.restart_each_problem:
            self._next = 0

    def judges_wrong(self, cell: int, action: int) -> bool:
        """A scripted teacher judges no move; it only answers when asked."""
        return False
